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

from pushgrasp.agents import POLICIES
from pushgrasp.agents.medqn import MEDQN_VARIANTS
from pushgrasp.agents.registry import AGENTS, agent_kind, get_agent, list_agents, parse_agent_list
from pushgrasp.evaluation.report import validate_result
from pushgrasp.training.checkpoint import list_checkpoints, verify_checkpoint
from pushgrasp.training.logging import CSV_COLUMNS, TIMING_COLUMNS, read_csv_rows

ITERATIONS = 6
TINY = [
    "env.num_objects=2",
    "env.resolution=0.008",
    "env.max_actions=3",
    "network.rotations=4",
    "replay.capacity=16",
    "training.learning_starts=3",
    "training.checkpoint_every=4",
    "training.eval_every=0",
    "training.torch_threads=1",
]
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
    args = [str(root), str(ITERATIONS), json.dumps(TINY), json.dumps([*EVAL, "--torch-threads", "1"])]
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
    if agent_kind(name) == "learned":
        assert config["agent_name"] == name
        assert {"agent.pt", "trainer.json"} <= files
        assert int(rows[-1]["gradient_steps"]) > 0 and rows[-1]["loss"] != ""
    else:
        assert config["agent"] == name and config["format"] == "pushgrasp.rule-run/1"
        assert files == {"trainer.json"}
        assert all(r["gradient_steps"] == "0" and r["loss"] == "" and r["explored"] == "0" for r in rows)
        assert "no learning" in train["out"]
    if name == "grasp-only":
        assert {r["primitive"] for r in rows} == {"grasp"}

    result = validate_result(json.loads((root / f"{name}.json").read_text()))
    assert result["agent"] == name and result["protocol"] == "clutter" and len(result["trials"]) == 1
    assert 1 <= result["trials"][0]["actions"] <= 3


def test_all_agents_timing(all_agents):
    _, report = all_agents
    seconds = {name: round(entry["seconds"], 1) for name, entry in report.items()}
    print(f"train + evaluate seconds per agent: {seconds}")
    assert set(seconds) == set(AGENTS)


def test_rule_agent_resume_is_exact(tmp_path):
    from pushgrasp.training.config import make_config
    from pushgrasp.training.rule_loop import train_rule_agent

    overrides = [*TINY, "training.checkpoint_every=3", "training.tensorboard=false"]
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
    from pushgrasp.training.config import make_config
    from pushgrasp.training.loop import ResumeError
    from pushgrasp.training.rule_loop import train_rule_agent

    config = make_config("fast", overrides=[*TINY, "training.tensorboard=false"], iterations=2)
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
    assert "only the iteration count may change" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="rule agent 'heuristic'"):
        main(["evaluate", "--checkpoint", str(tmp_path / "h"), "--protocol", "clutter"])
    with pytest.raises(SystemExit, match="agent 'vpg' learns"):
        main(["evaluate", "--agent", "vpg", "--protocol", "clutter"])
