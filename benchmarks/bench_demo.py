"""Demo benchmark: ``pushgrasp demo`` as a newcomer runs it, timed end to end in a fresh process.

    python benchmarks/bench_demo.py [--repeats 3] [--out benchmarks/results/demo.json]

Each repeat runs ``python -m pushgrasp demo --out TMP`` (imports, loading the shipped model, building the
simulator, clearing the table, writing the GIF and Q-map pictures) and records its wall time and what it
cleared. Target: under 2 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_json

TARGET_SECONDS = 120.0


def run_once(seed: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="pushgrasp-demo-") as tmp:
        out = Path(tmp) / "pushgrasp-demo"
        start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "pushgrasp",
                "demo",
                "--out",
                str(out),
                "--seed",
                str(seed),
                "--no-progress",
            ],
            check=True,
            capture_output=True,
            text=True,
        )
        seconds = time.perf_counter() - start
        (trial,) = json.loads((out / "result.json").read_text())["trials"]
        return {
            "seed": seed,
            "wall_s": seconds,
            "cleared": trial["cleared"],
            "actions": trial["actions"],
            "grasps": f"{trial['grasp_successes']}/{trial['grasp_attempts']}",
            "pushes": trial["pushes"],
            "qmap_pictures": len(list((out / "qmaps").glob("step-*.png"))),
            "gif_bytes": (out / "episode.gif").stat().st_size,
        }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=3, help="demo runs, seeds 0..repeats-1")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/demo.json"))
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    runs = [run_once(seed) for seed in range(args.repeats)]
    worst = max(r["wall_s"] for r in runs)
    print("| seed | wall (s) | cleared | actions | grasps | pushes | Q-map pictures |")
    print("|---|---|---|---|---|---|---|")
    for r in runs:
        print(
            f"| {r['seed']} | {r['wall_s']:.1f} | {'yes' if r['cleared'] else 'no'} | {r['actions']} | "
            f"{r['grasps']} | {r['pushes']} | {r['qmap_pictures']} |"
        )
    median = statistics.median(r["wall_s"] for r in runs)
    verdict = "met" if worst < TARGET_SECONDS else "MISSED"
    print(f"\nmedian {median:.1f} s, worst {worst:.1f} s (target < {TARGET_SECONDS:.0f} s: {verdict})")
    write_json(
        args.out,
        {
            "machine": machine(),
            "target_s": TARGET_SECONDS,
            "median_s": median,
            "worst_s": worst,
            "runs": runs,
        },
    )
    print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
