"""Subprocess smoke tests of the ``pushgrasp`` command line, as a user runs it."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
CASES = SHARED / "reference" / "vpg" / "test-cases"
BLOCKS = SHARED / "reference" / "vpg" / "blocks"


def pushgrasp(*args, check=True):
    result = subprocess.run(
        [sys.executable, "-m", "pushgrasp", *args], capture_output=True, text=True, timeout=600
    )
    if check:
        assert result.returncode == 0, result.stderr[-2000:]
    return result


def test_run_heuristic_json():
    result = pushgrasp(
        "run",
        "--policy",
        "heuristic",
        "--objects",
        "3",
        "--episodes",
        "2",
        "--resolution",
        "0.004",
        "--max-actions",
        "8",
        "--json",
        "--seed",
        "1",
    )
    report = json.loads(result.stdout)
    assert set(report) == {"episodes", "completion", "grasp_success", "action_efficiency"}
    assert len(report["episodes"]) == 2
    episode = report["episodes"][0]
    for key in ("objects", "actions", "grasp_attempts", "grasp_successes", "pushes", "cleared"):
        assert key in episode
    assert 0 <= report["completion"] <= 100


def test_run_table_and_gif(tmp_path):
    gif = tmp_path / "run.gif"
    result = pushgrasp(
        "run",
        "--policy",
        "random",
        "--objects",
        "2",
        "--episodes",
        "1",
        "--resolution",
        "0.004",
        "--max-actions",
        "3",
        "--save-gif",
        str(gif),
        "--no-progress",
    )
    assert "episode 1:" in result.stdout and "completion" in result.stdout
    assert gif.stat().st_size > 0


@pytest.mark.skipif(not CASES.is_dir(), reason="needs ../shared/reference/vpg")
def test_run_on_a_vpg_case_file():
    case = CASES / "test-10-obj-00.txt"
    result = pushgrasp(
        "run",
        "--policy",
        "heuristic",
        "--case",
        str(case),
        "--mesh-dir",
        str(BLOCKS),
        "--episodes",
        "1",
        "--resolution",
        "0.004",
        "--max-actions",
        "4",
        "--json",
    )
    report = json.loads(result.stdout)
    assert report["episodes"][0]["objects"] == 4  # the four of ten objects that lie inside the workspace


def test_bad_case_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("0.obj 0.1 0.2 0.3 -0.5 0.0 0.03 0 0\n")
    result = pushgrasp("run", "--case", str(bad), "--episodes", "1", check=False)
    assert result.returncode != 0
    assert "bad.txt:1:" in result.stderr and "expected 10 fields" in result.stderr
    missing = pushgrasp("run", "--case", str(tmp_path / "nope.txt"), check=False)
    assert missing.returncode != 0 and "nope.txt" in missing.stderr


def test_bad_arguments_are_rejected():
    result = pushgrasp("run", "--objects", "31", check=False)
    assert result.returncode == 2 and "1..30" in result.stderr
