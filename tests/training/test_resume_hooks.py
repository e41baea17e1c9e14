"""Exact resume with the training-time hooks on (greedy evaluation every ``eval_every`` iterations, the value
probe every ``probe_every``) and for the ``vpg`` agent through the loop: a run stopped at a checkpoint and
resumed writes the same ``log.csv`` (timing columns aside), owes and runs the same evaluations with the same
figures, and writes the same probe files as the run made straight through.

The runs are :data:`cli_helpers.TINY_TRAINING` (56² heightmaps, 4 rotations, 2 objects, 3 actions an episode)
called in-process. The probe's fixed scene set (10 scenes, ~130 greedy steps, ~17 s on the 2-core machine)
is cut to one one-object scene here by wrapping :func:`pushgrasp.agents.probe.probe_values`; the hook, its
schedule and its files are the real ones.
"""

from __future__ import annotations

import functools
import json

import pytest

from cli_helpers import TINY_TRAINING
from pushgrasp.config.presets import make_config
from pushgrasp.runs.logs import TIMING_COLUMNS, read_csv_rows
from pushgrasp.training import hooks
from pushgrasp.training.loop import train

ITERATIONS = 8
HOOKS = [
    # ε and the learning rate relative to the run length would stretch when a run stopped at K is resumed
    # to 8: a fixed ε ramp and a constant rate here
    "agent.epsilon_decay_fraction=none",
    "agent.lr_end=none",
    "training.tensorboard=false",
    "training.eval_episodes=1",
    "training.eval_max_actions=3",
]


def config(agent, iterations, extra):
    return make_config(
        "fast", agent=agent, overrides=[*TINY_TRAINING, *HOOKS, *extra], iterations=iterations, seed=7
    )


def straight_and_resumed(tmp_path, agent, cut, extra):
    """The run made straight through, and the same run stopped after ``cut`` iterations then resumed."""
    straight = train(config(agent, ITERATIONS, extra), tmp_path / "straight", progress=False)
    first = train(config(agent, cut, extra), tmp_path / "cut", progress=False)
    notes: list[str] = []
    second = train(
        config(agent, ITERATIONS, extra), tmp_path / "cut", resume=True, progress=False, report=notes.append
    )
    assert second.resumed_from == cut and second.iterations == straight.iterations == ITERATIONS
    assert any("resuming" in n for n in notes) and not any("warning" in n.lower() for n in notes), notes
    return straight, first, second


def untimed_rows(path):
    return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in read_csv_rows(path)]


def assert_same_logs(tmp_path):
    straight = untimed_rows(tmp_path / "straight" / "log.csv")
    resumed = untimed_rows(tmp_path / "cut" / "log.csv")
    assert len(straight) == len(resumed) == ITERATIONS
    assert straight == resumed
    assert [r["iteration"] for r in straight] == [str(i) for i in range(ITERATIONS)]
    assert any(r["loss"] for r in straight)  # learning happened: the weights the hooks see change
    return straight


@pytest.fixture
def small_probe(monkeypatch):
    """The probe on one one-object scene (the hook and its files as they are)."""
    monkeypatch.setattr(
        hooks, "probe_values", functools.partial(hooks.probe_values, objects=(1,), scenes_per_size=1)
    )


def test_resume_with_evaluation_and_probe_is_exact(tmp_path, small_probe):
    """Stopped at iteration 4, where an evaluation, the probe and a checkpoint all fall (the evaluation runs
    before the checkpoint, so the resumed run must not run it again), mid-episode."""
    extra = ["training.eval_every=2", "training.probe_every=4", "training.checkpoint_every=4"]
    straight, first, second = straight_and_resumed(tmp_path, "medqn", 4, extra)
    rows = assert_same_logs(tmp_path)
    assert rows[3]["terminated"] == rows[3]["truncated"] == "0"  # the cut is inside an episode
    assert [e["iteration"] for e in straight.evaluations] == [2.0, 4.0, 6.0, 8.0]
    assert [e["iteration"] for e in first.evaluations] == [2.0, 4.0]
    assert [e["iteration"] for e in second.evaluations] == [6.0, 8.0]
    assert straight.evaluations == first.evaluations + second.evaluations  # the figures, exactly
    assert set(straight.evaluations[0]) == {
        "iteration",
        "completion",
        "grasp_success",
        "action_efficiency",
        "return",
        "episodes",
    }
    names = sorted(p.name for p in (tmp_path / "straight" / "probe").iterdir())
    assert names == ["iter-000004.json", "iter-000008.json"]
    assert sorted(p.name for p in (tmp_path / "cut" / "probe").iterdir()) == names
    for name in names:
        a = json.loads((tmp_path / "straight" / "probe" / name).read_text())
        b = json.loads((tmp_path / "cut" / "probe" / name).read_text())
        assert a == b and a["steps"] >= 1


def test_vpg_resume_through_the_loop_is_exact(tmp_path):
    """``--agent vpg`` (SGD with momentum, one step on the current transition, rank replay, VPG's reward),
    stopped mid-episode at 5 with its evaluation every 3 iterations."""
    extra = ["training.eval_every=3"]
    straight, first, second = straight_and_resumed(tmp_path, "vpg", 5, extra)
    assert json.loads((tmp_path / "cut" / "config.json").read_text())["agent_name"] == "vpg"
    rows = assert_same_logs(tmp_path)
    assert rows[4]["terminated"] == rows[4]["truncated"] == "0"  # the cut is inside an episode
    assert [e["iteration"] for e in straight.evaluations] == [3.0, 6.0]
    assert [e["iteration"] for e in first.evaluations] == [3.0]
    assert [e["iteration"] for e in second.evaluations] == [6.0]
    assert straight.evaluations == first.evaluations + second.evaluations
