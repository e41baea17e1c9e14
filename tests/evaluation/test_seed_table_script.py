"""benchmarks/study/seed_table.py: each run's figures and their spread over seeds, from its result JSONs."""

import json
import subprocess
import sys
from pathlib import Path

from benchmarks.study.seed_table import markdown, read_runs

REPO = Path(__file__).resolve().parents[2]
SCRIPT = [sys.executable, "-m", "benchmarks.study.seed_table"]
"""The script, run as a module from the repository root (``cwd=REPO``)."""


def _cases(completion, gs, efficiency, pushes):
    return {"vpg_completion": completion, "vpg_grasp_success": gs, "vpg_action_efficiency": efficiency,
            "trials": [{"pushes": p} for p in pushes]}  # fmt: skip


def test_runs_read_per_seed_and_spread_over_seeds(tmp_path):
    for name, doc in (
        ("vpg-depth-s1", _cases(100.0, 80.0, 60.0, [0, 2, 1])),
        ("vpg-depth-s2", _cases(90.0, None, 50.0, [0])),
    ):
        (tmp_path / name).mkdir()
        (tmp_path / name / "cases.json").write_text(json.dumps(doc))
    (tmp_path / "vpg-depth-s2" / "tight.json").write_text(
        json.dumps({"completion": 40.0, "trials": [{"pushes": 3}]})
    )
    (tmp_path / "plots").mkdir()  # not a run folder: skipped
    runs = read_runs(tmp_path)
    assert list(runs) == ["vpg-depth"] and sorted(runs["vpg-depth"]) == [1, 2]
    s1, s2 = runs["vpg-depth"][1], runs["vpg-depth"][2]
    assert s1["cases with a push"] == 2.0 and s1["tight completion"] is None
    assert s2["cases GS (VPG's rules)"] is None and s2["tight pushes"] == 3.0
    table = markdown(runs)
    assert "| vpg-depth seed 1 | 100.0 | 80.0 | 60.0 | 2.0 | – |" in table
    assert "| **vpg-depth, 2 seeds** | 95.0 ± 7.1 (90.0–100.0) | 80.0 [1 none] |" in table


def test_the_script_writes_its_json_and_refuses_a_folder_without_runs(tmp_path):
    (tmp_path / "medqn-s3").mkdir()
    out = tmp_path / "seeds.json"
    done = subprocess.run([*SCRIPT, str(tmp_path), "--out", str(out)], cwd=REPO, capture_output=True,
                          text=True, timeout=120, check=False)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert json.loads(out.read_text())["runs"]["medqn"]["3"]["tight completion"] is None
    empty = tmp_path / "empty"
    empty.mkdir()
    refused = subprocess.run([*SCRIPT, str(empty)], cwd=REPO, capture_output=True, text=True, timeout=120,
                             check=False)  # fmt: skip
    assert refused.returncode == 2 and "no AGENT-sSEED run folders" in refused.stderr
