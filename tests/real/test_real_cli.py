"""``pushgrasp real check`` and ``pushgrasp real run`` as a user runs them, against the fake hardware."""

import json
import re

import pytest

from cli_helpers import pushgrasp

pytestmark = pytest.mark.slow  # subprocesses driving the simulated UR5


def test_check_reports_every_device_ready():
    result = pushgrasp("real", "check", "--fake-hardware")
    assert "safety mode normal" in result.stdout and "remote control on" in result.stdout
    assert (
        "gripper: active" in result.stdout
        and "fx 615.0" in result.stdout
        and result.stdout.endswith("ready\n")
    )


def test_the_jaka_arm_checks_and_runs_through_the_same_commands(tmp_path):
    result = pushgrasp("real", "check", "--fake-hardware", "--arm", "jaka")
    assert "arm: JAKA at 127.0.0.1: emergency stop released" in result.stdout and result.stdout.endswith(
        "ready\n"
    )
    out = tmp_path / "jaka"
    pushgrasp("real", "run", "--fake-hardware", "--fake-table", "wood", "--arm", "jaka", "--agent", "heuristic",
              "--objects", 2, "--trials", 2, "--depth-filter", "median-level-far", "--out", out, "--yes")  # fmt: skip
    document = json.loads((out / "result.json").read_text())
    assert document["protocol"] == "real+median-level-far"  # the filter the command named, in the label
    trials = document["trials"]
    # the fake table is laid again for the second trial, as a person would; a wooden table changes nothing for
    # a policy that reads depth only
    assert [(t["cleared"], t["grasp_successes"] >= 2) for t in trials] == [(True, True)] * 2


def test_run_clears_the_fake_table_and_writes_what_evaluate_writes(tmp_path):
    out = tmp_path / "run"
    result = pushgrasp(
        "real", "run", "--fake-hardware", "--agent", "heuristic", "--objects", 10, "--out", out, "--yes"
    )
    document = json.loads((out / "result.json").read_text())
    (trial,) = document["trials"]
    assert trial["cleared"] and trial["grasp_successes"] >= 8 and document["protocol"] == "real"
    assert (out / "trial-000.gif").stat().st_size > 0
    assert "trial 1:" in result.stdout and "grasped" in result.stderr  # one line per action


def test_a_dry_run_prints_the_motions_moves_nothing_and_writes_nothing_over_a_real_result(tmp_path):
    out = tmp_path / "run"
    pushgrasp("real", "run", "--fake-hardware", "--agent", "heuristic", "--objects", 3, "--out", out, "--yes")
    real = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert json.loads(real["result.json"])["trials"][0]["cleared"]
    result = pushgrasp("real", "run", "--fake-hardware", "--agent", "heuristic", "--objects", 3, "--max-actions", 2,
                       "--out", out, "--dry-run")  # fmt: skip
    assert "dry run: moveL(" in result.stderr and "dry run: SET POS" in result.stderr
    assert "trial 1 (dry run): 2 actions planned, nothing moved" in result.stdout
    assert f"dry run: nothing written to {out}" in result.stdout
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == real  # the real result stands


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--agent", "heuristic", "--out", "OUT"], "--robot-ip is required"),
        (
            ["run", "--agent", "heuristic", "--robot-ip", "10.0.0.2", "--out", "OUT"],
            "--calibration is required",
        ),
        (["check"], "--robot-ip is required"),
        (["check", "--arm", "kuka"], r"unknown arm 'kuka'; expected one of \['jaka', 'ur'\]"),
        (
            ["run", "--fake-hardware", "--agent", "heuristic", "--out", "OUT", "--cell", "CELL"],
            "unknown keys \\['speeed'\\]",
        ),
    ],
)
def test_bad_requests_are_refused_before_anything_moves(tmp_path, args, message):
    (tmp_path / "cell.json").write_text('{"speeed": 0.1}')
    args = [
        str(tmp_path / "out") if a == "OUT" else str(tmp_path / "cell.json") if a == "CELL" else a
        for a in args
    ]
    result = pushgrasp("real", *args, check=False)
    assert result.returncode == 2
    assert re.search(message, result.stderr), result.stderr
