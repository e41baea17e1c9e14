"""The action set (``MEDQNConfig.action_mask``): which pixels are actions, and that acting, the no-retry
policy and the bootstrap targets all range over that set only."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torch import nn

from pushgrasp.agents.greedy import GreedyAgentPolicy
from pushgrasp.agents.medqn import MEDQNAgent, MEDQNConfig
from pushgrasp.agents.policy import GRASP, PUSH
from pushgrasp.config.presets import make_config, with_agent_variant
from pushgrasp.models import QNetworkConfig
from pushgrasp.perception.action_masks import MASKED_Q, mask_q, valid_actions
from pushgrasp.replay.prioritized import ReplaySample
from pushgrasp.runs.loading import load_policy

H = W = 16
R = 4
NET = QNetworkConfig(
    trunk="fast", rotations=R, trunk_kwargs={"widths": (8, 16, 16, 16)}, head_hidden=8, value_hidden=8
)


def _scene() -> np.ndarray:
    """A 16×16 heightmap of VPG's workspace (28 mm cells: ``push_mask_radius`` 5 cm is 2 cells) with one
    3 cm block on rows 4-6, cols 5-8."""
    depth = np.zeros((H, W), dtype=np.float32)
    depth[4:7, 5:9] = 0.03
    return depth


# ------------------------------------------------------------------------------------------ pure maths


def test_grasps_on_occupied_cells_pushes_within_the_radius() -> None:
    depth = _scene()
    valid = valid_actions(depth, occupied_height=0.01, push_radius_cells=2)
    assert valid.shape == (2, H, W) and valid.dtype == bool
    np.testing.assert_array_equal(valid[GRASP], depth > 0.01)
    # Pushes: the block dilated by 2 cells in every direction (Chebyshev), nothing beyond.
    expected = np.zeros((H, W), dtype=bool)
    expected[2:9, 3:11] = True
    np.testing.assert_array_equal(valid[PUSH], expected)
    # A cell exactly at the threshold is not occupied; radius 0 gives pushes on the object only.
    flat = np.full((H, W), 0.01, dtype=np.float32)
    flat[0, 0] = 0.0101
    only = valid_actions(flat, 0.01, 0)
    assert only[GRASP].sum() == 1 and only[PUSH].sum() == 1 and only[GRASP, 0, 0]


def test_an_empty_looking_table_allows_everything_and_batches_stack() -> None:
    empty = np.zeros((H, W), dtype=np.float32)
    assert valid_actions(empty, 0.01, 3).all()
    both = valid_actions(np.stack([empty, _scene()]), 0.01, 1)
    assert both.shape == (2, 2, H, W)
    assert both[0].all() and not both[1].all()
    np.testing.assert_array_equal(both[1], valid_actions(_scene(), 0.01, 1))


@pytest.mark.parametrize("shape", [(H,), (1, 1, H, W)])
def test_valid_actions_rejects_a_bad_heightmap(shape) -> None:
    with pytest.raises(ValueError, match="depth must be"):
        valid_actions(np.zeros(shape), 0.01, 1)


@pytest.mark.parametrize("radius", [-1, 1.5, True])
def test_valid_actions_rejects_a_bad_radius(radius) -> None:
    with pytest.raises(ValueError, match="push_radius_cells"):
        valid_actions(_scene(), 0.01, radius)


def test_mask_q_sets_only_the_invalid_pixels() -> None:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(2, R, H, W)).astype(np.float32)
    valid = valid_actions(_scene(), 0.01, 1)
    out = mask_q(q, valid)
    assert out.dtype == q.dtype and out is not q
    for p in (PUSH, GRASP):
        for k in range(R):
            np.testing.assert_array_equal(out[p, k][valid[p]], q[p, k][valid[p]])
            assert (out[p, k][~valid[p]] == MASKED_Q).all()
    with pytest.raises(ValueError, match="does not match"):
        mask_q(q, valid[:, :-1])


# ---------------------------------------------------------------------------------------- in the agent


def _agent(**kw) -> MEDQNAgent:
    return MEDQNAgent(MEDQNConfig(network=NET, **kw), (H, W), seed=0)


def _planted_q() -> np.ndarray:
    """Q-maps whose best pixel is empty table (row 14, col 14: 10 cm from the block), the best grasp on the
    block 5.0 at (rotation 2, row 5, col 6), everything else 0."""
    q = np.zeros((2, R, H, W), dtype=np.float32)
    q[GRASP, 1, 14, 14] = 50.0
    q[PUSH, 0, 14, 14] = 40.0
    q[GRASP, 2, 5, 6] = 5.0
    return q


def test_greedy_act_chooses_within_the_action_set(monkeypatch) -> None:
    depth = _scene()
    obs = {"color": np.zeros((H, W, 3), np.uint8), "depth": depth}
    rng = np.random.default_rng(1)
    for mode, expected, best in (("none", (GRASP, 1, 14, 14), 50.0), ("occupied", (GRASP, 2, 5, 6), 5.0)):
        agent = _agent(action_mask=mode)
        monkeypatch.setattr(agent.online, "q_maps", lambda color, depth: _planted_q())
        action, info = agent.act(obs, rng, step=0, greedy=True)
        assert (action.primitive, action.rotation, action.row, action.col) == expected
        assert info["max_q"] == pytest.approx(best)
        assert info["grasp_max_q"] == pytest.approx(best)
    assert info["push_max_q"] == pytest.approx(0.0)  # the push at (14, 14) is 10 cm from the block: masked


def test_boltzmann_samples_never_leave_the_action_set(monkeypatch) -> None:
    agent = _agent(action_mask="occupied", eta=10.0, epsilon_start=0.0, epsilon_end=0.0)
    monkeypatch.setattr(agent.online, "q_maps", lambda color, depth: _planted_q())
    depth = _scene()
    valid = agent.valid_actions(depth)
    obs = {"color": np.zeros((H, W, 3), np.uint8), "depth": depth}
    rng = np.random.default_rng(2)
    picks = [agent.act(obs, rng, step=0)[0] for _ in range(200)]
    assert all(valid[a.primitive, a.row, a.col] for a in picks)
    assert len({(a.primitive, a.row, a.col) for a in picks}) > 10  # η = 10 spreads over the set


def test_no_retry_policy_keeps_the_action_set(monkeypatch) -> None:
    agent = _agent(action_mask="occupied")
    monkeypatch.setattr(agent.online, "q_maps", lambda color, depth: _planted_q())
    obs = {"color": np.zeros((H, W, 3), np.uint8), "depth": _scene()}
    rng = np.random.default_rng(3)
    for radius in (0.0, 0.02):
        policy = GreedyAgentPolicy(agent, repeat_radius=radius)
        first = policy.act(obs, rng)
        assert (first.primitive, first.rotation, first.row, first.col) == (GRASP, 2, 5, 6)
        # The maps it shows (Q-map pictures) are the network's, not the masked ones' −10⁶.
        np.testing.assert_array_equal(policy.q_maps(obs), _planted_q())
    second = policy.act(obs, rng)  # the block's best grasp was tried on an unchanged scene: another one
    assert agent.valid_actions(obs["depth"])[second.primitive, second.row, second.col]


class _Fixed(nn.Module):
    """A stand-in network whose maps are ``_planted_q`` for every sample."""

    def forward(self, color, depth, rotations=None) -> torch.Tensor:
        return torch.from_numpy(_planted_q())[None].expand(len(depth), -1, -1, -1, -1).clone()


def _batch(depth: np.ndarray) -> ReplaySample:
    color = np.zeros((1, H, W, 3), np.uint8)
    return ReplaySample(
        obs_color=color,
        obs_depth=depth[None],
        actions=np.array([[GRASP, 0, 5, 6]]),
        rewards=np.array([1.0], np.float32),
        next_obs_color=color,
        next_obs_depth=depth[None],
        terminated=np.array([False]),
        truncated=np.array([False]),
        indices=np.arange(1),
        weights=np.ones(1, np.float32),
        extras={},
    )


@pytest.mark.parametrize("double", [False, True])
def test_bootstrap_value_ranges_over_the_action_set(double: bool) -> None:
    # η = 0: V(s′) is the max over the action set — 5.0 on the block, not 50.0 on empty table.
    for mode, v in (("none", 50.0), ("occupied", 5.0)):
        agent = _agent(action_mask=mode, eta=0.0, double=double, gamma=0.5)
        agent.target = _Fixed()
        agent.online = _Fixed()
        y, _ = agent.compute_targets(_batch(_scene()))
        assert float(y[0]) == pytest.approx(1.0 + 0.5 * v)


def test_soft_bootstrap_gives_masked_pixels_no_weight() -> None:
    # η > 0, double: π(s′) from the online maps; with the mask, only valid pixels carry probability.
    agent = _agent(action_mask="occupied", eta=1.0, double=True, gamma=0.5)
    agent.target = _Fixed()
    agent.online = _Fixed()
    y, info = agent.compute_targets(_batch(_scene()))
    valid = agent.valid_actions(_scene())
    q = _planted_q()[:, :, None]  # [2, R, 1, H, W] → flatten over valid pixels of every rotation
    values = np.concatenate([q[p, :, 0][:, valid[p]].ravel() for p in (PUSH, GRASP)]).astype(np.float64)
    soft = np.log(np.exp(values).sum())  # η = 1: V = η·logsumexp(Q/η) when online = target
    assert float(y[0]) == pytest.approx(1.0 + 0.5 * soft, rel=1e-5)
    assert np.isfinite(info["next_entropy"]) and info["next_entropy"] < np.log(values.size) + 1e-9


def test_config_checks_the_action_set() -> None:
    with pytest.raises(ValueError, match="action_mask"):
        MEDQNConfig(network=NET, action_mask="pixels")
    with pytest.raises(ValueError, match="push_mask_radius"):
        MEDQNConfig(network=NET, push_mask_radius=-0.01)
    config = MEDQNConfig(network=NET, action_mask="occupied")
    assert MEDQNConfig.from_dict(config.to_dict()) == config
    old = config.to_dict()
    del old["action_mask"], old["push_mask_radius"]  # a checkpoint written before the field existed
    assert MEDQNConfig.from_dict(old).action_mask == "none"


def test_vpg_variants_keep_every_pixel_and_medqn_variants_keep_the_presets() -> None:
    # The fast preset's action set (docs/results/history/benchmarks-sim1.md, *Learning that holds*); the other
    # presets': every pixel.
    masked = make_config("fast", "medqn")
    assert masked.agent.action_mask == "occupied"
    assert make_config("cpu", "medqn").agent.action_mask == "none"
    assert make_config("fast", "medqn", overrides=["agent.action_mask=none"]).agent.action_mask == "none"
    assert with_agent_variant(masked, "medqn-noattention").agent.action_mask == "occupied"
    assert with_agent_variant(masked, "vpg").agent.action_mask == "none"
    assert with_agent_variant(masked, "grasp-only").agent.action_mask == "none"


def test_a_trained_agent_evaluates_under_another_action_set() -> None:
    policy = load_policy("default", action_mask="occupied")
    assert policy.agent.config.action_mask == "occupied"
    assert dataclasses.replace(policy.agent.config, action_mask="none") != policy.agent.config
    with pytest.raises(ValueError, match="action_mask"):
        load_policy("default", action_mask="pixels")
