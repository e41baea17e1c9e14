"""Result documents: formulas and 95 % intervals on hand-made trial logs, the exact JSON schema, tables."""

import json
import math
from pathlib import Path

import pytest
import scipy.stats

from pushgrasp.agents.rollout import EpisodeStats
from pushgrasp.evaluation import intervals
from pushgrasp.evaluation.intervals import (
    RATE_KEYS,
    TIME_KEYS,
    VPG_RATE_KEYS,
    mean_interval,
    rate_stat,
    ratio_interval,
    time_stat,
    wilson_interval,
)
from pushgrasp.evaluation.report import (
    FIGURE_KEYS,
    OLD_RESULT_KEYS,
    RESULT_KEYS,
    TRIAL_KEYS,
    VPG_NOTE,
    aggregate,
    build_result,
    load_result,
    markdown_table,
    trial_record,
    trial_stats,
    upgrade_result,
    validate_result,
)
from pushgrasp.io import atomic_write_json

OLD_RESULTS = Path(__file__).resolve().parents[2] / "benchmarks" / "results" / "learning-holds"


def _trials() -> list[EpisodeStats]:
    return [
        EpisodeStats("cube/a", 10, 10, 10, 10, 0, True, sim_faults=1, sim_seconds=10.0, wall_seconds=1.0),
        EpisodeStats("cube/b", 10, 20, 16, 8, 4, True, sim_seconds=30.0, wall_seconds=2.0),
        EpisodeStats("other/c", 10, 30, 30, 6, 0, False, sim_seconds=50.0, wall_seconds=4.0),
        EpisodeStats("other/d", 5, 5, 0, 0, 5, False, sim_seconds=10.0, wall_seconds=1.0),
    ]


def test_aggregate_values_follow_vpgs_formulas():
    agg = aggregate(_trials())
    assert agg["completion"] == pytest.approx(50.0)
    assert agg["grasp_success"] == pytest.approx(100 * (1.0 + 0.5 + 0.2 + 0.0) / 4)
    assert agg["action_efficiency"] == pytest.approx(100 * (1.0 + 0.5 + 1 / 3 + 1.0) / 4)
    # 24 successful grasps in 100 simulated seconds: 864 per hour, 100/24 s per object
    assert agg["grasps_per_hour"] == pytest.approx(3600 * 24 / 100)
    assert agg["seconds_per_object"] == pytest.approx(100 / 24)
    assert agg["wall_grasps_per_hour"] == pytest.approx(3600 * 24 / 8)
    assert agg["wall_seconds_per_object"] == pytest.approx(8 / 24)
    counted = [k for k in FIGURE_KEYS if k not in ("vpg_grasp_success", "vpg_action_efficiency")]
    assert all(agg["intervals"][k]["n"] == 4 for k in counted)


def test_vpg_aggregates_average_the_complete_trials_only():
    # VPG's rules: only cube/a grasped all its objects (cube/b cleared with 8 of 10 grasped)
    agg = aggregate(_trials())
    assert agg["vpg_completion"] == pytest.approx(25.0) and agg["intervals"]["vpg_completion"]["n"] == 4
    assert agg["intervals"]["vpg_completion"]["ci95"] == pytest.approx(list(wilson_interval(1, 4)))
    for key in ("vpg_grasp_success", "vpg_action_efficiency"):
        assert agg[key] == pytest.approx(100.0) and agg["intervals"][key]["n"] == 1
        assert agg["intervals"][key]["ci95"] is None  # one complete trial: no t interval
        assert agg["by_group"]["other"][key] == {"value": None, "ci95": None, "n": 0}  # none complete
    assert agg["by_group"]["cube"]["vpg_completion"]["value"] == pytest.approx(50.0)
    # ours are unchanged by VPG's figures
    assert agg["grasp_success"] == pytest.approx(42.5)


def test_by_group_splits_on_the_scene_label():
    agg = aggregate(_trials(), groups=["cube", "other", "cylinder"])
    assert list(agg["by_group"]) == ["cube", "other"]  # empty groups are left out
    assert all(list(row) == list(FIGURE_KEYS) for row in agg["by_group"].values())
    cube = agg["by_group"]["cube"]["grasp_success"]
    assert cube["value"] == pytest.approx(75.0) and cube["n"] == 2
    assert agg["by_group"]["other"]["completion"]["value"] == 0.0
    assert agg["by_group"]["cube"]["seconds_per_object"]["value"] == pytest.approx(40 / 18)
    assert agg["by_group"]["other"]["wall_seconds_per_object"]["value"] == pytest.approx(5 / 6)


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(49.016, abs=1e-3) and hi == pytest.approx(94.332, abs=1e-3)
    assert wilson_interval(0, 5)[0] == 0.0
    assert wilson_interval(5, 5)[1] == pytest.approx(100.0)
    assert wilson_interval(0, 0) is None
    with pytest.raises(ValueError):
        wilson_interval(3, 2)
    # the default level's quantile is a constant (no scipy.stats import for it): scipy's own value, bit for bit
    assert intervals.NORMAL_QUANTILE_95 == float(scipy.stats.norm.ppf(0.975))
    assert wilson_interval(8, 10, confidence=0.9)[0] > lo  # other levels still ask scipy


def test_t_interval_known_values_and_clipping():
    lo, hi = mean_interval([40.0, 50.0, 60.0])  # mean 50, s = 10, t(0.975, 2) = 4.3027
    assert lo == pytest.approx(50 - 4.302653 * 10 / math.sqrt(3), abs=1e-4)
    assert hi == pytest.approx(50 + 4.302653 * 10 / math.sqrt(3), abs=1e-4)
    assert mean_interval([0.0, 50.0, 100.0], low=0.0, high=100.0) == (0.0, 100.0)
    assert mean_interval([70.0]) is None


def test_ratio_interval_equals_t_interval_for_equal_denominators():
    ratio = ratio_interval([1.0, 2.0, 3.0], [10.0, 10.0, 10.0])
    plain = mean_interval([0.1, 0.2, 0.3])
    assert ratio[0] == pytest.approx(max(0.0, plain[0]))
    assert ratio[1] == pytest.approx(plain[1])
    assert ratio_interval([1.0], [2.0]) is None
    assert ratio_interval([1.0, 1.0], [0.0, 0.0]) is None


def test_intervals_need_two_trials_and_no_grasp_gives_null():
    one = aggregate([EpisodeStats("x", 3, 3, 3, 0, 0, False, sim_seconds=6.0, wall_seconds=1.0)])
    assert one["intervals"]["grasp_success"]["ci95"] is None
    assert one["intervals"]["completion"]["ci95"] is not None  # Wilson works from one trial
    assert one["seconds_per_object"] is None  # no object was grasped: no time per object
    assert one["grasps_per_hour"] == 0.0
    assert aggregate([])["completion"] == 0.0
    assert aggregate([])["by_group"] == {}


def test_every_interval_contains_its_value():
    agg = aggregate(_trials())
    for key in FIGURE_KEYS:
        overall = {"value": agg[key], **agg["intervals"][key]}
        for stat in [overall, *(row[key] for row in agg["by_group"].values())]:
            if stat["ci95"] is not None:
                assert stat["ci95"][0] <= stat["value"] <= stat["ci95"][1], key


def test_result_has_exactly_the_specified_keys(tmp_path):
    result = build_result("single", "heuristic", None, 3, _trials(), groups=["cube", "cylinder", "other"])
    assert list(result) == list(RESULT_KEYS)
    assert result["format"] == "pushgrasp.result/3"
    assert set(RESULT_KEYS) == {
        "format",
        "protocol",
        "agent",
        "checkpoint",
        "seed",
        "trials",
        "completion",
        "grasp_success",
        "action_efficiency",
        "vpg_completion",
        "vpg_grasp_success",
        "vpg_action_efficiency",
        "grasps_per_hour",
        "seconds_per_object",
        "wall_grasps_per_hour",
        "wall_seconds_per_object",
        "intervals",
        "by_group",
    }
    assert set(TRIAL_KEYS) == {
        "scene",
        "objects",
        "actions",
        "grasp_attempts",
        "grasp_successes",
        "pushes",
        "pushed_out",
        "cleared",
        "sim_seconds",
        "wall_seconds",
        "outcomes",
    }
    assert all(list(t) == list(TRIAL_KEYS) for t in result["trials"])  # sim_faults is not a trial key
    for key in FIGURE_KEYS:  # plain numbers, as `jq .grasp_success` expects
        assert isinstance(result[key], float), key
        assert set(result["intervals"][key]) == {"ci95", "n"}
    assert set(result["intervals"]) == set(FIGURE_KEYS)
    assert list(result["by_group"]) == ["cube", "other"]
    for row in result["by_group"].values():
        assert list(row) == list(FIGURE_KEYS)
        assert all(set(stat) == {"value", "ci95", "n"} for stat in row.values())
    path = atomic_write_json(tmp_path / "out" / "r.json", result, allow_nan=False)
    assert json.loads(path.read_text()) == json.loads(json.dumps(result))
    assert [p.name for p in path.parent.iterdir()] == ["r.json"]  # no temporary left behind
    assert load_result(path)["seed"] == 3


def test_trial_records_carry_the_outcomes_and_round_trip():
    trial = EpisodeStats("clutter-10", 2, 3, 2, 2, 1, True, outcomes="PGG")
    result = build_result("clutter", "heuristic", None, 0, [trial])
    assert result["trials"][0]["outcomes"] == "PGG"
    assert trial_stats(json.loads(json.dumps(result))["trials"][0]) == trial
    assert result["vpg_action_efficiency"] == pytest.approx(100 * 2 / 3)


def test_validate_rejects_extra_or_missing_keys(tmp_path):
    result = build_result("clutter", "random", None, 0, _trials())
    with pytest.raises(ValueError, match="keys"):
        validate_result({**result, "extra": 1})
    broken = json.loads(json.dumps(result))
    broken["trials"][0]["sim_faults"] = 0
    with pytest.raises(ValueError, match="trial 0"):
        validate_result(broken)
    (tmp_path / "x.json").write_text("{not json")
    with pytest.raises(ValueError, match="not JSON"):
        load_result(tmp_path / "x.json")


def test_markdown_tables_have_the_papers_forms():
    single = build_result("single", "heuristic", None, 0, _trials(), groups=["cube", "cylinder", "other"])
    text = markdown_table(single)
    assert "Table 2" in text and "GS (%) cub" in text and "GT (s) o" in text
    assert "| heuristic | 75.0 [" in text  # cube grasp success with its interval
    assert "VPG's rules: GS (%)" in text and VPG_NOTE in text
    assert "| 50.0 [" in text and "| 100.0 (n 1) |" in text  # cube under VPG's rules: 1 of 2 complete
    structure = build_result(
        "structure",
        "random",
        None,
        0,
        [
            EpisodeStats("same", 10, 10, 10, 9, 0, False, sim_seconds=20.0),
            EpisodeStats("different", 10, 10, 8, 4, 2, False, sim_seconds=25.0),
        ],
    )
    text = markdown_table(structure)
    assert "Table 3" in text and "| random | Same structure | 1 | 90.0 |" in text
    assert "| 0.0 [0.0, 79.3] | – |" in text  # no trial complete under VPG's rules: no GS
    assert "Different structure" in text
    clutter = build_result(
        "clutter", "heuristic", None, 0, [EpisodeStats("clutter-10", 10, 12, 10, 10, 2, True)]
    )
    text = markdown_table([clutter, {**clutter, "agent": "random"}])
    assert "Table 4" in text and "0.83 (10 g : 2 p)" in text
    # 10 objects grasped in 12 actions: complete under VPG's rules, efficiency 10/12 over 1 trial
    # no outcomes recorded: no grasp known to follow a push
    assert "| 0.83 (10 g : 2 p) | – | 100.0 [20.7, 100.0] | 100.0 (n 1) | 83.3 (n 1) |" in text
    pushed = build_result(
        "tight", "heuristic", None, 0, [EpisodeStats("arranged-tight", 2, 5, 3, 2, 2, True, outcomes="fPFpG")]
    )
    assert "Push-then-grasp (%)" in markdown_table(pushed) and "| 50.0 (n 2) |" in markdown_table(pushed)
    assert "VPG's rules: action efficiency (%)" in text and VPG_NOTE in text
    assert text.count("| clutter-10 |") == 2  # one row per agent
    cases = build_result("cases", "heuristic", None, 0, [EpisodeStats("test-10-obj-00", 5, 5, 5, 5, 0, True)])
    assert "**all cases**" in markdown_table(cases)


def _old_stats(trials: list[EpisodeStats]) -> dict[str, dict]:
    """Each figure as the ``pushgrasp.result/1`` objects held it: ``rate_stat`` / ``time_stat``."""
    stats = {key: rate_stat(trials, key) for key in RATE_KEYS + VPG_RATE_KEYS}
    stats.update({key: time_stat(trials, key, "sim") for key in TIME_KEYS})
    stats.update({f"wall_{key}": time_stat(trials, key, "wall") for key in TIME_KEYS})
    return stats


def test_plain_figures_are_the_values_of_the_old_objects():
    trials = _trials()
    result = build_result("single", "heuristic", None, 0, trials, groups=["cube", "cylinder", "other"])
    old = _old_stats(trials)
    assert set(old) == set(FIGURE_KEYS)
    for key in FIGURE_KEYS:  # the same maths: equal, not merely close
        assert result[key] == old[key]["value"], key
        assert result["intervals"][key] == {"ci95": old[key]["ci95"], "n": old[key]["n"]}, key
    for group in ("cube", "other"):
        old = _old_stats([t for t in trials if t.scene.startswith(f"{group}/")])
        assert result["by_group"][group] == {key: old[key] for key in FIGURE_KEYS}, group


def _old_document() -> dict:
    """A hand-made ``pushgrasp.result/1`` document: every aggregate a ``"value"`` object."""

    def stat(value, ci, n, groups, **extra):
        return {"value": value, "ci95": ci, "n": n, "by_group": groups, **extra}

    rows = {
        "cube": {"value": 50.0, "ci95": [10.0, 90.0], "n": 2},
        "other": {"value": 0.0, "ci95": None, "n": 1},
    }
    document = {
        "protocol": "single",
        "agent": "heuristic",
        "checkpoint": None,
        "seed": 4,
        "trials": [trial_record(EpisodeStats("cube/a", 1, 1, 1, 1, 0, True, sim_seconds=2.0, outcomes="G"))],
    }
    del document["trials"][0]["pushed_out"]  # not a trial key before pushgrasp.result/3
    for i, key in enumerate(("completion", "grasp_success", "action_efficiency")):
        document[key] = stat(10.0 + i, [1.0 + i, 20.0 + i], 3, rows)
    for i, key in enumerate(("vpg_completion", "vpg_grasp_success", "vpg_action_efficiency")):
        document[key] = stat(None if i else 30.0, None, 3 - i, rows)
    for i, key in enumerate(("grasps_per_hour", "seconds_per_object")):
        wall = stat(1000.0 + i, [900.0 + i, 1100.0 + i], 3, rows)
        document[key] = stat(100.0 + i, [90.0 + i, 110.0 + i], 3, rows, wall=wall)
    return document


def test_upgrade_result_moves_the_figures_of_an_old_document():
    old = _old_document()
    assert list(old) == list(OLD_RESULT_KEYS)
    kept = json.loads(json.dumps(old))
    new = upgrade_result(old)
    assert old == kept  # the old document is left as it was
    assert list(new) == list(RESULT_KEYS) and new["format"] == "pushgrasp.result/3"
    assert (new["protocol"], new["agent"], new["checkpoint"], new["seed"]) == ("single", "heuristic", None, 4)
    assert new["trials"] == [{**t, "pushed_out": 0} for t in old["trials"]]
    assert list(new["trials"][0]) == list(TRIAL_KEYS)
    assert (new["completion"], new["grasp_success"], new["action_efficiency"]) == (10.0, 11.0, 12.0)
    assert (new["vpg_completion"], new["vpg_grasp_success"], new["vpg_action_efficiency"]) == (
        30.0,
        None,
        None,
    )
    assert (new["grasps_per_hour"], new["seconds_per_object"]) == (100.0, 101.0)
    assert (new["wall_grasps_per_hour"], new["wall_seconds_per_object"]) == (1000.0, 1001.0)
    assert new["intervals"]["grasp_success"] == {"ci95": [2.0, 21.0], "n": 3}
    assert new["intervals"]["vpg_action_efficiency"] == {"ci95": None, "n": 1}
    assert new["intervals"]["wall_seconds_per_object"] == {"ci95": [901.0, 1101.0], "n": 3}
    assert list(new["by_group"]) == ["cube", "other"]
    assert new["by_group"]["cube"]["wall_grasps_per_hour"] == {"value": 50.0, "ci95": [10.0, 90.0], "n": 2}
    assert new["by_group"]["other"]["completion"] == {"value": 0.0, "ci95": None, "n": 1}
    assert validate_result(old) == new  # validating an old document returns the new form
    assert validate_result(new) is new
    assert "| heuristic | 50.0 [10.0, 90.0] | – | 0.0 |" in markdown_table(validate_result(old))
    broken = json.loads(json.dumps(old))
    del broken["seconds_per_object"]["wall"]
    with pytest.raises(ValueError, match="seconds_per_object"):
        validate_result(broken)


def test_committed_old_result_files_load_as_their_trials_aggregated_now():
    files = [p for p in sorted(OLD_RESULTS.glob("*.json")) if "trials" in json.loads(p.read_text())]
    assert files, f"no result files in {OLD_RESULTS}"
    for path in files:
        raw = json.loads(path.read_text())
        assert "format" not in raw and isinstance(raw["completion"], dict)  # written in the old form
        loaded = load_result(path)
        trials = [trial_stats(t) for t in loaded["trials"]]
        again = build_result(
            raw["protocol"],
            raw["agent"],
            raw["checkpoint"],
            raw["seed"],
            trials,
            list(raw["completion"]["by_group"]),
        )
        assert loaded == json.loads(json.dumps(again)), path.name
        assert loaded["grasp_success"] == raw["grasp_success"]["value"]


def test_a_result_2_document_loads_with_nothing_pushed_out():
    current = build_result("clutter", "random", None, 0, _trials())
    old = {**current, "format": "pushgrasp.result/2"}
    old["trials"] = [{k: v for k, v in t.items() if k != "pushed_out"} for t in current["trials"]]
    kept = json.loads(json.dumps(old))
    assert validate_result(old) == current and old == kept  # converted, the input left as it was
    with pytest.raises(ValueError, match="trial 0 keys"):
        validate_result({**old, "trials": current["trials"]})  # /2 trials have no pushed_out
    with pytest.raises(ValueError, match="trial 0 keys"):
        validate_result({**current, "trials": old["trials"]})  # /3 trials must have it


def test_validate_rejects_another_format_and_boxed_figures():
    result = build_result("clutter", "random", None, 0, _trials())
    with pytest.raises(ValueError, match="format"):
        validate_result({**result, "format": "pushgrasp.result/9"})
    with pytest.raises(ValueError, match="grasp_success"):
        validate_result({**result, "grasp_success": {"value": 1.0}})
    with pytest.raises(ValueError, match="intervals"):
        validate_result({**result, "intervals": {}})
    with pytest.raises(ValueError, match="by_group"):
        validate_result(
            {**result, "by_group": {"clutter": {"completion": result["by_group"]["cube"]["completion"]}}}
        )
