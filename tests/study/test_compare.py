"""``pushgrasp compare``: train, evaluate on the same scenes, tabulate and plot; reruns reuse, shorter runs resume."""

import json
import shutil
from pathlib import Path

import pytest

from cli_helpers import TINY_TRAINING, pushgrasp
from pushgrasp.evaluation.report import AGGREGATE_KEYS, TIME_KEYS, validate_result
from pushgrasp.runs.logs import read_csv_rows
from pushgrasp.sim.testcases import VPG_TEST_CASES_DIR
from pushgrasp.sim.workcell import SIMULATOR_VERSION
from pushgrasp.study.compare import CompareConfig, CompareError, compare, plan_compare

COMPARE = ["compare", "--agents", "medqn,heuristic", "--seeds", "1,2", "--protocol", "clutter"]
COMPARE += ["--trials", "2", "--objects", "2", "--max-actions", "3", "--eval-seed", "7"]


def pushgrasp_compare(out: Path, iterations: int, *extra: str):
    """``pushgrasp compare`` of medqn and the heuristic, 2 seeds, tiny training runs of ``iterations``."""
    argv = [*COMPARE, "--iterations", iterations, *extra, "--out", out, "--set", *TINY_TRAINING]
    return pushgrasp(*argv, timeout=600)


def _in_old_format(document: dict) -> dict:
    """A result as ``pushgrasp.result/1`` wrote it: each aggregate a ``"value"`` object, the wall-clock
    figures under ``"wall"``, trials without ``pushed_out``."""

    def entry(key: str) -> dict:
        rows = {group: row[key] for group, row in document["by_group"].items()}
        return {"value": document[key], **document["intervals"][key], "by_group": rows}

    old = {k: document[k] for k in ("protocol", "agent", "checkpoint", "seed")}
    old["trials"] = [{k: v for k, v in t.items() if k != "pushed_out"} for t in document["trials"]]
    old.update({key: entry(key) for key in AGGREGATE_KEYS})
    for key in TIME_KEYS:
        old[key]["wall"] = entry(f"wall_{key}")
    return old


def _stamps(out: Path) -> dict[str, float]:
    """Modification times of every checkpoint directory and result file."""
    paths = list(out.glob("runs/*/checkpoints/ckpt-*")) + list(out.glob("results/*.json"))
    return {str(p.relative_to(out)): p.stat().st_mtime_ns for p in paths}


@pytest.mark.slow  # four training runs, then the command three more times
def test_compare_trains_evaluates_tabulates_and_reuses(tmp_path):
    out = tmp_path / "cmp"
    first = pushgrasp_compare(out, 6)
    runs = sorted(p.name for p in (out / "runs").iterdir())
    assert runs == ["heuristic-s1", "heuristic-s2", "medqn-s1", "medqn-s2"]
    for run in runs:
        assert len(read_csv_rows(out / "runs" / run / "log.csv")) == 6
    assert "[1/5] medqn-s1: training 0 → 6 iterations" in first.stderr  # progress on stderr, per job
    assert "heuristic: evaluating (rule agent) under clutter, 2 trials" in first.stderr

    # the same scenes for every agent: every result has the evaluation seed and the same trial scenes
    results = {p.stem: validate_result(json.loads(p.read_text())) for p in (out / "results").glob("*.json")}
    assert sorted(results) == ["heuristic", "medqn-s1", "medqn-s2"]
    assert {r["seed"] for r in results.values()} == {7}
    assert {tuple(t["objects"] for t in r["trials"]) for r in results.values()} == {(2, 2)}
    assert results["medqn-s1"]["checkpoint"].endswith("runs/medqn-s1/checkpoints/ckpt-00000006")
    assert results["heuristic"]["agent"] == "heuristic" and results["heuristic"]["checkpoint"] is None

    table = (out / "compare.md").read_text()
    assert "## Table 4 form (clutter)" in table and "## Table 5 form" in table
    assert "| Agent | Kind | Runs | Evaluations | Iterations | Completion (%) | Grasp success (%)" in table
    assert "| 60% | 70% | 80% | 90% |" in table
    medqn_row = next(
        line for line in table.splitlines() if line.startswith("| medqn | learned | 2 | 2 | 6 |")
    )
    heuristic_row = next(
        line for line in table.splitlines() if line.startswith("| heuristic | rule | 2 | 1 | 6 |")
    )
    completion = results["heuristic"]["completion"]
    assert f"| {completion:.1f} |" in heuristic_row
    values = sorted(results[f"medqn-s{s}"]["grasp_success"] for s in (1, 2))
    assert f"{sum(values) / 2:.1f}" in medqn_row  # mean over the two seeds
    assert first.stdout.startswith("# Comparison: medqn, heuristic")

    summary = json.loads((out / "compare.json").read_text())["summary"]["agents"]
    assert summary["medqn"]["iterations"] == [6, 6] and summary["heuristic"]["kind"] == "rule"
    assert set(summary["medqn"]["table5"]) == {"60", "70", "80", "90"}
    for name in ("grasp_success.png", "reward.png", "table5.md", "action_efficiency.png", "tables.md"):
        assert (out / "plots" / name).stat().st_size > 0
    assert "medqn s2" in (out / "plots" / "table5.md").read_text()

    # the same command again: nothing is trained or evaluated, every file is left as it was
    stamps = _stamps(out)
    second = pushgrasp_compare(out, 6)
    assert "training" not in second.stderr and "evaluating" not in second.stderr
    assert second.stderr.count("reusing") == 7
    assert _stamps(out) == stamps
    assert (out / "compare.md").read_text() == table

    # a larger budget resumes the runs from their checkpoints; the rule agent's evaluation is kept
    third = pushgrasp_compare(out, 8)
    assert "medqn-s1: training 6 → 8 iterations" in third.stderr
    assert "resuming" in third.stderr and "heuristic: reusing" in third.stderr
    assert "medqn-s1: evaluating (checkpoint ckpt-00000008)" in third.stderr
    assert len(read_csv_rows(out / "runs" / "medqn-s2" / "log.csv")) == 8

    # another evaluation policy for the learned agents (the plain argmax) re-evaluates them only
    fourth = pushgrasp_compare(out, 8, "--repeat-radius", "0")
    assert "training" not in fourth.stderr and "heuristic: reusing" in fourth.stderr
    assert fourth.stderr.count("evaluating (checkpoint ckpt-00000008)") == 2
    assert "(plain argmax)" in (out / "compare.md").read_text()

    # a different config for the same runs is refused before any work
    with pytest.raises(CompareError, match=r"trained with another config \(env.num_objects: 2 → 3"):
        plan_compare(
            CompareConfig(
                agents=("medqn",),
                iterations=8,
                out=str(out),
                seeds=(1,),
                overrides=(*TINY_TRAINING, "env.num_objects=3"),
            )
        )


def test_compare_cases_protocol_with_a_rule_agent(tmp_path):
    cases = tmp_path / "cases"
    cases.mkdir()
    shutil.copy(VPG_TEST_CASES_DIR / "test-10-obj-00.txt", cases / "test-10-obj-00.txt")  # as packaged
    config = CompareConfig(
        agents=("random",),
        iterations=3,
        out=str(tmp_path / "cmp"),
        protocol="cases",
        cases_dir=str(cases),
        max_actions=2,
        overrides=(*TINY_TRAINING, "training.tensorboard=false"),
        progress=False,
    )
    notes = []
    result = compare(config, report=notes.append)
    assert result.trained == ["random-s1"] and result.evaluated == ["random"]
    document = validate_result(json.loads((tmp_path / "cmp" / "results" / "random.json").read_text()))
    assert document["protocol"] == "cases" and [t["scene"] for t in document["trials"]] == ["test-10-obj-00"]
    assert "## Table 4 form (cases)" in result.markdown and "test-10-obj-00" in result.markdown
    # a result file in the older format is reused as it is: the same figures, the same tables
    path = tmp_path / "cmp" / "results" / "random.json"
    path.write_text(json.dumps(_in_old_format(document)))
    assert validate_result(json.loads(path.read_text())) == document
    before = len(notes)
    again = compare(config, report=notes.append)
    assert again.trained == [] and again.evaluated == [] and again.markdown == result.markdown
    assert any(n.endswith(f"random: reusing {path}") for n in notes[before:])
    # a result played on an older simulator is played again
    state_path = tmp_path / "cmp" / "compare.json"
    state = json.loads(state_path.read_text())
    state["evaluations"]["random"]["simulator"] = SIMULATOR_VERSION - 1
    state_path.write_text(json.dumps(state))
    assert compare(config, report=notes.append).evaluated == ["random"]


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"agents": ("medqn", "ppo")}, "unknown agent 'ppo'"),
        ({"seeds": (1, 1)}, "seeds listed more than once"),
        ({"iterations": 0}, "iterations must be an integer >= 1"),
        ({"protocol": "tower"}, "unknown protocol 'tower'"),
        ({"protocol": "cases", "objects": 3}, "protocol 'cases' takes no objects setting"),
        ({"overrides": ("agent.lrr=1",)}, "did you mean lr"),
        ({"repeat_radius": -0.01}, "repeat_radius must be >= 0"),
    ],
)
def test_compare_rejects_bad_settings_before_work(tmp_path, changes, message):
    settings = {"agents": ("medqn",), "iterations": 4, "out": str(tmp_path / "cmp"), **changes}
    with pytest.raises(CompareError, match=message):
        plan_compare(CompareConfig(**settings))
    assert not (tmp_path / "cmp").exists()
