"""Every agent of the registry trains a few iterations (``pushgrasp train --agent NAME``) and is evaluated on
one trial (``pushgrasp evaluate``), plus the registry itself and the rule agents' exact resume.

The train/evaluate commands of all agents run through ``pushgrasp.cli.main`` in ONE subprocess (a module
fixture): starting Python and importing torch twice per agent would cost more than the ten tiny runs
themselves on the 2-core CI machine. Each command's exit status and output are recorded per agent, so
the parametrized tests below fail one agent at a time.
"""

import json
import subprocess
import sys
import textwrap

import pytest

from cli_helpers import TINY_TRAINING, tiny_training
from pushgrasp.agents import POLICIES
from pushgrasp.agents.medqn import MEDQN_VARIANTS
from pushgrasp.agents.registry import AGENTS, agent_kind, get_agent, list_agents, parse_agent_list
from pushgrasp.evaluation.report import validate_result
from pushgrasp.runs.checkpoint import list_checkpoints, verify_checkpoint
from pushgrasp.runs.logs import CSV_COLUMNS, TIMING_COLUMNS, read_csv_rows

ITERATIONS = 6  # TINY_TRAINING checkpoints every 4: checkpoints at 4 and 6 (the final one)
EVAL = ["--protocol", "clutter", "--trials", "1", "--objects", "2", "--max-actions", "3", "--no-progress"]

DRIVER = textwrap.dedent(
    """
    import contextlib, io, json, sys, time
    from pathlib import Path
    from pushgrasp.cli import main

    root, iterations, tiny, evaluation, agents = Path(sys.argv[1]), sys.argv[2], json.loads(sys.argv[3]), \\
        json.loads(sys.argv[4]), json.loads(sys.argv[5])

    def run(argv):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exit_:
                code = exit_.code if isinstance(exit_.code, int) else (print(exit_.code, file=err) or 1)
            except Exception as error:  # recorded for the agent's own test to report
                import traceback
                traceback.print_exc(file=err)
                code = 99
        return {"rc": code, "out": out.getvalue(), "err": err.getvalue()[-4000:]}

    report = {}
    for name, kind in agents.items():
        run_dir = root / name
        start = time.perf_counter()
        train = run(["train", "--agent", name, "--iterations", iterations, "--run-dir", str(run_dir),
                     "--seed", "3", "--no-progress", "--set", *tiny])
        who = ["--checkpoint", str(run_dir)] if kind == "learned" else ["--agent", name, "--resolution", "0.008"]
        evaluate = run(["evaluate", *who, *evaluation, "--out", str(root / f"{name}.json")])
        report[name] = {"train": train, "evaluate": evaluate, "seconds": time.perf_counter() - start}
    print(json.dumps(report))
    """
)


@pytest.fixture(scope="module")
def all_agents(tmp_path_factory):
    root = tmp_path_factory.mktemp("agents")
    agents = {name: spec.kind for name, spec in AGENTS.items()}
    args = [
        str(root),
        str(ITERATIONS),
        json.dumps(TINY_TRAINING),
        json.dumps([*EVAL, "--torch-threads", "1"]),
    ]
    result = subprocess.run(
        [sys.executable, "-c", DRIVER, *args, json.dumps(agents)], capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return root, json.loads(result.stdout.strip().splitlines()[-1])


def test_registry_covers_every_method():
    assert list_agents("learned") == list(MEDQN_VARIANTS)
    assert list_agents("rule") == list(POLICIES) == ["heuristic", "random"]
    assert list_agents() == [*MEDQN_VARIANTS, "heuristic", "random"]
    assert {"medqn", "medqn-auto", "vpg", "vpg-depth", "grasp-only", "dqn"} <= set(list_agents("learned"))
    assert agent_kind("vpg") == "learned" and agent_kind("heuristic") == "rule"
    assert get_agent("random").description and not get_agent("random").learns
    assert parse_agent_list(" medqn, heuristic ,") == ("medqn", "heuristic")
    with pytest.raises(ValueError, match="unknown agent 'ppo'; expected one of"):
        parse_agent_list("medqn,ppo")
    with pytest.raises(ValueError, match="more than once"):
        parse_agent_list("vpg,vpg")
    with pytest.raises(ValueError, match="kind must be"):
        list_agents("neural")


@pytest.mark.slow  # the all_agents fixture: every agent trains and is evaluated
@pytest.mark.parametrize("name", list(AGENTS))
def test_agent_trains_and_evaluates(all_agents, name):
    root, report = all_agents
    train, evaluate = report[name]["train"], report[name]["evaluate"]
    assert train["rc"] == 0, train["err"]
    assert evaluate["rc"] == 0, evaluate["err"]
    run_dir = root / name

    rows = read_csv_rows(run_dir / "log.csv")
    assert len(rows) == ITERATIONS and list(rows[0]) == list(CSV_COLUMNS)
    assert [int(r["iteration"]) for r in rows] == list(range(ITERATIONS))
    assert all(r["primitive"] in ("push", "grasp") and r["reward"] != "" for r in rows)
    assert list(run_dir.glob("tensorboard/events.out.tfevents.*"))
    assert [it for it, _ in list_checkpoints(run_dir / "checkpoints")] == [6, 4]
    files = set(verify_checkpoint(run_dir / "checkpoints" / "ckpt-00000006").manifest["files"])
    config = json.loads((run_dir / "config.json").read_text())
    steps = [int(r["gradient_steps"]) for r in rows]
    assert steps == sorted(steps), "gradient steps are cumulative"
    for row in rows:
        assert row["grasp_success"] in ("0", "1") and row["explored"] in ("0", "1")
        assert row["primitive"] == "grasp" or row["grasp_success"] == "0"
        assert 0 <= int(row["objects_left"]) <= 2
    if agent_kind(name) == "learned":
        assert config["agent_name"] == name
        assert {"agent.pt", "trainer.json"} <= files
        # TINY_TRAINING: learning starts with the 2nd transition, so the first row has no loss and the last has
        assert rows[0]["loss"] == "" and steps[0] == 0
        assert steps[-1] > 0 and rows[-1]["loss"] != ""
        # a row has a loss exactly when the iteration took gradient steps
        took_steps = [after > before for before, after in zip([0, *steps], steps, strict=False)]
        assert [r["loss"] != "" for r in rows] == took_steps
    else:
        assert config["agent"] == name and config["format"] == "pushgrasp.rule-run/1"
        assert files == {"trainer.json"}
        assert all(r["gradient_steps"] == "0" and r["loss"] == "" and r["explored"] == "0" for r in rows)
        assert "no learning" in train["out"]
    if name == "grasp-only":
        assert {r["primitive"] for r in rows} == {"grasp"}

    result = validate_result(json.loads((root / f"{name}.json").read_text()))
    assert result["agent"] == name and result["protocol"] == "clutter" and len(result["trials"]) == 1
    (trial,) = result["trials"]
    assert trial["objects"] == 2 and 1 <= trial["actions"] <= 3
    assert trial["pushes"] + trial["grasp_attempts"] == trial["actions"]
    assert 0 <= trial["grasp_successes"] <= trial["grasp_attempts"]
    assert trial["cleared"] or trial["actions"] == 3  # not cleared: it ran out of actions
    outcomes = trial["outcomes"]  # one letter per action: G grasped, F/f missed, P/p pushed
    assert len(outcomes) == trial["actions"] and outcomes.count("G") == trial["grasp_successes"]
    assert sum(c in "GFf" for c in outcomes) == trial["grasp_attempts"]
    if name == "grasp-only":
        assert trial["pushes"] == 0
    # one trial: the figures are that trial's, by the project's rules
    attempts = trial["grasp_attempts"]
    assert result["completion"] == pytest.approx(100.0 * trial["cleared"])
    assert result["grasp_success"] == pytest.approx(
        100.0 * trial["grasp_successes"] / attempts if attempts else 0.0
    )
    assert result["action_efficiency"] == pytest.approx(100.0 * min(2, trial["actions"]) / trial["actions"])


@pytest.mark.slow  # the all_agents fixture
def test_all_agents_timing_covers_their_logged_iterations(all_agents):
    root, report = all_agents
    seconds = {name: round(entry["seconds"], 1) for name, entry in report.items()}
    print(f"train + evaluate seconds per agent: {seconds}")  # shown with -s
    assert list(report) == list(AGENTS)
    for name, entry in report.items():
        logged = [float(r["seconds"]) for r in read_csv_rows(root / name / "log.csv")]
        assert len(logged) == ITERATIONS and all(s > 0 for s in logged), name
        # the driver's clock runs around the whole command, the log's around each iteration inside it
        assert sum(logged) < entry["seconds"], (name, sum(logged), entry["seconds"])


def test_rule_agent_resume_is_exact(tmp_path):
    from pushgrasp.config.presets import make_config
    from pushgrasp.training.loop import train_rule_agent

    # a checkpoint every 3 iterations besides each run's final one
    overrides = tiny_training("training.checkpoint_every=3", "training.tensorboard=false")
    straight = make_config("fast", overrides=overrides, iterations=8, seed=5)
    train_rule_agent("random", straight, tmp_path / "straight", progress=False)
    # 5 iterations (the last checkpoint is mid-episode), then resumed to 8 from that checkpoint
    train_rule_agent(
        "random",
        make_config("fast", overrides=overrides, iterations=5, seed=5),
        tmp_path / "cut",
        progress=False,
    )
    notes = []
    result = train_rule_agent(
        "random", straight, tmp_path / "cut", resume=True, progress=False, report=notes.append
    )
    assert result.resumed_from == 5 and result.iterations == 8
    assert any("resuming" in n for n in notes) and not any("warning" in n for n in notes)

    def strip(rows):
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]

    a, b = read_csv_rows(tmp_path / "straight" / "log.csv"), read_csv_rows(tmp_path / "cut" / "log.csv")
    assert len(a) == len(b) == 8
    assert strip(a) == strip(b)
    assert len({(r["rotation"], r["row"], r["col"]) for r in a}) > 1  # the random stream is really used


def test_rule_and_learned_runs_refuse_each_other(tmp_path, capsys):
    from pushgrasp.cli import main
    from pushgrasp.config.presets import make_config
    from pushgrasp.runs.directory import ResumeError
    from pushgrasp.training.loop import train_rule_agent

    config = make_config("fast", overrides=[*TINY_TRAINING, "training.tensorboard=false"], iterations=2)
    train_rule_agent("heuristic", config, tmp_path / "h", progress=False)
    assert main(["train", "--agent", "medqn", "--run-dir", str(tmp_path / "h"), "--resume"]) == 2
    assert "holds a 'heuristic' run, not a 'medqn' run" in capsys.readouterr().err
    with pytest.raises(ResumeError, match="holds a 'heuristic' run, not a 'random' run"):
        train_rule_agent("random", config, tmp_path / "h", resume=True, progress=False)
    with pytest.raises(FileExistsError, match="already holds a run"):
        train_rule_agent("heuristic", config, tmp_path / "h", progress=False)
    with pytest.raises(ValueError, match="learns"):
        train_rule_agent("medqn", config, tmp_path / "m", progress=False)
    assert (
        main(
            [
                "train",
                "--agent",
                "heuristic",
                "--run-dir",
                str(tmp_path / "h"),
                "--resume",
                "--set",
                "env.num_objects=3",
            ]
        )
        == 2
    )
    assert "only the iteration count and training.torch_threads may change" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="rule agent 'heuristic'"):
        main(["evaluate", "--checkpoint", str(tmp_path / "h"), "--protocol", "clutter"])
    with pytest.raises(SystemExit, match="agent 'vpg' learns"):
        main(["evaluate", "--agent", "vpg", "--protocol", "clutter"])
