"""The study runner with several evaluations, value probes and a store: each unit kept whole, a stored unit
not run again, a failed job said while the others are stored, the paper's tables from the store."""

import json
import re
from pathlib import Path

import pytest

from cli_helpers import TINY_TRAINING, pushgrasp
from pushgrasp.evaluation.protocols import EvalSettings
from pushgrasp.study.compare import CompareConfig, compare
from pushgrasp.study.plan import JobsFailed, plan_compare
from pushgrasp.study.tables import write_tables

# One trial of one object, one action under each: what a unit does, at a test's cost.
TINY = {
    "clutter": EvalSettings("clutter", trials=1, objects=1, max_actions=1),
    "structure": EvalSettings("structure", trials=1, objects=2, max_actions=1),
}


def _config(tmp_path: Path, agents=("medqn", "heuristic"), **changes) -> CompareConfig:
    settings = {
        "agents": agents,
        "iterations": 3,
        "out": str(tmp_path / "work"),
        "seeds": (1,),
        "overrides": tuple(TINY_TRAINING),
        "evaluations": TINY,
        "probe": True,
        "rule_runs": False,
        "store": str(tmp_path / "store"),
        "progress": False,
    }
    return CompareConfig(**{**settings, **changes})


@pytest.mark.slow  # a tiny training, its probe and four evaluations, then the study again
def test_a_study_stores_each_unit_whole_and_does_not_run_it_again(tmp_path):
    notes: list[str] = []
    result = compare(_config(tmp_path), report=notes.append)
    assert result.trained == ["medqn-s1"]  # a rule agent has no run in a study (rule_runs off)
    assert result.evaluated == [
        "clutter/medqn-s1",
        "structure/medqn-s1",
        "clutter/heuristic",
        "structure/heuristic",
    ]
    store = tmp_path / "store"
    learned = store / "medqn-s1"
    for name in ("unit.json", "config.json", "log.csv.gz", "values.json", "results/clutter.json",
                 "results/structure.json", "vpg/train", "vpg/clutter", "vpg/structure"):  # fmt: skip
        assert (learned / name).exists(), name
    about = json.loads((learned / "unit.json").read_text())
    assert about["agent"] == "medqn" and about["seed"] == 1 and about["iterations"] == 3
    assert about["evaluations"]["structure"]["objects"] == 2 and about["trunk"] is None
    values = json.loads((learned / "values.json").read_text())
    assert values["checkpoint"] == "runs/medqn-s1/checkpoints/ckpt-00000003" and values["rows"]
    assert sorted(p.name for p in (store / "heuristic" / "results").iterdir()) == [
        "clutter.json",
        "structure.json",
    ]
    assert not (store / "heuristic" / "config.json").exists()  # evaluated only: nothing trained
    clutter = json.loads((learned / "results" / "clutter.json").read_text())
    assert clutter["protocol"] == "clutter" and len(clutter["trials"]) == 1
    assert "## Table 4 form (clutter)" in result.markdown and "## Table 4 form (structure)" in result.markdown

    # stored whole: the same study again plans no work at all
    again = compare(_config(tmp_path), report=notes.append)
    assert again.trained == [] and again.evaluated == []
    assert plan_compare(_config(tmp_path)).stored == ("medqn-s1", "heuristic")
    assert any("not run again: medqn-s1, heuristic" in note for note in notes)

    # a unit stored without an evaluation the study has since gained is run again: its run and results reused
    (learned / "results" / "structure.json").unlink()
    third = compare(_config(tmp_path), report=notes.append)
    assert third.trained == [] and third.evaluated == []
    assert (learned / "results" / "structure.json").exists()
    assert any("medqn-s1: reusing" in note for note in notes[-8:])

    written = write_tables(store, tmp_path / "tables")
    text = (tmp_path / "tables" / "tables.md").read_text()
    assert tmp_path / "tables" / "tables.md" in written and "| heuristic | rule |" in text


def test_a_failed_job_is_said_and_the_others_are_stored(tmp_path):
    """A run directory whose training log is not text cannot be resumed: that job fails, the rule agent's
    evaluations are still made, stored and tabulated, and the comparison then fails naming it."""
    run = tmp_path / "work" / "runs" / "medqn-s1"
    compare(
        _config(tmp_path, agents=("medqn",), store=None, probe=False, iterations=2), report=lambda _: None
    )
    (run / "log.csv").write_bytes(b"\xff\xfe not a log\n")
    notes: list[str] = []
    with pytest.raises(JobsFailed, match=r"1 of 2 jobs failed .*medqn-s1 failed"):
        compare(_config(tmp_path, iterations=4, probe=False), report=notes.append)
    assert (tmp_path / "store" / "heuristic" / "results" / "clutter.json").exists()
    assert not (tmp_path / "store" / "medqn-s1").exists()
    assert "heuristic" in (tmp_path / "work" / "compare.md").read_text()
    assert any(note.endswith("stored in " + str(tmp_path / "store" / "heuristic")) for note in notes)


def test_a_study_refuses_bad_evaluations_before_work(tmp_path):
    from pushgrasp.study.plan import CompareError

    with pytest.raises(CompareError, match="evaluation 'bad': unknown protocol"):
        plan_compare(_config(tmp_path, evaluations={"bad": EvalSettings("tower")}))
    with pytest.raises(CompareError, match="must name EvalSettings"):
        _config(tmp_path, evaluations={"a/b": TINY["clutter"]})
    assert not (tmp_path / "work").exists() and not (tmp_path / "store").exists()


def test_the_commands_run_jobs_in_local_processes_and_rebuild_the_tables(tmp_path):
    """``pushgrasp compare --jobs 2`` spreads its jobs over two worker processes (``python -m pushgrasp`` must
    not run again in them); ``pushgrasp study --tables-only`` writes the paper's tables from a store."""
    out = tmp_path / "cmp"
    done = pushgrasp("compare", "--agents", "heuristic,random", "--iterations", "1", "--trials", "1",
                     "--objects", "1", "--max-actions", "1", "--jobs", "2", "--out", out,
                     "--set", *TINY_TRAINING, timeout=600)  # fmt: skip
    assert "jobs in 2 local processes" in done.stderr
    # the workers say what they do as they do it, time-stamped; the driver, which job is done
    assert re.search(r"^\d\d:\d\d:\d\d heuristic: evaluating \(rule agent\)", done.stderr, re.MULTILINE)
    assert re.search(r"^\[\d/4\] random: done$", done.stderr, re.MULTILINE)
    assert "pybullet build time" not in done.stderr
    assert sorted(p.name for p in (out / "results").glob("*.json")) == ["heuristic.json", "random.json"]
    assert "| heuristic | rule |" in done.stdout
    store = tmp_path / "store" / "heuristic"
    (store / "results").mkdir(parents=True)
    (store / "results" / "clutter.json").write_bytes((out / "results" / "heuristic.json").read_bytes())
    (store / "unit.json").write_text(json.dumps({"agent": "heuristic", "seed": None}))
    tables = pushgrasp(
        "study", "--tables-only", "--store", tmp_path / "store", "--tables-out", tmp_path / "t"
    )
    assert str(tmp_path / "t" / "tables.md") in tables.stdout
    assert "heuristic × 1" in (tmp_path / "t" / "tables.md").read_text()


def test_an_evaluation_in_another_look_plays_it_and_is_keyed_by_it(tmp_path):
    """A transfer row: the rule agent's clutter table in the wooden look, depth through the far fill; the
    result names both, and the same trial in the nominal look is another result, not a reused one."""
    from pushgrasp.study.plan import LookSettings

    tiny = EvalSettings("clutter", trials=1, objects=1, max_actions=1)
    wood = LookSettings(**vars(tiny), appearance="wood", depth_filter="median-level-far")
    config = _config(tmp_path, agents=("heuristic",), evaluations={"nominal": tiny, "wood": wood})
    result = compare(config, report=lambda _: None)
    assert result.evaluated == ["nominal/heuristic", "wood/heuristic"]
    results = tmp_path / "store" / "heuristic" / "results"
    assert json.loads((results / "wood.json").read_text())["protocol"] == "clutter@wood+median-level-far"
    assert json.loads((results / "nominal.json").read_text())["protocol"] == "clutter"


@pytest.mark.parametrize(
    ("look", "message"),
    [
        ({"appearance": "plaid"}, "evaluation 'x': unknown appearance 'plaid'; expected one of none, "),
        ({"depth_filter": "blur"}, "evaluation 'x': unknown depth filter 'blur'; expected one of none, "),
    ],
)
def test_a_study_refuses_an_unknown_look_or_filter_before_work(tmp_path, look, message):
    from pushgrasp.study.plan import CompareError, LookSettings

    with pytest.raises(CompareError, match=message):
        _config(tmp_path, evaluations={"x": LookSettings("clutter", **look)})
    assert not (tmp_path / "work").exists()
