"""The learning criteria (docs/results/history/benchmarks-sim1.md, *Learning that holds*), from training runs
and evaluation results.

    python -m benchmarks.study.learning_criteria --runs RUN [RUN ...] [--results R.json ...] [--probes P.json ...]
        [--out benchmarks/results/learning_criteria.json]

Per run (its ``log.csv``): the rolling training grasp success over the last ≤ 200 grasps
(``pushgrasp.evaluation.plots.rolling_grasp_success``), its peak once 200 grasps exist, its minimum and mean
over the run's last 500 iterations and the peak's gap to that minimum ("no decline": within 3 points); pushes
per 100 actions over the last 500 iterations; the mean policy entropy (nats) over them. Per result file
(``pushgrasp evaluate --out``): completion, grasp success, action efficiency (ours) and VPG's rules, pushes per
trial. Per probe file (``pushgrasp diagnose --out``): the mean of max Q − achieved return and the steps whose max
Q exceeds the return bound. Prints a table of each and writes them as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from benchmarks.common import machine, write_json
from pushgrasp.evaluation.plots import grasps_seen, read_training_log, rolling_grasp_success
from pushgrasp.evaluation.report import load_result
from pushgrasp.runs.logs import read_csv_rows

WINDOW = 200
TAIL = 500


def run_figures(run: Path) -> dict:
    log = read_training_log(run)
    rolling = rolling_grasp_success(log.primitive, log.grasp_success, window=WINDOW)
    full = grasps_seen(log.primitive, log.grasp_success) >= WINDOW
    tail = slice(max(0, len(log) - TAIL), len(log))
    peak_at = int(np.nanargmax(np.where(full, rolling, np.nan))) if full.any() else -1
    rows = read_csv_rows(log.path)[tail]
    entropy = [float(r["policy_entropy"]) for r in rows if r.get("policy_entropy") not in (None, "")]
    pushes = sum(r["primitive"] == "push" for r in rows)
    figures = {
        "run": str(run),
        "iterations": len(log),
        "peak_rolling_grasp_success": float(rolling[peak_at]) if peak_at >= 0 else None,
        "peak_iteration": int(log.iteration[peak_at]) if peak_at >= 0 else None,
        "last_500_min": float(np.nanmin(rolling[tail])),
        "last_500_mean": float(np.nanmean(rolling[tail])),
        "final_rolling_grasp_success": float(rolling[-1]),
        "pushes_per_100_actions_last_500": 100.0 * pushes / max(len(rows), 1),
        "mean_policy_entropy_last_500": float(np.mean(entropy)) if entropy else None,
    }
    if figures["peak_rolling_grasp_success"] is not None:
        figures["peak_minus_last_500_min"] = figures["peak_rolling_grasp_success"] - figures["last_500_min"]
    return figures


def result_figures(path: Path) -> dict:
    result = load_result(path)  # a result of the older format comes back in the current one
    trials = result["trials"]
    return {
        "result": str(path),
        "protocol": result["protocol"],
        "trials": len(trials),
        **{k: result[k] for k in ("completion", "grasp_success", "action_efficiency")},
        **{k: result[k] for k in ("vpg_completion", "vpg_grasp_success", "vpg_action_efficiency")},
        "pushes_per_trial": float(np.mean([t["pushes"] for t in trials])),
        "trials_with_a_push": int(sum(t["pushes"] > 0 for t in trials)),
    }


def probe_figures(path: Path) -> dict:
    probe = json.loads(path.read_text())
    sparse = [r for r in probe["rows"] if r["objects"] <= 3]
    return {
        "probe": str(path),
        "steps": probe["steps"],
        "mean_error": probe["mean_error"],
        "mean_abs_error": probe["mean_abs_error"],
        "above_bound": probe["above_bound"],
        "sparse_mean_error": float(np.mean([r["mean_error"] for r in sparse])) if sparse else None,
    }


def _fmt(value) -> str:
    if value is None:
        return "–"
    return f"{value:.1f}" if isinstance(value, float) else str(value)


def _table(rows: list[dict], keys: list[str]) -> str:
    lines = ["| " + " | ".join(keys) + " |", "|" + " --- |" * len(keys)]
    lines += ["| " + " | ".join(_fmt(r.get(k)) for k in keys) + " |" for r in rows]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", type=Path, nargs="*", default=[])
    parser.add_argument("--results", type=Path, nargs="*", default=[])
    parser.add_argument("--probes", type=Path, nargs="*", default=[])
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/learning_criteria.json"))
    args = parser.parse_args()
    runs = [run_figures(r) for r in args.runs]
    results = [result_figures(r) for r in args.results]
    probes = [probe_figures(p) for p in args.probes]
    if runs:
        print(_table(runs, list(runs[0])))
        print()
    if results:
        print(_table(results, list(results[0])))
        print()
    if probes:
        print(_table(probes, list(probes[0])))
    write_json(args.out, {"machine": machine(), "command": " ".join(sys.argv), "runs": runs,
                          "results": results, "probes": probes})  # fmt: skip
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
