"""``pushgrasp evaluate --workers``: the serial result from a local Ray the command starts and stops, and
a clear refusal of more workers than CPUs (no Ray fixture here: each command starts its own)."""

import json

import pytest

from cli_helpers import pushgrasp, without_wall_times

pytest.importorskip("ray", reason="--workers needs Ray: pip install -e '.[ray]'")


def test_cli_workers_writes_the_same_result(tmp_path):
    common = ["evaluate", "--agent", "heuristic", "--protocol", "clutter", "--trials", "2", "--objects", "2",
              "--seed", "3", "--no-progress"]  # fmt: skip
    pushgrasp(*common, "--out", tmp_path / "s.json")
    pushgrasp(*common, "--workers", "2", "--out", tmp_path / "p.json")
    serial, parallel = (json.loads((tmp_path / name).read_text()) for name in ("s.json", "p.json"))
    assert without_wall_times(parallel) == without_wall_times(serial)


def test_cli_refuses_more_workers_than_cpus_before_any_trial(tmp_path):
    result = pushgrasp(
        "evaluate", "--agent", "heuristic", "--protocol", "clutter", "--trials", "2", "--workers", "999",
        "--out", tmp_path / "r.json", check=False,
    )  # fmt: skip
    assert result.returncode != 0 and "999 workers × 1 CPU need 999 CPUs" in result.stderr
    assert not (tmp_path / "r.json").exists()
