"""Subprocess smoke tests of the ``pushgrasp`` command line, as a user runs it."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from cli_helpers import pushgrasp
from pushgrasp.sim.objects import BLOCKS_DIR
from pushgrasp.sim.testcases import VPG_TEST_CASES_DIR

REPO = Path(__file__).resolve().parents[1]

HEURISTIC_RUN = ["run", "--policy", "heuristic", "--objects", "3", "--episodes", "2", "--resolution", "0.004"]
HEURISTIC_RUN += ["--max-actions", "8", "--json", "--seed", "1"]


def _without_wall_clock(report: dict) -> dict:
    """The report less each episode's ``wall_seconds``, the one figure two identical runs may differ in."""
    episodes = [{k: v for k, v in e.items() if k != "wall_seconds"} for e in report["episodes"]]
    return {**report, "episodes": episodes}


def test_run_heuristic_json_figures_follow_from_its_episodes():
    report = json.loads(pushgrasp(*HEURISTIC_RUN).stdout)
    assert set(report) == {"episodes", "completion", "grasp_success", "action_efficiency"}
    episodes = report["episodes"]
    assert len(episodes) == 2
    for episode in episodes:
        assert episode["objects"] == 3 and 1 <= episode["actions"] <= 8
        assert episode["pushes"] + episode["grasp_attempts"] == episode["actions"]
        assert 0 <= episode["grasp_successes"] <= episode["grasp_attempts"]
        outcomes = episode["outcomes"]  # one letter per action: G grasped, F/f missed, P/p pushed
        assert len(outcomes) == episode["actions"] and set(outcomes) <= set("GFfPp")
        assert outcomes.count("G") == episode["grasp_successes"]
        assert sum(c in "GFf" for c in outcomes) == episode["grasp_attempts"]
        assert episode["cleared"] or episode["actions"] == 8  # not cleared: it ran out of actions
    # the summary, recomputed from the episodes (the project's rules: means over all episodes, in percent)
    rates = [e["grasp_successes"] / e["grasp_attempts"] if e["grasp_attempts"] else 0.0 for e in episodes]
    efficiency = [min(e["objects"], e["actions"]) / e["actions"] for e in episodes]
    assert report["completion"] == pytest.approx(100 * sum(e["cleared"] for e in episodes) / 2)
    assert report["grasp_success"] == pytest.approx(100 * sum(rates) / 2)
    assert report["action_efficiency"] == pytest.approx(100 * sum(efficiency) / 2)
    assert any(e["grasp_successes"] for e in episodes)  # the heuristic does grasp something in 16 actions

    # seeded: the same command prints the same JSON, bar the wall clock
    again = json.loads(pushgrasp(*HEURISTIC_RUN).stdout)
    assert _without_wall_clock(again) == _without_wall_clock(report)


def test_run_table_and_gif(tmp_path):
    gif = tmp_path / "run.gif"
    result = pushgrasp(
        "run", "--policy", "random", "--objects", "2", "--episodes", "1", "--resolution", "0.004",
        "--max-actions", "3", "--save-gif", gif, "--no-progress",
    )  # fmt: skip
    assert "episode 1:" in result.stdout and "completion" in result.stdout
    assert gif.stat().st_size > 0


def test_run_on_a_vpg_case_file():
    """VPG's first test case and its blocks, as the package ships them, named by path."""
    case = VPG_TEST_CASES_DIR / "test-10-obj-00.txt"
    result = pushgrasp(
        "run", "--policy", "heuristic", "--case", case, "--mesh-dir", BLOCKS_DIR, "--episodes", "1",
        "--resolution", "0.004", "--max-actions", "4", "--json",
    )  # fmt: skip
    report = json.loads(result.stdout)
    assert report["episodes"][0]["objects"] == 4  # the four of ten objects that lie inside the workspace


def test_bad_case_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("0.obj 0.1 0.2 0.3 -0.5 0.0 0.03 0 0\n")
    result = pushgrasp("run", "--case", bad, "--episodes", "1", check=False)
    assert result.returncode != 0
    assert "bad.txt:1:" in result.stderr and "expected 10 fields" in result.stderr
    missing = pushgrasp("run", "--case", tmp_path / "nope.txt", check=False)
    assert missing.returncode != 0 and "nope.txt" in missing.stderr


def test_bad_arguments_are_rejected():
    result = pushgrasp("run", "--objects", "31", check=False)
    assert result.returncode == 2 and "1..30" in result.stderr


def test_no_command_prints_pybullets_build_banner():
    for args in (["--help"], ["evaluate", "--help"], HEURISTIC_RUN):
        result = pushgrasp(*args)
        assert "pybullet build time" not in result.stderr + result.stdout, args


def test_a_benchmark_starts_without_pybullets_banner():
    done = subprocess.run(
        [sys.executable, "-c", "import benchmarks.transfer.bench_transfer"],
        cwd=REPO, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "pybullet build time" not in done.stderr + done.stdout
