"""``pushgrasp train`` as a user runs it: a subprocess smoke run, and the command line's errors."""

import itertools
import json
import subprocess
import sys

import pytest

from cli_helpers import SMOKE_TRAINING, TINY_TRAINING, pushgrasp
from pushgrasp.cli import main
from pushgrasp.config.schema import load_config
from pushgrasp.runs.checkpoint import list_checkpoints, verify_checkpoint
from pushgrasp.runs.logs import CSV_COLUMNS, read_csv_rows
from pushgrasp.runs.vpg_session import read_vpg_session


def test_smoke_run_writes_log_tensorboard_config_and_checkpoints(tmp_path):
    run_dir = tmp_path / "run"
    result = pushgrasp(
        "train", "--preset", "fast", "--iterations", "30", "--run-dir", run_dir, "--seed", "2",
        "--set", *SMOKE_TRAINING, "agent.lr=3e-4",
    )  # fmt: skip
    assert "trained 30 iterations" in result.stdout
    assert "train fast/medqn" in result.stderr  # the progress bar goes to stderr

    config = load_config(run_dir / "config.json")
    assert config.preset == "fast" and config.training.iterations == 30 and config.training.seed == 2
    assert config.agent.lr == 3e-4 and config.env.num_objects == 2 and config.network.rotations == 4

    rows = read_csv_rows(run_dir / "log.csv")
    assert len(rows) == 30 and list(rows[0]) == list(CSV_COLUMNS)
    assert [int(r["iteration"]) for r in rows] == list(range(30))
    learning = [r for r in rows if r["loss"]]
    # SMOKE_TRAINING: the 10th transition starts learning, one gradient step per iteration from then on
    assert learning and int(learning[0]["iteration"]) == 9
    assert all(r["primitive"] in ("push", "grasp") for r in rows)
    for before, after in itertools.pairwise(rows):  # an object leaves the table grasped or pushed out, only
        if after["episode"] == before["episode"]:
            gone = int(before["objects_left"]) - int(after["objects_left"])
            assert gone == int(after["grasp_success"]) + int(after["pushed_out"]), (before, after)
    assert all(float(r["seconds"]) > 0 and 0 <= float(r["epsilon"]) <= 1 for r in rows)
    stamps = [float(r["wall_time"]) for r in rows]  # steps per second over any stretch of the run
    assert (
        stamps == sorted(stamps)
        and stamps[-1] - stamps[0] >= sum(float(r["seconds"]) for r in rows[1:]) * 0.9
    )
    assert int(rows[-1]["gradient_steps"]) == 21

    events = list((run_dir / "tensorboard").glob("events.out.tfevents.*"))
    assert events
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags = EventAccumulator(str(run_dir / "tensorboard")).Reload().Tags()["scalars"]
    assert {"train/reward", "train/loss", "train/epsilon", "train/seconds", "eval/completion"} <= set(tags)

    assert [it for it, _ in list_checkpoints(run_dir / "checkpoints")] == [30, 15]
    manifest = verify_checkpoint(run_dir / "checkpoints" / "ckpt-00000030").manifest
    assert manifest["metadata"]["config"]["agent"]["lr"] == 3e-4
    assert manifest["metadata"]["csv_rows"] == 30
    assert {"agent.pt", "trainer.json", "replay/replay.json"} <= set(manifest["files"])

    # VPG's session layout, rewritten at each checkpoint from the CSV: one row per iteration, a clearance
    # entry at each episode's end
    session = read_vpg_session(run_dir / "vpg")
    assert session.actions.shape == (30, 4)
    assert session.actions[:, 0].tolist() == [int(r["primitive"] == "grasp") for r in rows]
    assert session.rewards.tolist() == [
        1.0 if r["grasp_success"] == "1" else 0.5 if r["push_changed_scene"] == "1" else 0.0 for r in rows
    ]
    ends = [k + 1 for k, r in enumerate(rows) if r["terminated"] == "1" or r["truncated"] == "1"]
    assert session.clearance.tolist() == ends and ends
    assert [p.name for p in (run_dir / "vpg" / "models").iterdir()] == ["pushgrasp.reinforcement.json"]

    from pushgrasp.runs.loading import load_agent

    agent, saved = load_agent(run_dir / "checkpoints" / "ckpt-00000030")
    assert saved == config and agent.num_updates == 21


def test_vpg_variant_also_trains_on_the_current_transition(tmp_path):
    run_dir = tmp_path / "vpg"
    pushgrasp(
        "train", "--preset", "fast", "--agent", "vpg", "--iterations", "5", "--run-dir", run_dir,
        "--no-progress", "--set", *TINY_TRAINING,
    )  # fmt: skip
    config = load_config(run_dir / "config.json")
    assert config.env.reward == "vpg" and config.replay.mode == "rank" and config.training.train_on_current
    steps = [int(r["gradient_steps"]) for r in read_csv_rows(run_dir / "log.csv")]
    # learning starts with the 2nd transition (TINY_TRAINING); then the current transition + one replayed
    # batch per iteration
    assert steps == [0, 2, 4, 6, 8]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--set", "agent.lrr=1"], "did you mean lr"),
        (["agent.lr=abc"], "agent.lr: expected a float, got 'abc'"),
        (["--set", "env.num_objects=99"], "env.num_objects must be in 1..30"),
        (["--agent", "ppo"], "unknown agent 'ppo'; expected one of"),
        (["--preset", "gpu"], "unknown preset 'gpu'"),
        (["--resume"], "--resume needs --run-dir"),
        (["--set", "env.robot=panda"], "env.robot must be one of"),
        ([], "--run-dir is required"),
    ],
)
def test_command_line_errors(capsys, argv, message):
    assert main(["train", *argv]) == 2
    assert message in capsys.readouterr().err


def test_list_keys_and_print_config(capsys):
    assert main(["train", "--preset", "cpu", "--list-keys"]) == 0
    out = capsys.readouterr().out
    assert "network.trunk (str) = 'densenet121'" in out and "agent.lr (float)" in out
    assert main(["train", "--preset", "paper", "--agent", "dqn", "--print-config", "agent.gamma=0.9"]) == 0
    config = json.loads(capsys.readouterr().out)
    assert config["agent_name"] == "dqn" and config["agent"]["eta"] == 0.0 and config["agent"]["gamma"] == 0.9
    assert config["network"]["trunk"] == "densenet121" and config["replay"]["capacity"] == 580_000


def test_run_subcommand_does_not_import_torch():
    # Registering `train` must not slow down `pushgrasp run`.
    code = "import sys, pushgrasp.cli as c; c.build_parser(); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60).stdout
    assert out.strip() == "False"
