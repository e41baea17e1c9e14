"""``pushgrasp study``'s tables from a hand-made store and the verdict rule; the study's settings and units."""

import gzip
import json
from pathlib import Path

import pytest

from pushgrasp.agents.rollout import EpisodeStats
from pushgrasp.config.presets import make_config, preset
from pushgrasp.evaluation.report import build_result
from pushgrasp.study.tables import separable, spread, write_tables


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


def _probe(errors: dict[int, float], above: int = 0) -> dict:
    """A value probe as ``pushgrasp diagnose --out`` writes it (only the keys the table reads)."""
    rows = [{"objects": n, "steps": 4, "mean_error": e, "above_bound": above} for n, e in errors.items()]
    return {"rows": rows, "steps": 4 * len(rows), "above_bound": above * len(rows),
            "mean_error": sum(errors.values()) / len(errors),
            "mean_abs_error": sum(abs(e) for e in errors.values()) / len(errors)}  # fmt: skip


def test_the_value_probes_are_tabulated_over_seeds(tmp_path):
    store, out = tmp_path / "store", tmp_path / "out"
    for seed, probe in ((1, _probe({1: 0.5, 10: -1.5})), (2, _probe({1: 1.5, 10: 0.5}, above=1))):
        _unit(store, "medqn", seed, [10, 10])
        (store / f"medqn-s{seed}" / "values.json").write_text(json.dumps(probe))
    _unit(store, "vpg", 1, [9, 9])  # stored without a probe: no row
    write_tables(store, out)
    text = (out / "tables.md").read_text()
    # mean error over steps: seed 1 −0.5, seed 2 +1.0; |error| 1.0, 1.0; above the bound: 0 + 2 of 16 steps
    assert (
        "| medqn | 2 | 0.25 ± 1.06 (-0.50–1.00) | 1.00 ± 0.00 (1.00–1.00) | 2 / 16 | 1: +1.00, 10: -0.50 |"
        in text
    )
    assert "| vpg | 1 |" not in text.split("## Are the values honest?")[1].split("##")[0]
    document = json.loads((out / "tables.json").read_text())
    assert document["values"]["medqn"]["by_objects"]["10"]["values"] == [-1.5, 0.5]


def test_table2_gives_each_class_over_seeds_beside_the_papers_trunks(tmp_path):
    store, out = tmp_path / "store", tmp_path / "out"

    def single(by_class: dict[str, list[tuple[int, int]]]) -> dict:  # (successes, attempts) per trial
        trials = [
            EpisodeStats(scene=f"{shape_class}/x", objects=1, actions=attempts, grasp_attempts=attempts,
                         grasp_successes=s, cleared=bool(s), sim_seconds=6.0, outcomes="f" * (attempts - s) + "G" * s)
            for shape_class, counts in by_class.items() for s, attempts in counts
        ]  # fmt: skip
        return build_result("single", "medqn", None, 0, trials, ("cube", "cylinder", "other"))

    for seed, cube in ((1, [(1, 1), (1, 1)]), (2, [(1, 1), (0, 3)])):  # cube cleared (and GS) 100 %, 50 %
        _unit(store, "medqn", seed, [10])
        by_class = {"cube": cube, "cylinder": [(1, 2)], "other": [(0, 3)]}  # cylinder cleared 100 %, GS 50 %
        (store / f"medqn-s{seed}" / "results" / "single.json").write_text(json.dumps(single(by_class)))
    write_tables(store, out)
    text = (out / "tables.md").read_text()
    assert "| medqn | 2 | cube | 75.0 ± 35.4 (50.0–100.0) | 75.0 ± 35.4 (50.0–100.0) |" in text
    assert "| medqn | 2 | cylinder | 100.0 ± 0.0 (100.0–100.0) | 50.0 ± 0.0 (50.0–50.0) |" in text
    assert "| medqn | 2 | other | 0.0 ± 0.0 (0.0–0.0) | 0.0 ± 0.0 (0.0–0.0) | 0 ± 0 (0–0) | – |" in text
    assert "| DenseNet-121 | 100 / 100 / 100 | 972 / 782 / 750 | 3.7 / 4.6 / 4.8 |" in text
    assert set(json.loads((out / "tables.json").read_text())["table2"]) == {
        f"medqn/{c}" for c in ("cube", "cylinder", "other")
    }


def test_trunk_units_change_only_the_trunk_and_are_tabulated_apart(tmp_path):
    from pushgrasp.study.paper import PRESET, study_config
    from pushgrasp.study.plan import CompareError, plan_compare

    study = preset(PRESET)
    for trunk in ("densenet169", study.network.trunk):
        config = make_config(PRESET, agent="medqn-noattention", seed=1, trunk=trunk)
        expected = make_config(PRESET, agent="medqn-noattention", seed=1)
        if trunk != study.network.trunk:  # the cpu preset's network (no trunk_kwargs), the study's otherwise
            assert config.network.trunk == trunk and config.network.trunk_kwargs == {}
            assert config.network.attention is False  # the variant still applies on top
            expected_network = {**vars(expected.network), "trunk": trunk, "trunk_kwargs": {}}
            assert vars(config.network) == expected_network
        assert (config.env, config.replay, config.training) == (
            expected.env,
            expected.replay,
            expected.training,
        )
        assert {k: v for k, v in vars(config.agent).items() if k != "network"} == {
            k: v for k, v in vars(expected.agent).items() if k != "network"
        }
    with pytest.raises(CompareError, match="trunks must be distinct names of"):
        study_config(("medqn",), (1,), tmp_path / "s", tmp_path / "w", ("densenet99",))
    plan = plan_compare(
        study_config(("medqn",), (1, 2), tmp_path / "s", tmp_path / "w", ("densenet121", "fast"))
    )
    assert [run.name for run in plan.runs] == ["medqn-densenet121-s1", "medqn-densenet121-s2", "medqn-fast-s1",
                                               "medqn-fast-s2"]  # fmt: skip
    assert plan.runs[0].config.network.trunk == "densenet121" and plan.config.iterations == 500
    assert [e.key for e in plan.evals][:2] == ["single/medqn-densenet121-s1", "single/medqn-densenet121-s2"]
    with pytest.raises(CompareError, match="heuristic is a rule agent"):
        plan_compare(study_config(("heuristic",), (1,), tmp_path / "s", tmp_path / "w", ("fast",)))
    assert not (tmp_path / "w").exists() and not (tmp_path / "s").exists()

    store, out = tmp_path / "store", tmp_path / "out"
    _unit(store, "medqn", 1, [10])
    single = build_result("single", "medqn", None, 0, [
        EpisodeStats(scene=f"{c}/x", objects=1, actions=1, grasp_attempts=1, grasp_successes=1, cleared=True,
                     sim_seconds=6.0, outcomes="G") for c in ("cube", "cylinder", "other")
    ], ("cube", "cylinder", "other"))  # fmt: skip
    for trunk, seed in (("densenet121", 1), ("densenet121", 2), ("fast", 1)):
        root = store / f"medqn-{trunk}-s{seed}"
        (root / "results").mkdir(parents=True)
        (root / "results" / "single.json").write_text(json.dumps(single))
        about = {"agent": "medqn", "seed": seed, "trunk": trunk, "iterations": 500}
        (root / "unit.json").write_text(json.dumps(about))
    write_tables(store, out)
    text = (out / "tables.md").read_text()
    assert "| medqn | densenet121 | 500 | 2 | cube | 100.0 ± 0.0 (100.0–100.0) |" in text
    assert "| medqn | fast | 500 | 1 | other | 100.0 |" in text
    document = json.loads((out / "tables.json").read_text())
    assert document["units"] == {"medqn": ["medqn-s1"]}  # trunk units are not the study's seeds
    assert document["trunk_units"]["medqn/densenet121/500"] == [
        "medqn-densenet121-s1",
        "medqn-densenet121-s2",
    ]
    assert "medqn/densenet121/500/cube" in document["table2"]
    claims = {row["claim"]: row for row in document["verdicts"]}
    row = claims["ME-DQN's DenseNet-121 above its DenseNet-169 (single objects, 500 iterations)"]
    assert row["verdict"] == "not measured yet" and row["medqn"] == [100.0, 100.0]  # no DenseNet-169 unit


def test_the_study_refuses_a_bad_trunk_before_any_work(tmp_path, capsys):
    from pushgrasp.cli import main

    for argv, expected in ((["--trunks", "densenet99,fast"], "unknown 'densenet99'"),
                           (["--trunks", "fast", "--tables-only"], "--trunks plans units to train"),
                           (["--trunks", "fast", "--agents", "heuristic"], "heuristic is a rule agent")):  # fmt: skip
        with pytest.raises(SystemExit) as stop:
            main(["study", "--agents", "medqn", *argv, "--work-dir", str(tmp_path / "w"),
                  "--store", str(tmp_path / "s"), "--tables-out", str(tmp_path / "t")])  # fmt: skip
        assert expected in capsys.readouterr().err + str(stop.value.code)
    assert not any((tmp_path / name).exists() for name in ("w", "s", "t"))


def test_training_cost_comes_from_each_units_log(tmp_path):
    store, out = tmp_path / "store", tmp_path / "out"
    for seed, seconds in ((1, ["1.0", "3.0"]), (2, ["2.0", ""])):  # a blank cell is not a zero
        _unit(store, "vpg", seed, [10])
        rows = ["iteration,primitive,grasp_success,reward,seconds"]
        rows += [f"{k},grasp,1,1.0,{s}" for k, s in enumerate(seconds)]
        (store / f"vpg-s{seed}" / "log.csv.gz").write_bytes(gzip.compress(("\n".join(rows) + "\n").encode()))
    write_tables(store, out)
    text = (out / "tables.md").read_text()
    assert "| vpg | study | 2,500 | 2 | 2.00 ± 0.00 (2.00–2.00) | 0.00 ± 0.00 (0.00–0.00) |" in text
    cost = json.loads((out / "tables.json").read_text())["training_cost"]["vpg/study/2,500"]
    assert cost["hours"]["values"] == [4.0 / 3600, 2.0 / 3600]


def _result(store: Path, unit: str, evaluation: str, trials: list[EpisodeStats], **about) -> None:
    root = store / unit
    (root / "results").mkdir(parents=True, exist_ok=True)
    protocol = {"vpg-cases": "cases"}.get(evaluation, "clutter")
    (root / "results" / f"{evaluation}.json").write_text(
        json.dumps(build_result(protocol, unit, None, 0, trials))
    )
    path = root / "unit.json"
    document = json.loads(path.read_text()) if path.exists() else {}
    document.update(about)
    document.setdefault("evaluations", {})[evaluation] = {"trials": len(trials), "seed": 1000,
                                                         "depth_filter": "median-level-far"}  # fmt: skip
    path.write_text(json.dumps(document))


def _played(outcomes: str, objects: int = 10) -> EpisodeStats:
    grasps = sum(c in "GFf" for c in outcomes)
    successes = outcomes.count("G")
    return EpisodeStats(
        scene="clutter-10", objects=objects, actions=len(outcomes), grasp_attempts=grasps,
        grasp_successes=successes, pushes=sum(c in "Pp" for c in outcomes), cleared=successes == objects,
        sim_seconds=1.0, wall_seconds=1.0, outcomes=outcomes,
    )  # fmt: skip


def test_the_transfer_table_the_push_then_grasp_column_the_tests_and_the_targets(tmp_path):
    """Each seed's gap to its own nominal tables, push-then-grasp success over the seeds that pushed, ME-DQN
    ranked test by test and against its targets, the simulator named."""
    store, out = tmp_path / "store", tmp_path / "out"
    for seed, wood in (
        (1, "GGGGGGGGGf"),
        (2, "GGGGGGGGff"),
        (3, "GGGGGGGGGG"),
    ):  # own 100 %; wood 90, 80, 100
        unit = f"medqn-s{seed}"
        about = {"agent": "medqn", "seed": seed, "iterations": 2500, "simulator": 3}
        _result(store, unit, "transfer-none", [_played("G" * 10)], **about)
        _result(store, unit, "transfer-wood", [_played(wood)])
        _result(store, unit, "tight", [_played("pPG" + "G" * 9)])  # one grasp right after a push: it succeeds
        _result(store, unit, "clutter", [_played("G" * 10)])
        _result(store, unit, "vpg-cases", [_played("G" * 10)])
    for seed in (1, 2, 3):
        about = {"agent": "vpg", "seed": seed, "iterations": 2500, "simulator": 3}
        _result(store, f"vpg-s{seed}", "clutter", [_played("G" * 9 + "fG")], **about)  # 90.9 %
        _result(store, f"vpg-s{seed}", "tight", [_played("PfG" + "G" * 9)])  # the grasp after the push fails
    write_tables(store, out)
    text = (out / "tables.md").read_text()
    assert "played on simulator 3." in text
    top = text.split("## Headline")[1].split("##")[0]
    assert (
        "| medqn | 3 | 100.0 ± 0.0 (100.0–100.0) | 100.0 ± 0.0 (100.0–100.0) | 100.0 ± 0.0 (100.0–100.0) | 100.0 ± 0.0 (100.0–100.0) | – | 0.0 ± 0.0 (0.0–0.0) |"
        in top
    )
    assert "| vpg | 3 | – | – | 100.0 ± 0.0 (100.0–100.0) | 90.9 ± 0.0 (90.9–90.9) | – | – |" in top
    assert (
        "1 clutter tables of 10 unknown objects (evaluation seed 1000), each observation's depth through `median-level-far`"
        in text
    )
    assert "| medqn | 3 | 100.0 ± 0.0 (100.0–100.0) | -10.0 ± 10.0 (-20.0–0.0) (1/3) | – |" in text
    tight = text.split("**20 tight packs")[1]
    assert "| medqn | 3 | 100.0 ± 0.0 (100.0–100.0) |" in tight
    assert "100.0 ± 0.0 (100.0–100.0) (n 3) |" in tight and "0.0 ± 0.0 (0.0–0.0) (n 3) |" in tight
    assert (
        "| vpg | not measured yet | not measured yet | not separable at 3 seeds | yes | not measured yet |"
        in text
    )
    assert "| Clutter-10 GS (the paper's 92.4) | 92.0 | 100.0 ± 0.0 (100.0–100.0) | yes |" in text
    assert "| VPG's 30 random blocks: completion (VPG's paper 100) | 90.0 | – | – |" in text
    document = json.loads((out / "tables.json").read_text())
    assert document["transfer"]["medqn"]["wood"]["gap"]["values"] == [-10.0, -20.0, 0.0]
    assert document["table4"]["tight/vpg"]["push_then_grasp"]["grasps"] == 3
