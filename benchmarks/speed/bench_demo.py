"""Demo benchmark: ``pushgrasp demo`` and a short ``pushgrasp evaluate`` of the shipped model as a newcomer
runs them, timed end to end in fresh processes.

    python -m benchmarks.speed.bench_demo [--repeats 3] [--evaluate-trials 10] [--checkpoint default]
        [--out benchmarks/results/demo.json]

Each repeat runs ``python -m pushgrasp demo --out TMP`` (imports, loading the shipped model, building the
simulator, clearing the table, writing the GIF and Q-map pictures) and records its wall time and what it
cleared; then ``python -m pushgrasp evaluate --checkpoint default --trials N`` runs once (0: skipped).
Targets on a 2-core CPU: the demo ≤ 8 s, the 10-trial evaluation ≤ 60 s. The shipped model was saved in
bf16; it decides in fp32 where the CPU only emulates bf16 (``--precision`` is left to its default).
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

from benchmarks.common import machine, write_json

TARGET_SECONDS = 8.0
"""The demo's target, seconds."""
EVALUATE_TARGET_SECONDS = 60.0
"""The 10-trial evaluation's target, seconds."""


def run_once(seed: int, checkpoint: str = "default") -> dict:
    with tempfile.TemporaryDirectory(prefix="pushgrasp-demo-") as tmp:
        out = Path(tmp) / "pushgrasp-demo"
        start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "pushgrasp",
                "demo",
                "--checkpoint",
                checkpoint,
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


def evaluate_once(trials: int, checkpoint: str = "default") -> dict:
    """Wall seconds and figures of ``pushgrasp evaluate --checkpoint CHECKPOINT --trials N``."""
    with tempfile.TemporaryDirectory(prefix="pushgrasp-evaluate-") as tmp:
        out = Path(tmp) / "result.json"
        command = ["evaluate", "--checkpoint", checkpoint, "--trials", str(trials), "--no-progress", "--out"]
        start = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "pushgrasp", *command, str(out)], check=True, capture_output=True
        )
        seconds = time.perf_counter() - start
        result = json.loads(out.read_text())
        return {
            "command": "pushgrasp " + " ".join(command[:-2]),
            "trials": trials,
            "wall_s": seconds,
            "seconds_per_trial": seconds / trials,
            "completion": result["completion"],
            "grasp_success": result["grasp_success"],
            "target_s": EVALUATE_TARGET_SECONDS if trials == 10 else None,
        }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=3, help="demo runs, seeds 0..repeats-1")
    parser.add_argument(
        "--evaluate-trials", type=int, default=10, help="trials of the timed evaluate (0: skip)"
    )
    parser.add_argument(
        "--checkpoint",
        default="default",
        help="the model (default: the shipped one; a candidate before it ships)",
    )
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/demo.json"))
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    if args.evaluate_trials < 0:
        parser.error(f"--evaluate-trials must be >= 0, got {args.evaluate_trials}")
    runs = [run_once(seed, args.checkpoint) for seed in range(args.repeats)]
    worst = max(r["wall_s"] for r in runs)
    print("| seed | wall (s) | cleared | actions | grasps | pushes | Q-map pictures |")
    print("|---|---|---|---|---|---|---|")
    for r in runs:
        print(
            f"| {r['seed']} | {r['wall_s']:.1f} | {'yes' if r['cleared'] else 'no'} | {r['actions']} | "
            f"{r['grasps']} | {r['pushes']} | {r['qmap_pictures']} |"
        )
    median = statistics.median(r["wall_s"] for r in runs)
    verdict = "met" if median <= TARGET_SECONDS else "MISSED"
    print(f"\nmedian {median:.1f} s, worst {worst:.1f} s (target ≤ {TARGET_SECONDS:.0f} s: {verdict})")
    evaluation = evaluate_once(args.evaluate_trials, args.checkpoint) if args.evaluate_trials else None
    if evaluation is not None:
        target = evaluation["target_s"]
        met = (
            ""
            if target is None
            else f" (target ≤ {target:.0f} s: {'met' if evaluation['wall_s'] <= target else 'MISSED'})"
        )
        print(
            f"{evaluation['command']}: {evaluation['wall_s']:.1f} s, {evaluation['seconds_per_trial']:.1f} s per "
            f"trial, completion {evaluation['completion']:.1f} %, grasp success {evaluation['grasp_success']:.1f} %"
            + met
        )
    write_json(
        args.out,
        {
            "machine": machine(),
            "checkpoint": args.checkpoint,
            "target_s": TARGET_SECONDS,
            "median_s": median,
            "worst_s": worst,
            "runs": runs,
            "evaluate": evaluation,
        },
    )
    print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
