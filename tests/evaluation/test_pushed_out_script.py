"""benchmarks/pushed_out.py runs end to end and traces every block its trials push out."""

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "pushed_out.py"


def test_the_script_replays_trials_and_accounts_for_every_block_pushed_out(tmp_path):
    out = tmp_path / "lost.json"
    command = [sys.executable, str(SCRIPT), "--agent", "heuristic", "--objects", "3", "--trials", "2",
               "--max-actions", "3", "--out", str(out)]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    document = json.loads(out.read_text())
    assert [t["trial"] for t in document["trials"]] == [0, 1]
    assert all(t["traced"] == t["pushed_out"] for t in document["trials"])
    assert document["summary"]["traced"] == document["summary"]["pushed_out"] == len(document["lost"])
    assert all(len(t["outcomes"]) == t["actions"] <= 3 for t in document["trials"])
