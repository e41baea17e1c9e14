"""Honest values: return bounds, bounded targets, the training-time diagnostic and the value probe."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cli_helpers import TINY_TRAINING, pushgrasp
from pushgrasp.agents.probe import _summarise
from pushgrasp.config.presets import make_config
from pushgrasp.numerics import discounted_returns
from pushgrasp.replay.prioritized import ReplaySample
from pushgrasp.sim.rewards import StepBounds, make_reward, return_bounds
from pushgrasp.training.episodes import LoopState, episode_value_error, reset_episode
from pushgrasp.training.learners import with_value_bounds


def test_return_bounds_of_the_paper_reward_by_hand():
    bounds = make_reward("paper").step_bounds()
    assert bounds == StepBounds(10.0, pytest.approx(-0.09), pytest.approx(0.07))
    low, high = return_bounds(bounds, np.array([0, 1, 2, 3]), 0.5)
    # n successes first (10 + 5 + 2.5 …), then at most 0.07 a step forever: 0.07·0.5ⁿ/0.5.
    np.testing.assert_allclose(high, [0.0, 10.0 + 0.07, 15.0 + 0.035, 17.5 + 0.0175])
    np.testing.assert_allclose(low, [0.0, -0.18, -0.18, -0.18])  # −0.09 a step forever
    vpg_low, vpg_high = return_bounds(make_reward("vpg").step_bounds(), 1, 0.5)
    assert float(vpg_high) == pytest.approx(1.0 + 0.5) and float(vpg_low) == 0.0
    with pytest.raises(ValueError, match="objects_left"):
        return_bounds(bounds, -1, 0.5)


def test_discounted_returns_by_hand():
    np.testing.assert_allclose(discounted_returns([1.0, 0.0, 10.0], 0.5), [1.0 + 2.5, 5.0, 10.0])
    assert discounted_returns([], 0.5).size == 0


def test_episode_value_error_is_q_minus_the_achieved_return():
    state = LoopState(episode_q=[4.0, 11.0], episode_rewards=[0.0, 10.0])
    # G = [0 + 0.5·10, 10] = [5, 10]; errors −1 and +1.
    assert episode_value_error(state, 0.5) == pytest.approx(0.0)
    assert math.isnan(episode_value_error(LoopState(), 0.5))


def test_with_value_bounds_reads_objects_left_of_the_next_state():
    config = make_config("fast")
    batch = ReplaySample(
        obs_color=np.zeros((2, 4, 4, 3), np.uint8),
        obs_depth=np.zeros((2, 4, 4), np.float32),
        actions=np.zeros((2, 4), np.int64),
        rewards=np.zeros(2, np.float32),
        next_obs_color=np.zeros((2, 4, 4, 3), np.uint8),
        next_obs_depth=np.zeros((2, 4, 4), np.float32),
        terminated=np.zeros(2, bool),
        truncated=np.zeros(2, bool),
        indices=np.arange(2),
        weights=np.ones(2, np.float32),
        extras={"objects_left": np.array([1, 3])},
    )
    bounded = with_value_bounds(batch, config)
    np.testing.assert_allclose(bounded.extras["value_high"], [10.07, 17.5175])
    assert "value_high" not in batch.extras  # a new batch, the sampled one untouched
    with pytest.raises(ValueError, match="objects_left"):
        with_value_bounds(ReplaySample(**{**batch.__dict__, "extras": {}}), config)


def test_probe_summary_by_objects_left():
    bounds = make_reward("paper").step_bounds()
    records = [(1, 12.0, 10.0, False), (1, 9.0, 10.0, False), (2, 14.0, 15.0, True)]
    result = _summarise(records, bounds, 0.5)
    one, two = result["rows"]
    assert one["objects"] == 1 and one["steps"] == 2 and one["mean_error"] == pytest.approx(0.5)
    assert one["above_bound"] == 1 and one["bound"] == pytest.approx(10.07)
    assert two["truncated_steps"] == 1 and two["above_bound"] == 0
    assert result["mean_error"] == pytest.approx((2.0 - 1.0 - 1.0) / 3)
    assert result["above_bound"] == 1


def test_training_writes_probes_and_diagnose_reads_them(tmp_path):
    run = tmp_path / "run"
    pushgrasp(
        "train", "--run-dir", run, "--iterations", "4", "--no-progress", "--preset", "fast", "--seed", "2",
        "--set", *TINY_TRAINING, "training.probe_every=4",
    )  # fmt: skip
    probe = json.loads((run / "probe" / "iter-000004.json").read_text())
    assert probe["iteration"] == 4 and probe["steps"] > 0
    assert [row["objects"] for row in probe["rows"]] == sorted(row["objects"] for row in probe["rows"])
    listed = pushgrasp("diagnose", "--run", run)
    assert "iteration 4:" in listed.stdout and "above bound" in listed.stdout
    out = tmp_path / "probe.json"
    fresh = pushgrasp(
        "diagnose", "--checkpoint", run, "--objects", "1", "2", "--scenes-per-size", "1", "--out", out,
        "--torch-threads", "1",
    )  # fmt: skip
    assert "max Q − return" in fresh.stdout
    # progress on stderr: what it loads at once, then a line per probe scene
    assert (
        fresh.stderr.index("loading")
        < fresh.stderr.index("probe scene 1/2")
        < fresh.stderr.index("probe scene 2/2")
    )
    assert {row["objects"] for row in json.loads(out.read_text())["rows"]} <= {1, 2}
    missing = pushgrasp("diagnose", "--run", tmp_path, check=False)
    assert missing.returncode != 0 and "no probe" in missing.stderr


def test_sparse_training_scenes_are_a_function_of_the_episode_seed():
    class Recorder:
        def __init__(self):
            self.calls = []

        def reset(self, *, seed, options=None):
            self.calls.append((seed, dict(options or {})))
            return None, {}

    config = make_config("fast", overrides=["env.min_objects=2", "env.num_objects=6"])
    env = Recorder()
    for episode in [*range(40), 3]:
        reset_episode(env, config, episode)
    counts = [options["num_objects"] for _, options in env.calls]
    assert set(counts) == {2, 3, 4, 5, 6}  # uniform over the range …
    assert env.calls[-1] == env.calls[3]  # … and the same for the same episode (exact resume)
    plain = Recorder()
    reset_episode(plain, make_config("fast", overrides=["env.min_objects=none"]), 3)
    assert plain.calls == [(env.calls[3][0], {})]
    with pytest.raises(ValueError, match="min_objects"):
        make_config("fast", overrides=["env.min_objects=11"])
