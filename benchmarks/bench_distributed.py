"""Ray scale-out against the serial paths, each measured as a user runs it (``python -m pushgrasp …`` in a
fresh process, wall time end to end, Ray's start and stop included), ratios from one run of this script.

    python benchmarks/bench_distributed.py [--parts evaluate,train,compare] [--checkpoint C]
        [--trials 20] [--iterations 1500] [--seeds 1,2] [--compare-iterations 300]
        [--out benchmarks/results/distributed.json] [--work-dir runs/bench-distributed]

* ``evaluate``: ``pushgrasp evaluate --checkpoint C --protocol clutter --objects 10 --trials N --seed 7``
  serially and with ``--workers 2``: the wall-time ratio (target ≥ 1.7×) and whether the result JSONs are
  identical apart from wall times.
* ``train``: per seed, ``pushgrasp train --preset fast --iterations I`` serially (``training.torch_threads``
  = the CPUs: it has the machine) and with ``--workers 1`` (one actor + this learner, one torch thread
  each), the same preset and replay ratio: environment steps per second (target ≥ 1.5×), and the rolling
  grasp success of all runs plotted together (``pushgrasp plot``) over the first I environment steps.
* ``compare``: ``pushgrasp compare --agents medqn,vpg,heuristic --seeds 1,2 --iterations K`` serially and
  with ``--workers 2``: the wall-time ratio (target ≥ 1.7×) and whether ``compare.md`` is the same (paths
  aside).

Run it on an otherwise idle machine: every figure is a wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_json

WALL = ("wall_seconds", "wall_seconds_per_object", "wall_grasps_per_hour")
TARGETS = {"evaluate": 1.7, "train": 1.5, "compare": 1.7}


def pushgrasp(*args: object) -> float:
    """Run ``python -m pushgrasp ARGS``; its wall seconds (fails loudly, with its stderr, on an error)."""
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "pushgrasp", *map(str, args)], capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise SystemExit(f"pushgrasp {' '.join(map(str, args))} failed:\n{done.stderr[-3000:]}")
    return time.perf_counter() - start


def without_wall_times(tree):
    if isinstance(tree, dict):
        return {k: without_wall_times(v) for k, v in tree.items() if k not in WALL}
    if isinstance(tree, list):
        return [without_wall_times(v) for v in tree]
    return tree


def bench_evaluate(args: argparse.Namespace, work: Path) -> dict:
    common = ["evaluate", "--checkpoint", args.checkpoint, "--protocol", "clutter", "--objects", 10,
              "--trials", args.trials, "--seed", 7, "--torch-threads", 1, "--no-progress"]  # fmt: skip
    serial = pushgrasp(*common, "--out", work / "evaluate-serial.json")
    parallel = pushgrasp(*common, "--workers", 2, "--out", work / "evaluate-workers2.json")
    a, b = (json.loads((work / f"evaluate-{n}.json").read_text()) for n in ("serial", "workers2"))
    return {
        "command": " ".join(map(str, common)),
        "serial_s": serial,
        "workers2_s": parallel,
        "speedup": serial / parallel,
        "identical_apart_from_wall_times": without_wall_times(a) == without_wall_times(b),
        "grasp_success": a["grasp_success"],
    }


def bench_train(args: argparse.Namespace, work: Path) -> dict:
    cpus = os.cpu_count() or 1
    rows, runs = [], []
    for seed in args.seeds:
        common = ["train", "--preset", "fast", "--iterations", args.iterations, "--seed", seed, "--no-progress",
                  "--set", "training.eval_every=0", f"training.checkpoint_every={args.iterations}"]  # fmt: skip
        serial_dir, apex_dir = work / f"train-serial-s{seed}", work / f"train-apex-s{seed}"
        for d in (serial_dir, apex_dir):
            shutil.rmtree(d, ignore_errors=True)
        serial = pushgrasp(*common, f"training.torch_threads={cpus}", "--run-dir", serial_dir)
        apex = pushgrasp(*common, "training.torch_threads=1", "--workers", 1, "--run-dir", apex_dir)
        rows.append(
            {
                "seed": seed,
                "serial_s": serial,
                "apex_s": apex,
                "serial_steps_per_s": args.iterations / serial,
                "apex_steps_per_s": args.iterations / apex,
                "speedup": serial / apex,
            }
        )
        runs += [serial_dir, apex_dir]
    labels = [f"{kind} s{seed}" for seed in args.seeds for kind in ("serial", "1 actor + learner")]
    pushgrasp("plot", *runs, "--labels", *labels, "--out", work / "train-plots")
    return {
        "command": f"pushgrasp train --preset fast --iterations {args.iterations} --seed S [--workers 1]",
        "serial_torch_threads": cpus,
        "runs": rows,
        "mean_speedup": sum(r["speedup"] for r in rows) / len(rows),
        "plots": str(work / "train-plots"),
    }


def bench_compare(args: argparse.Namespace, work: Path) -> dict:
    common = ["compare", "--agents", "medqn,vpg,heuristic", "--seeds", "1,2", "--iterations",
              args.compare_iterations, "--protocol", "clutter", "--trials", 5, "--objects", 10, "--no-progress",
              "--set", "training.eval_every=0", "training.torch_threads=1"]  # fmt: skip
    outs = {"serial": work / "compare-serial", "workers2": work / "compare-workers2"}
    for d in outs.values():
        shutil.rmtree(d, ignore_errors=True)
    serial = pushgrasp(*common, "--out", outs["serial"])
    parallel = pushgrasp(*common, "--workers", 2, "--out", outs["workers2"])
    tables = {k: (d / "compare.md").read_text().replace(str(d), "OUT") for k, d in outs.items()}
    return {
        "command": " ".join(map(str, common)),
        "serial_s": serial,
        "workers2_s": parallel,
        "speedup": serial / parallel,
        "same_tables": tables["serial"] == tables["workers2"],
    }


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--parts", default="evaluate,train,compare")
    parser.add_argument("--checkpoint", default="default", help="the evaluated checkpoint (default: shipped)")
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--iterations", type=int, default=1500)
    parser.add_argument("--seeds", type=lambda t: [int(s) for s in t.split(",")], default=[1, 2])
    parser.add_argument("--compare-iterations", type=int, default=300)
    parser.add_argument("--work-dir", type=Path, default=Path("runs/bench-distributed"))
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/distributed.json"))
    args = parser.parse_args()
    parts = args.parts.split(",")
    unknown = sorted(set(parts) - set(TARGETS))
    if unknown:
        parser.error(f"unknown parts {unknown}; expected some of {sorted(TARGETS)}")
    args.work_dir.mkdir(parents=True, exist_ok=True)
    benches = {"evaluate": bench_evaluate, "train": bench_train, "compare": bench_compare}
    report = {"machine": machine(), "command": " ".join(sys.argv), "targets": TARGETS}
    for part in parts:
        report[part] = benches[part](args, args.work_dir)
        figure = report[part].get("speedup", report[part].get("mean_speedup"))
        print(f"{part}: ×{figure:.2f} (target ≥ ×{TARGETS[part]})", flush=True)
    write_json(args.out, report)
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
