"""benchmarks/physics/push_change.py: per-bin push change rates from a training log, and a random-push probe."""

import gzip
import json
import subprocess
import sys
from pathlib import Path

from benchmarks.physics.push_change import log_bins
from pushgrasp.evaluation.plots import log_rows

REPO = Path(__file__).resolve().parents[2]
SCRIPT = [sys.executable, "-m", "benchmarks.physics.push_change"]
"""The script, run as a module from the repository root (``cwd=REPO``)."""
HEADER = "iteration,primitive,explored,push_changed_scene\n"


def test_log_bins_count_pushes_changed_and_greedy_per_bin(tmp_path):
    lines = ["0,push,1,0", "1,grasp,0,0", "2,push,0,1", "3,push,1,1", "5,push,0,0"]
    path = tmp_path / "log.csv.gz"
    with gzip.open(path, "wt") as f:
        f.write(HEADER + "\n".join(lines) + "\n")
    bins = log_bins(log_rows(path), 4)
    assert bins == [
        {"start": 0, "pushes": 3, "changed": 2, "greedy": 1, "greedy_changed": 1},
        {"start": 4, "pushes": 1, "changed": 0, "greedy": 1, "greedy_changed": 0},
    ]


def test_the_script_reads_logs_probes_and_refuses_nothing_to_do(tmp_path):
    log = tmp_path / "log.csv"
    log.write_text(HEADER + "0,push,1,1\n")
    out = tmp_path / "probe.json"
    command = [*SCRIPT, "--logs", str(log), "--probe", "1", "--out", str(out)]
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    report = json.loads(out.read_text())
    assert report["logs"][str(log)] == [{"start": 0, "pushes": 1, "changed": 1}]
    probe = report["probe"]
    assert 0 < probe["pushes"] <= 8 and 0 <= probe["changed"] <= probe["pushes"]
    assert sum(v["pushes"] for v in probe["by_scene"].values()) == probe["pushes"]
    refused = subprocess.run(SCRIPT, cwd=REPO, capture_output=True, text=True, timeout=120, check=False)
    assert refused.returncode == 2 and "nothing to do" in refused.stderr
