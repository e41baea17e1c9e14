"""Does a network option learn as well as the one it replaces? Final checkpoints of two sets of training runs
evaluated on the same scenes, side by side, and their learning curves overlaid.

    python -m benchmarks.study.same_learning --baseline runs/old-s1 runs/old-s2 --candidate runs/new-s1 ... \
        [--baseline-label rotate=input] [--candidate-label rotate=features] [--trials 30] [--seed 7] \
        [--curve-iterations 1000] --out docs/results/cheaper-iteration

Each run's final checkpoint plays ``pushgrasp evaluate --protocol clutter --objects 10 --trials N --seed S
--repeat-radius 0`` (10 held-out unknown-test objects, the plain argmax) into ``OUT/<run>/clutter.json``
(kept: a second call reuses it, so runs can be added as they finish), then ``OUT/summary.json`` and
``summary.md`` give every run's completion and grasp success and each set's mean ± sd and range, the
verdict (the candidate's mean inside the baseline runs' range), and ``OUT/curves.png`` overlays the rolling
grasp success (last 200 grasps, mean over each set's seeds with the per-seed range as a band) over the first
``--curve-iterations`` iterations, and ``summary.md`` tabulates each run's training grasp success per 100
iterations over them. ``--also LABEL=LOG`` adds training logs to the curves and that table only (runs whose
checkpoints are gone). The runs' ``config.json`` and ``log.csv.gz`` are copied beside, so a set can be completed
in a later session: a run given as such a stored directory (``OUT/<run>``, holding ``clutter.json`` and
``log.csv.gz``, no checkpoints) counts with its stored result.
"""

from __future__ import annotations

import argparse
import gzip
import json
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

from benchmarks.common import write_json
from pushgrasp.evaluation.plots import read_training_log
from pushgrasp.io import atomic_write_text
from pushgrasp.study.plots import plot_curves


def _stored(run: Path) -> bool:
    """Whether ``run`` is a stored result directory (this script's ``OUT/<run>``) rather than a training run."""
    return (
        not (run / "checkpoints").is_dir()
        and (run / "clutter.json").is_file()
        and (run / "log.csv.gz").is_file()
    )


def _log_path(run: Path) -> Path:
    return run / "log.csv.gz" if _stored(run) else run


def evaluate_run(run: Path, out: Path, trials: int, seed: int) -> dict:
    """The final checkpoint's clutter result (evaluated once; reused when ``out`` has it)."""
    if _stored(run):
        if run.resolve() != out.resolve():
            shutil.copytree(run, out, dirs_exist_ok=True)
        return json.loads((run / "clutter.json").read_text())
    result_path = out / "clutter.json"
    if not result_path.is_file():
        out.mkdir(parents=True, exist_ok=True)
        command = [
            sys.executable, "-m", "pushgrasp", "evaluate", "--checkpoint", str(run), "--protocol", "clutter",
            "--objects", "10", "--trials", str(trials), "--seed", str(seed), "--repeat-radius", "0",
            "--torch-threads", "1", "--no-progress", "--out", str(result_path),
        ]  # fmt: skip
        subprocess.run(command, check=True, capture_output=True, text=True)
    for name in ("config.json",):
        if (run / name).is_file():
            shutil.copyfile(run / name, out / name)
    log = run / "log.csv"
    if log.is_file():
        with log.open("rb") as src, gzip.open(out / "log.csv.gz", "wb") as dst:
            shutil.copyfileobj(src, dst)
    return json.loads(result_path.read_text())


def _stats(values: list[float]) -> dict:
    return {
        "mean": statistics.fmean(values),
        "sd": statistics.stdev(values) if len(values) > 1 else None,
        "min": min(values),
        "max": max(values),
        "n": len(values),
    }


def _fmt(stats: dict) -> str:
    sd = "" if stats["sd"] is None else f" ± {stats['sd']:.1f}"
    return f"{stats['mean']:.1f}{sd} ({stats['min']:.1f}–{stats['max']:.1f}, n={stats['n']})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--baseline", type=Path, nargs="+", required=True, help="run directories")
    parser.add_argument("--candidate", type=Path, nargs="+", required=True, help="run directories")
    parser.add_argument("--baseline-label", default="baseline")
    parser.add_argument("--candidate-label", default="candidate")
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--curve-iterations", type=int, default=1000)
    parser.add_argument("--also", nargs="*", default=[], metavar="LABEL=LOG", help="curve-only training logs")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    also: list[tuple[str, Path]] = []
    for item in args.also:
        label, sep, path = item.partition("=")
        if not sep or not Path(path).is_file():
            parser.error(f"--also takes LABEL=LOG with LOG a training log file, got {item!r}")
        also.append((label, Path(path)))
    for run in [*args.baseline, *args.candidate]:
        if not (run / "checkpoints").is_dir() and not _stored(run):
            parser.error(
                f"{run} is neither a training run directory (no checkpoints/) nor a stored result "
                "(clutter.json and log.csv.gz)"
            )
    sets = {args.baseline_label: args.baseline, args.candidate_label: args.candidate}
    summary: dict = {"protocol": {"protocol": "clutter", "objects": 10, "object_set": "unknown-test",
                                  "trials": args.trials, "seed": args.seed, "repeat_radius": 0.0},
                     "sets": {}}  # fmt: skip
    groups: dict[str, list[dict]] = {}
    lines = ["| set | run | iterations | completion | grasp success |", "|---|---|---|---|---|"]
    for label, runs in sets.items():
        rows = []
        for run in runs:
            result = evaluate_run(run, args.out / run.name, args.trials, args.seed)
            log = read_training_log(_log_path(run))
            iterations = len(log)
            rows.append({"run": run.name, "iterations": iterations, "completion": result["completion"],
                         "grasp_success": result["grasp_success"]})  # fmt: skip
            lines.append(
                f"| {label} | {run.name} | {iterations} | {result['completion']:.1f} | {result['grasp_success']:.1f} |"
            )
            groups.setdefault(label, []).append({"log": _first(log, args.curve_iterations)})
        summary["sets"][label] = {
            "runs": rows,
            "grasp_success": _stats([r["grasp_success"] for r in rows]),
            "completion": _stats([r["completion"] for r in rows]),
        }
    base = summary["sets"][args.baseline_label]["grasp_success"]
    cand = summary["sets"][args.candidate_label]["grasp_success"]
    inside = base["min"] <= cand["mean"] <= base["max"] or cand["mean"] >= base["max"]
    summary["verdict"] = {
        "candidate_mean_in_or_above_baseline_range": inside,
        "rule": "the candidate's mean grasp success inside the baseline runs' range (or above it)",
    }
    lines += ["", "| set | grasp success, mean ± sd (range) | completion |", "|---|---|---|"]
    for label in sets:
        s = summary["sets"][label]
        lines.append(f"| {label} | {_fmt(s['grasp_success'])} | {_fmt(s['completion'])} |")
    lines += ["", f"Verdict: {args.candidate_label}'s mean {'is' if inside else 'is NOT'} within (or above) "
              f"{args.baseline_label}'s range."]  # fmt: skip
    logs = [(label, read_training_log(_log_path(run))) for label, runs in sets.items() for run in runs]
    for label, path in also:
        log = read_training_log(path)
        logs.append((label, log))
        groups.setdefault(label, []).append({"log": _first(log, args.curve_iterations)})
    lines += ["", *_windows(logs, args.curve_iterations)]
    curves = plot_curves(groups, args.out / "curves.png", window=200)
    summary["curves"] = None if curves is None else curves.name
    write_json(args.out / "summary.json", summary)
    atomic_write_text(args.out / "summary.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def _windows(logs: list, iterations: int, width: int = 100) -> list[str]:
    """Markdown rows: each log's training grasp success (%) per ``width`` iterations up to ``iterations``."""
    import numpy as np

    edges = list(range(0, iterations, width))
    head = "| set | log | " + " | ".join(f"{a + 1}–{a + width}" for a in edges) + " |"
    rows = [
        f"Training grasp success (%, ε-greedy and Boltzmann acting) per {width} iterations:",
        "",
        head,
        "|---|---|" + "---|" * len(edges),
    ]
    for label, log in logs:
        cells = []
        for a in edges:
            grasp = log.primitive[a : a + width] == 1
            done = np.nan_to_num(log.grasp_success[a : a + width][grasp])
            cells.append(f"{100 * done.mean():.0f}" if grasp.sum() >= 10 else "–")
        rows.append(f"| {label} | {log.path.parent.name or log.path.name} | " + " | ".join(cells) + " |")
    return rows


def _first(log, iterations: int):
    """``log`` cut to its first ``iterations`` rows (every per-iteration array)."""
    from dataclasses import fields, replace

    import numpy as np

    cut = {
        f.name: getattr(log, f.name)[:iterations]
        for f in fields(log)
        if isinstance(getattr(log, f.name), np.ndarray)
    }
    return replace(log, **cut)


if __name__ == "__main__":
    sys.exit(main())
