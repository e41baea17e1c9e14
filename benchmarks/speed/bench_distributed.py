"""Ray scale-out against the serial paths, each measured as a user runs it (``python -m pushgrasp …`` in a
fresh process, wall time end to end, Ray's start and stop included), ratios from one run of this script.

    python -m benchmarks.speed.bench_distributed [--parts profile,evaluate,train,compare] [--checkpoint C]
        [--trials 20] [--iterations 1500] [--seeds 1,2] [--compare-iterations 300] [--profile-iterations 200]
        [--out benchmarks/results/distributed.json] [--work-dir runs/bench-distributed]

* ``profile``: ``pushgrasp train --preset fast`` for P iterations on 1 thread and on all CPUs: the seconds
  of one environment step after ``learning_starts`` by part (decision, simulator, learning) from the run's
  CSV. With 1 thread they are core-seconds, so ``wall(all CPUs) / (core-seconds / CPUs)`` is the most any
  split of the same work over these CPUs can gain (actors and learner or otherwise): the ceiling the
  ``train`` ratio is held to; the same figure over the decision and the simulator alone is
  ``evaluate``'s against a serial run on all CPUs. Its final checkpoint is what ``evaluate`` measures when no ``--checkpoint``
  is given.
* ``evaluate``: ``pushgrasp evaluate --checkpoint C --protocol clutter --objects 10 --trials N --seed 7``
  serially on all CPUs (how a user runs it), serially on 1 thread, and with ``--workers`` = CPUs (one thread
  each): wall-time ratios against both serial runs (target ≥ 1.7×) and whether the result JSONs are
  identical apart from wall times (against the 1-thread serial run, the same arithmetic).
* ``train``: per seed, ``pushgrasp train --preset fast --iterations I`` serially on all CPUs and with
  ``--workers 1`` (one actor on one thread + this learner on ``--learner-threads``), the same preset and
  replay ratio: environment steps per second over the whole run and after ``learning_starts`` (the CSV's
  ``wall_time``; target ≥ 1.5×), and the rolling grasp success of all runs plotted together
  (``pushgrasp plot``) over the first I environment steps.
* ``compare``: ``pushgrasp compare --agents medqn,vpg,heuristic --seeds 1,2 --iterations K`` with
  ``--workers`` = CPUs (one torch thread per run), serially on one thread (the same arithmetic: the
  threads change a gradient step's sums, so only equal threads can give the same tables) and serially on
  all CPUs (how a user runs it): wall-time ratios (target ≥ 1.7×) and whether ``compare.md`` is the same
  (paths aside).

Run it on an otherwise idle machine: every figure is a wall time.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
from pathlib import Path

from benchmarks.common import machine, pushgrasp, write_json
from pushgrasp.distributed.runtime import local_cpus
from pushgrasp.runs.logs import read_csv_rows

WALL = ("wall_seconds", "wall_seconds_per_object", "wall_grasps_per_hour")
TARGETS = {"profile": None, "evaluate": 1.7, "train": 1.5, "compare": 1.7}
PARTS = ("act_seconds", "env_seconds", "learn_seconds")
CPUS = local_cpus()  # what a local Ray is given


def without_wall_times(tree):
    if isinstance(tree, dict):
        return {k: without_wall_times(v) for k, v in tree.items() if k not in WALL}
    if isinstance(tree, list):
        return [without_wall_times(v) for v in tree]
    return tree


def learning_phase(run_dir: Path, learning_starts: int) -> dict:
    """A run's steady state, from its CSV: environment steps per second from ``learning_starts`` on (the
    rows' ``wall_time``) and the mean seconds of each part of a step."""
    rows = [r for r in read_csv_rows(run_dir / "log.csv") if int(r["iteration"]) >= learning_starts]
    if len(rows) < 2:
        raise SystemExit(f"{run_dir}: fewer than 2 iterations after learning_starts = {learning_starts}")
    span = float(rows[-1]["wall_time"]) - float(rows[0]["wall_time"])
    parts = {k: statistics.fmean(float(r[k]) for r in rows) for k in PARTS}
    return {"steps": len(rows) - 1, "steps_per_s": (len(rows) - 1) / span, **parts}


FAST_TRAIN = ["--preset", "fast", "--no-progress", "--set", "training.eval_every=0"]
LEARNING_STARTS = 100  # the fast preset's training.learning_starts


def bench_profile(args: argparse.Namespace, work: Path) -> dict:
    out = {}
    for threads in sorted({1, CPUS}):
        run = work / f"profile-t{threads}"
        shutil.rmtree(run, ignore_errors=True)
        wall = pushgrasp("train", *FAST_TRAIN, f"training.checkpoint_every={args.profile_iterations}",
                         f"training.torch_threads={threads}", "--iterations", args.profile_iterations,
                         "--seed", 1, "--run-dir", run)  # fmt: skip
        out[f"threads_{threads}"] = {"wall_s": wall, **learning_phase(run, LEARNING_STARTS)}
    one, full = out["threads_1"], out[f"threads_{CPUS}"]
    core_seconds = sum(one[k] for k in PARTS)
    out["core_seconds_per_step"] = core_seconds
    out["serial_step_s_all_cpus"] = 1.0 / full["steps_per_s"]
    out["ceiling_speedup"] = CPUS * out["serial_step_s_all_cpus"] / core_seconds
    # evaluate's share: a decision and a primitive, no learning
    acting = ("act_seconds", "env_seconds")
    out["ceiling_acting_speedup"] = CPUS * sum(full[k] for k in acting) / sum(one[k] for k in acting)
    out["checkpoint"] = str(work / f"profile-t{CPUS}")
    out["command"] = (f"pushgrasp train --preset fast --iterations {args.profile_iterations} --seed 1 "
                      "--set training.torch_threads=T")  # fmt: skip
    return out


def bench_evaluate(args: argparse.Namespace, work: Path) -> dict:
    common = ["evaluate", "--checkpoint", args.checkpoint, "--protocol", "clutter", "--objects", 10,
              "--trials", args.trials, "--seed", 7, "--no-progress"]  # fmt: skip
    walls = {
        "serial_all_cpus": pushgrasp(*common, "--torch-threads", CPUS, "--out", work / "evaluate-serial.json"),
        "serial_1_thread": pushgrasp(*common, "--torch-threads", 1, "--out", work / "evaluate-serial-t1.json"),
        "workers": pushgrasp(*common, "--torch-threads", 1, "--workers", CPUS, "--out", work / "evaluate-workers.json"),
    }  # fmt: skip
    docs = {
        n: json.loads((work / f"evaluate-{n}.json").read_text()) for n in ("serial", "serial-t1", "workers")
    }
    same = without_wall_times(docs["serial-t1"]) == without_wall_times(docs["workers"])
    return {
        "command": " ".join(map(str, common)) + " [--torch-threads T] [--workers W]",
        "workers": CPUS,
        **{f"{k}_s": v for k, v in walls.items()},
        "speedup": walls["serial_all_cpus"] / walls["workers"],
        "speedup_vs_1_thread": walls["serial_1_thread"] / walls["workers"],
        "identical_apart_from_wall_times": same,
        "identical_to_all_cpus_serial": without_wall_times(docs["serial"]) == without_wall_times(docs["workers"]),
        "grasp_success": docs["workers"]["grasp_success"],
    }  # fmt: skip


def bench_train(args: argparse.Namespace, work: Path) -> dict:
    rows, runs = [], []
    for seed in args.seeds:
        common = ["train", *FAST_TRAIN, f"training.checkpoint_every={args.iterations}", "--iterations",
                  args.iterations, "--seed", seed]  # fmt: skip
        serial_dir, apex_dir = work / f"train-serial-s{seed}", work / f"train-apex-s{seed}"
        for d in (serial_dir, apex_dir):
            shutil.rmtree(d, ignore_errors=True)
        serial = pushgrasp(*common, f"training.torch_threads={CPUS}", "--run-dir", serial_dir)
        apex = pushgrasp(*common, f"training.torch_threads={args.learner_threads}", "--workers", 1,
                         "--run-dir", apex_dir)  # fmt: skip
        s, a = learning_phase(serial_dir, LEARNING_STARTS), learning_phase(apex_dir, LEARNING_STARTS)
        rows.append(
            {
                "seed": seed,
                "serial_s": serial,
                "apex_s": apex,
                "serial_steps_per_s": args.iterations / serial,
                "apex_steps_per_s": args.iterations / apex,
                "speedup": serial / apex,
                "learning_phase": {"serial": s, "apex": a, "speedup": a["steps_per_s"] / s["steps_per_s"]},
            }
        )
        runs += [serial_dir, apex_dir]
    labels = [f"{kind} s{seed}" for seed in args.seeds for kind in ("serial", "1 actor + learner")]
    pushgrasp("plot", *runs, "--labels", *labels, "--out", work / "train-plots")
    return {
        "command": f"pushgrasp train --preset fast --iterations {args.iterations} --seed S [--workers 1]",
        "serial_torch_threads": CPUS,
        "learner_torch_threads": args.learner_threads,
        "runs": rows,
        "mean_speedup": statistics.fmean(r["speedup"] for r in rows),
        "mean_learning_phase_speedup": statistics.fmean(r["learning_phase"]["speedup"] for r in rows),
        "plots": str(work / "train-plots"),
    }


def bench_compare(args: argparse.Namespace, work: Path) -> dict:
    common = ["compare", "--agents", "medqn,vpg,heuristic", "--seeds", "1,2", "--iterations",
              args.compare_iterations, "--protocol", "clutter", "--trials", 5, "--objects", 10, "--no-progress",
              "--set", "training.eval_every=0"]  # fmt: skip
    outs = {"serial_1_thread": work / "compare-serial-t1", "workers": work / "compare-workers",
            "serial_all_cpus": work / "compare-serial"}  # fmt: skip
    threads = {"serial_1_thread": 1, "workers": 1, "serial_all_cpus": CPUS}
    walls = {}
    for name, out in outs.items():
        shutil.rmtree(out, ignore_errors=True)
        workers = ["--workers", CPUS] if name == "workers" else []
        walls[name] = pushgrasp(*common, f"training.torch_threads={threads[name]}", *workers, "--out", out)
    tables = {k: (d / "compare.md").read_text().replace(str(d), "OUT") for k, d in outs.items()}
    return {
        "command": " ".join(map(str, common)) + " training.torch_threads=T [--workers W]",
        "workers": CPUS,
        **{f"{k}_s": v for k, v in walls.items()},
        "speedup": walls["serial_1_thread"] / walls["workers"],
        "speedup_vs_all_cpus": walls["serial_all_cpus"] / walls["workers"],
        "same_tables": tables["serial_1_thread"] == tables["workers"],
        "same_tables_as_all_cpus_serial": tables["serial_all_cpus"] == tables["workers"],
    }


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--parts", default="profile,evaluate,train,compare")
    parser.add_argument("--checkpoint", help="the evaluated checkpoint (default: the profile part's)")
    parser.add_argument("--profile-iterations", type=int, default=200)
    parser.add_argument("--learner-threads", type=int, default=CPUS,
                        help="the learner's torch threads in train (default: the CPUs, as torch's default)")  # fmt: skip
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
    if "evaluate" in parts and args.checkpoint is None and "profile" not in parts:
        parser.error("evaluate needs --checkpoint, or the profile part (whose run it then evaluates)")
    benches = {
        "profile": bench_profile,
        "evaluate": bench_evaluate,
        "train": bench_train,
        "compare": bench_compare,
    }
    report = {"machine": machine(), "command": " ".join(sys.argv), "targets": TARGETS}
    for part in (p for p in TARGETS if p in parts):  # profile first: evaluate may use its checkpoint
        report[part] = benches[part](args, args.work_dir)
        if part == "profile":
            args.checkpoint = args.checkpoint or report[part]["checkpoint"]
            print(f"profile: ceiling ×{report[part]['ceiling_speedup']:.2f} on {CPUS} CPUs", flush=True)
            continue
        figure = report[part].get("speedup", report[part].get("mean_speedup"))
        print(f"{part}: ×{figure:.2f} (target ≥ ×{TARGETS[part]})", flush=True)
        write_json(args.out, report)  # what is measured so far is kept
    write_json(args.out, report)
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
