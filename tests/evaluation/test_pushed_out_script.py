"""benchmarks/physics/pushed_out.py runs end to end and traces every block its trials push out."""

import json
import subprocess
import sys
from pathlib import Path

from benchmarks.physics.pushed_out import how_it_left, summarize

REPO = Path(__file__).resolve().parents[2]
SCRIPT = [sys.executable, "-m", "benchmarks.physics.pushed_out"]
"""The script, run as a module from the repository root (``cwd=REPO``)."""


def test_a_lost_block_is_classed_by_how_it_left_rising_first():
    def lost(rose_mm, top_speed, from_edge_mm):
        return {"rose_mm": rose_mm, "top_speed": top_speed, "from_edge_mm": from_edge_mm, "primitive": "grasp",
                "class": "cube", "from_action_mm": 20.0}  # fmt: skip

    records = [lost(34.3, 0.76, 129.6), lost(0.0, 1.7, 121.4), lost(0.0, 0.08, 0.1), lost(0.0, 0.3, 16.6),
               lost(12.0, 1.5, 0.0)]  # fmt: skip
    assert [how_it_left(r) for r in records] == ["rose", "flung", "near_edge", "other", "rose"]
    trials = [{"pushed_out": 3}, {"pushed_out": 0}, {"pushed_out": 2}]
    summary = summarize(trials, records)
    assert summary["by_how"] == {"rose": 2, "flung": 1, "near_edge": 1, "other": 1}
    assert (summary["pushed_out"], summary["traced"], summary["trials_losing_blocks"]) == (5, 5, 2)


def test_the_script_replays_trials_and_accounts_for_every_block_pushed_out(tmp_path):
    out = tmp_path / "lost.json"
    command = [*SCRIPT, "--agent", "heuristic", "--objects", "3", "--trials", "2",
               "--max-actions", "3", "--out", str(out)]  # fmt: skip
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    document = json.loads(out.read_text())
    assert [t["trial"] for t in document["trials"]] == [0, 1]
    assert all(t["traced"] == t["pushed_out"] for t in document["trials"])
    assert document["summary"]["traced"] == document["summary"]["pushed_out"] == len(document["lost"])
    assert all(len(t["outcomes"]) == t["actions"] <= 3 for t in document["trials"])
    again = subprocess.run([*SCRIPT, "--summarize", str(out)], cwd=REPO, capture_output=True, text=True,
                           timeout=120, check=False)  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert json.loads(out.read_text())["summary"] == document["summary"]
