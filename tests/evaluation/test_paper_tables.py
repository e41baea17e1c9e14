"""benchmarks/paper_tables.py: the study's tables from a hand-made store, and the verdict rule."""

import json
import sys
from pathlib import Path

import pytest

from pushgrasp.agents.rollout import EpisodeStats
from pushgrasp.evaluation.report import build_result

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from paper_tables import separable, spread, write_tables


def _trial(successes: int) -> EpisodeStats:
    outcomes = "G" * successes + "f" * (10 - successes)
    return EpisodeStats(
        scene="clutter-10", objects=10, actions=10, grasp_attempts=10, grasp_successes=successes,
        cleared=successes == 10, sim_seconds=10.0, wall_seconds=5.0, outcomes=outcomes,
    )  # fmt: skip


def _unit(store: Path, agent: str, seed: int | None, successes: list[int]) -> None:
    root = store / (agent if seed is None else f"{agent}-s{seed}")
    (root / "results").mkdir(parents=True)
    result = build_result("clutter", agent, None, 0, [_trial(k) for k in successes])
    (root / "results" / "clutter.json").write_text(json.dumps(result))
    (root / "unit.json").write_text(json.dumps({"agent": agent, "seed": seed, "iterations": 2500}))


def test_tables_give_the_mean_sd_and_range_over_seeds_and_a_verdict(tmp_path):
    store, out = tmp_path / "store", tmp_path / "out"
    for seed, successes in ((1, [9, 10]), (2, [10, 10]), (3, [9, 9])):  # GS 95, 100, 90 %
        _unit(store, "medqn", seed, successes)
    for seed, successes in ((1, [8, 8]), (2, [7, 9]), (3, [8, 6])):  # GS 80, 80, 70 %
        _unit(store, "vpg", seed, successes)
    _unit(store, "heuristic", None, [10, 9])  # 95 %
    (store / ".vpg-s4.tmp").mkdir()  # a unit being stored is not a seed
    (store / ".vpg-s4.tmp" / "unit.json").write_text(json.dumps({"agent": "vpg", "seed": 4}))
    written = write_tables(store, out)
    assert out / "tables.md" in written and (out / "plots" / "table4-clutter.png").exists()
    text = (out / "tables.md").read_text()
    assert (
        "| medqn | 3 | 50.0 ± 50.0 (0.0–100.0) | 95.0 ± 5.0 (90.0–100.0) |" in text
    )  # completion 50, 100, 0
    assert "| vpg | 3 | 0.0 ± 0.0 (0.0–0.0) | 76.7 ± 5.8 (70.0–80.0) |" in text
    assert "| heuristic | rule | 50.0 | 95.0 |" in text
    assert "| ME-DQN above vpg | yes | 95.0, 100.0, 90.0 | 80.0, 80.0, 70.0 |" in text
    assert "| ME-DQN above heuristic | not separable at 3 seeds |" in text
    document = json.loads((out / "tables.json").read_text())
    assert document["units"]["vpg"] == ["vpg-s1", "vpg-s2", "vpg-s3"]


@pytest.mark.parametrize(
    "a, b, rules, verdict",
    [
        ([3, 4, 5], [1, 2, 2.5], (False, False), "yes"),
        ([1, 2, 2.5], [3, 4, 5], (False, False), "no"),
        ([1, 4, 5], [3, 4, 5], (False, False), "not separable at 3 seeds"),
        ([3, 4], [1, 2], (False, False), "not separable at 2 seeds"),  # too few seeds for either answer
        ([3, 4, 5], [2], (False, True), "yes"),
        ([3, 4, 5], [], (False, True), "not measured yet"),
    ],
)
def test_separable(a, b, rules, verdict):
    assert separable(a, b, *rules) == verdict


def test_spread_of_one_value_has_no_sd_and_unknowns_are_counted_apart():
    assert spread([4.0])["sd"] is None
    stat = spread([1.0, None, 3.0])
    assert (stat["mean"], stat["n"], stat["values"]) == (2.0, 2, [1.0, None, 3.0])
