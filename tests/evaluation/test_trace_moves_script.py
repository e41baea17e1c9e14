"""benchmarks/physics/trace_moves.py replays an evaluation's trials action by action: what moved, and how fast."""

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCRIPT = [sys.executable, "-m", "benchmarks.physics.trace_moves"]
"""The script, run as a module from the repository root (``cwd=REPO``)."""


def test_the_script_replays_a_trial_and_records_each_actions_top_speed(tmp_path):
    out = tmp_path / "trace.json"
    command = [*SCRIPT, "--checkpoint", "default", "--protocol", "cases", "--trace", "0",
               "--max-actions", "3", "--out", str(out)]  # fmt: skip
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    report = json.loads(out.read_text())
    actions = report["actions"]
    assert 1 <= len(actions) <= 3 and {a["trial"] for a in actions} == {0} and report["trials"] == [0]
    assert all(a["primitive"] in "PG" and a["top_speed"] >= 0.0 for a in actions)
    assert report["thrown"] == sum(a["top_speed"] >= 1.0 for a in actions)
    assert report["thrown_sideways"] == sum(a["top_sideways"] >= 1.0 for a in actions)
    assert all(
        a["top_sideways"] <= a["top_speed"] + 1e-9 and a["top_fall"] <= a["top_speed"] + 1e-9 for a in actions
    )
    assert f"{len(actions)} actions in 1 trial(s)" in done.stdout
    bad = subprocess.run([*SCRIPT, "--checkpoint", "default", "--protocol", "cases", "--trace",
                          "x"], cwd=REPO, capture_output=True, text=True, timeout=600, check=False)  # fmt: skip
    assert bad.returncode == 2 and "--trace must be" in bad.stderr
