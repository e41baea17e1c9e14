"""Same behaviour before and after a refactor: seeded training logs and the shipped model's figures.

Checks out ``--base`` (a git revision) into a temporary worktree and runs the same commands with its code
and with this tree's: 50 (vpg: 30) seeded training iterations of ``medqn``, ``vpg`` and the ``heuristic``
rule agent (``--logs``), and the shipped model on 30 clutter tables of 10 unknown-test objects and on
VPG's 11 cases × 3 (``--figures``; minutes). Training logs must be identical apart from the wall-clock
columns; result documents identical apart from wall times (both read through ``load_result``, so a change
of the JSON's shape alone does not count as a difference).

    python -m benchmarks.checks.same_behaviour --base HEAD~3 --logs --figures --out benchmarks/results/same_behaviour.json
    python -m benchmarks.checks.same_behaviour --compare-logs RUN_A RUN_B   # two runs' logs (dirs or CSVs, gzipped or not)
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.common import machine, write_json
from pushgrasp.evaluation.plots import log_rows
from pushgrasp.evaluation.report import load_result
from pushgrasp.runs.logs import TIMING_COLUMNS

REPO = Path(__file__).resolve().parents[2]
TRAININGS = {
    "medqn": ["--agent", "medqn", "--iterations", "50", "--set", "training.torch_threads=1",
              "training.learning_starts=10", "training.eval_every=25", "training.eval_episodes=1"],
    "vpg": ["--agent", "vpg", "--iterations", "30", "--set", "training.torch_threads=1", "training.learning_starts=10"],
    "heuristic": ["--agent", "heuristic", "--iterations", "50"],
}  # fmt: skip
EVALUATIONS = {
    "clutter": ["--protocol", "clutter", "--objects", "10", "--trials", "30", "--seed", "7"],
    "cases": ["--protocol", "cases", "--trials", "3", "--seed", "7"],
}


def _pushgrasp(src: Path, args: list[str]) -> None:
    env = {**os.environ, "PYTHONPATH": str(src)}
    cmd = [sys.executable, "-m", "pushgrasp.cli", *args]
    result = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({src}):\n{result.stderr[-2000:]}")


def _log_rows(path: Path) -> list[dict[str, str]]:
    return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in log_rows(path)]


def _figures(path: Path) -> dict:
    """A result without its wall-clock parts."""
    doc = load_result(path)
    wall = {"wall_grasps_per_hour", "wall_seconds_per_object"}
    trials = [{k: v for k, v in t.items() if k != "wall_seconds"} for t in doc["trials"]]
    groups = {g: {k: v for k, v in row.items() if k not in wall} for g, row in doc["by_group"].items()}
    intervals = {k: v for k, v in doc["intervals"].items() if k not in wall}
    kept = {k: v for k, v in doc.items() if k not in wall | {"trials", "by_group", "intervals"}}
    return {**kept, "trials": trials, "by_group": groups, "intervals": intervals}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", help="git revision to compare against")
    parser.add_argument("--compare-logs", nargs=2, type=Path, metavar=("A", "B"),
                        help="only say whether two training logs are identical apart from the timing columns")  # fmt: skip
    parser.add_argument("--logs", action="store_true", help="seeded training logs")
    parser.add_argument(
        "--figures", action="store_true", help="the shipped model's clutter and cases figures"
    )
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks/results/same_behaviour.json")
    args = parser.parse_args()
    if args.compare_logs:
        a, b = (_log_rows(p) for p in args.compare_logs)
        differ = [i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y]
        same = len(a) == len(b) and not differ
        first = f"; first differing row {differ[0]}" if differ else ""
        print(
            f"{len(a)} and {len(b)} rows: {'identical' if same else 'DIFFERENT'} (timing columns aside){first}"
        )
        return 0 if same else 1
    if args.base is None:
        parser.error("--base is required (or --compare-logs A B)")
    report: dict = {"machine": machine(), "base": args.base, "command": " ".join(sys.argv), "checks": {}}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        base = work / "base"
        subprocess.run(
            ["git", "-C", str(REPO), "worktree", "add", "--detach", str(base), args.base], check=True
        )
        try:
            trees = {"base": base / "src", "this": REPO / "src"}
            if args.logs:
                for name, extra in TRAININGS.items():
                    for tree, src in trees.items():
                        run = ["train", "--preset", "fast", "--seed", "3", "--no-progress", "--run-dir"]
                        _pushgrasp(src, [*run, str(work / tree / name), *extra])
                    same = _log_rows(work / "base" / name / "log.csv") == _log_rows(
                        work / "this" / name / "log.csv"
                    )
                    report["checks"][f"log:{name}"] = same
                    print(f"log.csv of {name}: {'identical' if same else 'DIFFERENT'} (timing columns aside)")
            if args.figures:
                for name, extra in EVALUATIONS.items():
                    for tree, src in trees.items():
                        out = work / tree / f"{name}.json"
                        evaluate = [
                            "evaluate",
                            "--checkpoint",
                            "default",
                            "--torch-threads",
                            "1",
                            "--no-progress",
                        ]
                        _pushgrasp(src, [*evaluate, *extra, "--out", str(out)])
                    a, b = _figures(work / "base" / f"{name}.json"), _figures(work / "this" / f"{name}.json")
                    report["checks"][f"figures:{name}"] = a == b
                    report[name] = {k: a[k] for k in ("completion", "grasp_success", "action_efficiency")}
                    print(f"shipped model, {name}: {'identical' if a == b else 'DIFFERENT'} {report[name]}")
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(base)], check=False)
    write_json(args.out, report)
    return 0 if all(report["checks"].values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
