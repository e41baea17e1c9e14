"""The VPG baselines as variants of the one agent: configs, no target network, SGD, VPG's primitive
exploration, the grasping-only mask, bootstrap-on-change, and that every variant trains and resumes."""

from __future__ import annotations

import copy
import dataclasses
import io
import json
import math

import numpy as np
import pytest
import torch
from scipy import stats

from pushgrasp.agents.exploration import ExponentialSchedule
from pushgrasp.agents.medqn import (
    MEDQN_VARIANTS,
    MEDQNAgent,
    MEDQNConfig,
    MEDQNVariant,
    medqn_config,
    single_transition,
    soft_value,
)
from pushgrasp.agents.policy import GRASP, PUSH, Action
from pushgrasp.models import QNetworkConfig
from pushgrasp.replay.prioritized import ReplaySample
from pushgrasp.replay.storage import DEPTH_UNIT_M

H = W = 16
R = 4
NET = QNetworkConfig(
    trunk="fast", rotations=R, trunk_kwargs={"widths": (8, 16, 16, 16)}, head_hidden=8, value_hidden=8
)
VPG_FAMILY = ("vpg", "vpg-depth", "dual-view", "grasp-only")
MEDQN_FAMILY = ("medqn", "medqn-auto", "medqn-noattention", "medqn-noadvantage", "dqn")


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _obs(rng: np.random.Generator, b: int) -> tuple[np.ndarray, np.ndarray]:
    color = np.full((b, H, W, 3), 40, dtype=np.uint8)
    depth = np.zeros((b, H, W), dtype=np.float32)
    for i in range(b):
        r, c = rng.integers(1, H - 6, 2)
        color[i, r : r + 5, c : c + 4] = rng.integers(0, 256, 3, dtype=np.uint8)
        depth[i, r : r + 5, c : c + 4] = rng.uniform(0.02, 0.06)
    return color, np.round(depth / DEPTH_UNIT_M).astype(np.float32) * np.float32(DEPTH_UNIT_M)


def _batch(
    rng: np.random.Generator,
    actions: list[list[int]],
    rewards: list[float] | None = None,
    terminated: list[bool] | None = None,
    changed: list[bool] | None = None,
    grasped: list[bool] | None = None,
    weights: list[float] | None = None,
) -> ReplaySample:
    b = len(actions)
    color, depth = _obs(rng, b)
    next_color, next_depth = _obs(rng, b)
    return ReplaySample(
        obs_color=color,
        obs_depth=depth,
        actions=np.asarray(actions, dtype=np.int64),
        rewards=np.asarray(rewards if rewards is not None else [0.5] * b, dtype=np.float32),
        next_obs_color=next_color,
        next_obs_depth=next_depth,
        terminated=np.asarray(terminated if terminated is not None else [False] * b),
        truncated=np.zeros(b, dtype=bool),
        indices=np.arange(b),
        weights=np.asarray(weights if weights is not None else [1.0] * b, dtype=np.float32),
        extras={
            "scene_changed": np.asarray(changed if changed is not None else [True] * b),
            "grasp_success": np.asarray(grasped if grasped is not None else [False] * b),
            "push_changed_scene": np.zeros(b, dtype=bool),
        },
    )


def _agent(name: str = "vpg", seed: int = 0, **kw) -> MEDQNAgent:
    return MEDQNAgent(medqn_config(name, network=kw.pop("network", NET), **kw), (H, W), seed=seed)


def _fixed_q(agent: MEDQNAgent, q: np.ndarray) -> None:
    """Make ``act`` see the hand-made map ``q`` (``[2, R, H, W]``)."""
    agent.online.q_maps = lambda color, depth, max_batch=None: q.copy()  # type: ignore[method-assign]


def _hand_made_q() -> np.ndarray:
    """Push's best (2.0) beats grasp's best (1.0); both sit at known, different places."""
    q = np.random.default_rng(0).uniform(-0.5, 0.5, (2, R, H, W)).astype(np.float32)
    q[PUSH, 1, 3, 7] = 2.0
    q[GRASP, 2, 10, 4] = 1.0
    return q


PUSH_BEST = (PUSH, 1, 3, 7)
GRASP_BEST = (GRASP, 2, 10, 4)


def _key(a: Action) -> tuple[int, int, int, int]:
    return (a.primitive, a.rotation, a.row, a.col)


# ------------------------------------------------------------------------------------------------ configs


def test_vpg_config_has_vpg_values() -> None:
    c = medqn_config("vpg", network=NET)
    n = c.network
    assert (n.trunk, n.rotations, n.trunk_kwargs) == ("fast", R, NET.trunk_kwargs)  # the preset's trunk
    assert (n.inputs, n.separate_trunks, n.attention, n.dueling) == ("rgbd", True, False, False)
    assert (n.dropout, n.interpolation) == (0.0, "nearest")
    assert (c.eta, c.double, c.auto_eta, c.gamma, c.target_network) == (0.0, False, False, 0.5, False)
    assert (c.optimizer, c.lr, c.momentum, c.weight_decay, c.grad_clip) == ("sgd", 1e-4, 0.9, 2e-5, None)
    assert (c.batch_size, c.importance_weights, c.bootstrap_on_change) == (1, False, True)
    assert (c.epsilon_schedule, c.epsilon_start, c.epsilon_end, c.epsilon_decay_factor) == (
        "exponential",
        0.5,
        0.1,
        0.9998,
    )
    assert (c.epsilon_action, c.primitives, c.grasp_opposite_rotation) == ("primitive", (PUSH, GRASP), True)
    assert not c.uses_soft_target
    v = MEDQN_VARIANTS["vpg"]
    assert (v.reward, v.train_on_current, v.replay_mode) == ("vpg", True, "rank")
    dense = medqn_config("vpg", network=dataclasses.replace(NET, trunk="densenet121", zoom=2))
    assert (dense.network.trunk, dense.network.zoom) == ("densenet121", 2)  # trunk stays configurable


def test_vpg_depth_and_grasp_only_configs() -> None:
    vpg = medqn_config("vpg", network=NET)
    depth = medqn_config("vpg-depth", network=NET)
    assert depth.network.inputs == "depth"
    assert dataclasses.replace(depth, network=dataclasses.replace(depth.network, inputs="rgbd")) == vpg
    assert MEDQN_VARIANTS["vpg-depth"].reward == "vpg" and MEDQN_VARIANTS["vpg-depth"].replay_mode == "rank"
    g = medqn_config("grasp-only", network=NET)
    assert (g.primitives, g.gamma, g.eta, g.target_network, g.optimizer, g.batch_size) == (
        (GRASP,),
        0.0,
        0.0,
        False,
        "sgd",
        1,
    )
    assert g.epsilon().value(0) == 0.0 and g.epsilon().value(10_000) == 0.0  # greedy, as --grasp_only
    assert not g.network.separate_trunks and g.network.inputs == "rgbd"
    gv = MEDQN_VARIANTS["grasp-only"]
    assert (gv.reward, gv.train_on_current, gv.replay_mode) == ("vpg", True, "rank")


@pytest.mark.parametrize("name", MEDQN_FAMILY)
def test_medqn_family_unchanged(name: str) -> None:
    # What medqn_config built before the VPG variants: the network with the variant's attention/dueling,
    # the variant's η / double / auto_eta, MEDQNConfig defaults for everything else.
    v = MEDQN_VARIANTS[name]
    old = MEDQNConfig(
        network=dataclasses.replace(NET, attention=v.attention, dueling=v.dueling),
        eta=v.eta,
        double=v.double,
        auto_eta=v.auto_eta,
    )
    assert medqn_config(name, network=NET) == old
    assert medqn_config(name, network=NET, lr=3e-4, gamma=0.9) == dataclasses.replace(old, lr=3e-4, gamma=0.9)
    assert (v.reward, v.train_on_current, v.replay_mode) == ("paper", False, "proportional")


def test_every_variant_field_has_a_home() -> None:
    agent = {f.name for f in dataclasses.fields(MEDQNConfig)} - {"network"}
    network = {f.name for f in dataclasses.fields(QNetworkConfig)}
    loop = {"description", "reward", "train_on_current", "replay_mode", "heightmap_source"}
    for f in dataclasses.fields(MEDQNVariant):
        homes = [f.name in agent, f.name in network, f.name in loop]
        assert sum(homes) == 1, f.name


@pytest.mark.parametrize("old", sorted(MEDQN_VARIANTS))
def test_switching_variant_drops_the_old_variants_values(old: str) -> None:
    # training.config.with_agent_variant keeps every agent field except MEDQNVariant's names; whatever
    # variant a config came from, the new variant's config must come out the same.
    source = medqn_config(old, network=NET, epsilon_decay_steps=777)
    fixed = {f.name for f in dataclasses.fields(MEDQNVariant)}
    kept = {f.name: getattr(source, f.name) for f in dataclasses.fields(MEDQNConfig)}
    for key in [*fixed, "network"]:
        kept.pop(key, None)
    for new in MEDQN_VARIANTS:
        got = medqn_config(new, network=source.network, **kept)
        assert got == medqn_config(new, network=NET, epsilon_decay_steps=777), (old, new)


def test_medqn_config_works_for_every_name() -> None:
    for name in MEDQN_VARIANTS:
        cfg = medqn_config(name)
        assert cfg == MEDQNConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert set(MEDQN_VARIANTS) >= {*MEDQN_FAMILY, *VPG_FAMILY}


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("optimizer", "rmsprop"),
        ("momentum", 1.0),
        ("momentum", -0.1),
        ("primitives", ()),
        ("primitives", (2,)),
        ("primitives", (1, 1)),
        ("primitives", 1),
        ("epsilon_action", "bogus"),
        ("target_network", 0),
        ("importance_weights", "yes"),
        ("bootstrap_on_change", None),
    ],
)
def test_bad_new_fields_raise(field: str, value) -> None:
    with pytest.raises(ValueError, match=field):
        MEDQNConfig(network=NET, **{field: value})


def test_a_variant_with_an_unknown_heightmap_source_is_refused() -> None:
    with pytest.raises(ValueError, match=r"heightmap_source must be None or one of .*'bogus'"):
        MEDQNVariant(True, True, 0.1, heightmap_source="bogus")


def test_primitives_normalised_and_round_trip() -> None:
    assert MEDQNConfig(network=NET, primitives=[1, 0]).primitives == (0, 1)
    cfg = MEDQNConfig(network=NET, primitives=(GRASP,), optimizer="sgd", target_network=False)
    assert MEDQNConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ValueError, match="replay_mode"):
        MEDQNVariant(True, True, 0.01, replay_mode="uniform")


# --------------------------------------------------------------------------------------- no target network


def test_no_target_network_bootstraps_from_online_eval_mode() -> None:
    # BatchNorm, where train and eval mode differ (the default GroupNorm computes the same in both).
    agent = _agent("vpg", gamma=0.7, network=dataclasses.replace(NET, norm="batch"))
    assert agent.target is None
    rng = np.random.default_rng(1)
    for _ in range(2):  # move the weights and BN running statistics away from their initial values
        agent.train_step(_batch(rng, [[PUSH, 1, 3, 7]], rewards=[0.5]))
    batch = _batch(rng, [[GRASP, 1, 2, 2], [PUSH, 3, 4, 4]], rewards=[1.0, 0.0])
    agent.online.eval()
    with torch.no_grad():
        q_eval = agent.online(batch.next_obs_color, batch.next_obs_depth)
        # a copy: a train-mode forward updates the BN running statistics
        q_train = copy.deepcopy(agent.online).train()(batch.next_obs_color, batch.next_obs_depth)
    rewards = torch.tensor([1.0, 0.0], dtype=torch.float64)
    expected = rewards + 0.7 * q_eval.reshape(2, -1).max(dim=1).values.double()
    wrong = rewards + 0.7 * q_train.reshape(2, -1).max(dim=1).values.double()
    assert not torch.allclose(expected, wrong)  # train-mode BN would give other targets
    agent.online.train()
    y, _ = agent.compute_targets(batch)
    torch.testing.assert_close(y, expected.float())
    assert agent.online.training  # mode restored
    state = agent.state_dict()
    assert state["target"] is None
    assert not any(k.startswith("target") for k in state["online"])
    agent.sync_target()  # a no-op, not an error
    assert agent.target is None


def test_target_network_mismatch_on_load() -> None:
    with pytest.raises(ValueError, match="target_network"):
        _agent("medqn").load_state_dict(_agent("vpg").state_dict())
    with pytest.raises(ValueError, match="target_network"):
        _agent("vpg").load_state_dict(_agent("medqn").state_dict())
    adam = _agent("vpg", optimizer="adam").state_dict()
    with pytest.raises(ValueError, match="optimizer"):
        _agent("vpg").load_state_dict(adam)


def test_sgd_optimizer() -> None:
    agent = _agent("vpg")
    opt = agent.optimizer
    assert isinstance(opt, torch.optim.SGD)
    group = opt.param_groups[0]
    assert (group["lr"], group["momentum"], group["weight_decay"], group["nesterov"]) == (
        1e-4,
        0.9,
        2e-5,
        False,
    )
    agent.train_step(_batch(np.random.default_rng(2), [[GRASP, 0, 5, 5]]))
    assert any("momentum_buffer" in s for s in opt.state_dict()["state"].values())
    assert isinstance(_agent("medqn").optimizer, torch.optim.Adam)
    assert _agent("vpg", momentum=0.5).optimizer.param_groups[0]["momentum"] == 0.5


def test_importance_weights_ignored_when_off() -> None:
    rng = np.random.default_rng(3)
    base = _batch(rng, [[PUSH, 1, 3, 7]], rewards=[1.0])
    light = dataclasses.replace(base, weights=np.array([0.25], np.float32))
    for on in (True, False):
        agent = _agent("vpg", importance_weights=on)
        start = agent.state_dict()
        loss_full = agent.train_step(base)[1]["loss"]
        agent.load_state_dict(start)
        loss_light = agent.train_step(light)[1]["loss"]
        assert loss_light == pytest.approx(loss_full * (0.25 if on else 1.0), rel=1e-5)


# ---------------------------------------------------------------------------------------- bootstrap cut


def test_bootstrap_on_change() -> None:
    agent = _agent("vpg")
    rng = np.random.default_rng(4)
    batch = _batch(
        rng,
        [[PUSH, 0, 1, 1], [PUSH, 0, 1, 1], [GRASP, 0, 1, 1], [GRASP, 0, 1, 1]],
        rewards=[0.5, 0.0, 1.0, 0.0],
        changed=[True, False, False, False],
        grasped=[False, False, True, False],
    )
    y, _ = agent.compute_targets(batch)
    assert y[1] == 0.0 and y[3] == 0.0  # nothing changed: no future value
    assert y[0] != 0.5 and y[2] != 1.0  # a change (or a grasp success) bootstraps
    off, _ = _agent("vpg", bootstrap_on_change=False).compute_targets(batch)
    assert off[1] != 0.0 and off[3] != 0.0
    with pytest.raises(ValueError, match="scene_changed"):
        agent.compute_targets(dataclasses.replace(batch, extras={}))


# ------------------------------------------------------------------------------------------- exploration


def test_vpg_epsilon_schedule() -> None:
    agent = _agent("vpg")
    assert agent.epsilon_schedule == ExponentialSchedule(start=0.5, end=0.1, factor=0.9998)
    for t in (0, 1, 1000, 8046, 8047, 50_000):
        assert agent.epsilon(t) == pytest.approx(max(0.5 * 0.9998**t, 0.1), rel=1e-12)


def test_epsilon_primitive_picks_best_pixel_of_a_random_primitive() -> None:
    agent = _agent("vpg", epsilon_schedule="linear", epsilon_start=1.0, epsilon_end=1.0)
    _fixed_q(agent, _hand_made_q())
    rng = np.random.default_rng(5)
    obs = {"color": np.zeros((H, W, 3), np.uint8), "depth": np.zeros((H, W), np.float32)}
    keys = []
    for _ in range(400):
        action, info = agent.act(obs, rng, step=0)
        assert info["explored"] == 1.0
        keys.append(_key(action))
    assert set(keys) == {PUSH_BEST, GRASP_BEST}  # only ever a primitive's best pixel and rotation
    assert stats.binomtest(keys.count(GRASP_BEST), 400, 0.5).pvalue > 1e-3
    greedy, info = agent.act(obs, rng, step=0, greedy=True)
    assert _key(greedy) == PUSH_BEST and info["is_argmax"] == 1.0


@pytest.mark.parametrize("step", [0, 20_000])
def test_exploration_probability_follows_schedule(step: int) -> None:
    agent = _agent("vpg")
    _fixed_q(agent, _hand_made_q())
    rng = np.random.default_rng(6)
    obs = {"color": np.zeros((H, W, 3), np.uint8), "depth": np.zeros((H, W), np.float32)}
    n = 600
    results = [agent.act(obs, rng, step=step) for _ in range(n)]
    eps = max(0.5 * 0.9998**step, 0.1)
    explored = sum(int(info["explored"]) for _, info in results)
    assert all(info["epsilon"] == pytest.approx(eps) for _, info in results)
    assert stats.binomtest(explored, n, eps).pvalue > 1e-3
    # Exploiting is the argmax over both maps; exploring picks the grasp half the time.
    grasps = sum(_key(a) == GRASP_BEST for a, _ in results)
    assert stats.binomtest(grasps, n, eps / 2).pvalue > 1e-3
    assert all(_key(a) == PUSH_BEST for a, info in results if info["explored"] == 0.0)


# ---------------------------------------------------------------------------------------- grasping only


@pytest.mark.parametrize(
    "kw",
    [
        {},  # the variant: greedy
        {"epsilon_schedule": "linear", "epsilon_start": 1.0, "epsilon_end": 1.0},  # ε-primitive
        {"epsilon_schedule": "linear", "epsilon_start": 1.0, "epsilon_end": 1.0, "epsilon_action": "uniform"},
        {"eta": 1.0},  # Boltzmann
        {
            "eta": 1.0,
            "epsilon_schedule": "linear",
            "epsilon_start": 1.0,
            "epsilon_end": 1.0,
            "epsilon_action": "boltzmann",
        },
    ],
)
def test_grasp_only_never_pushes(kw: dict) -> None:
    agent = _agent("grasp-only", **kw)
    _fixed_q(agent, _hand_made_q())  # the push map's max is the map's max
    rng = np.random.default_rng(7)
    obs = {"color": np.zeros((H, W, 3), np.uint8), "depth": np.zeros((H, W), np.float32)}
    results = [agent.act(obs, rng, step=0) for _ in range(150)]
    results.append(agent.act(obs, rng, step=0, greedy=True))
    assert all(a.primitive == GRASP for a, _ in results)
    assert _key(results[-1][0]) == GRASP_BEST and results[-1][1]["max_q"] == pytest.approx(1.0)
    if not kw:
        assert all(_key(a) == GRASP_BEST and info["explored"] == 0.0 for a, info in results)
    if kw.get("epsilon_action") == "uniform":
        assert len({a.rotation for a, _ in results}) == R  # really random, yet only grasps
    if "eta" in kw:
        assert len({_key(a) for a, _ in results}) > 10  # really sampled, yet only grasps
        # the policy's entropy is over the grasp map only: at most log(R·H·W)
        assert 0 < results[0][1]["policy_entropy"] <= math.log(R * H * W) + 1e-9


@pytest.mark.parametrize(("eta", "target_network"), [(0.0, False), (0.0, True), (0.3, True), (0.3, False)])
def test_grasp_only_targets_ignore_push_values(eta: float, target_network: bool) -> None:
    agent = _agent("grasp-only", gamma=0.6, eta=eta, target_network=target_network, double=target_network)
    with torch.no_grad():  # push Q-values far above any grasp value, in the network the target reads
        for net in (agent.online, agent.target):
            if net is not None:
                net.push_head.conv1.bias.add_(100.0)
    batch = _batch(np.random.default_rng(8), [[GRASP, 1, 2, 2], [GRASP, 0, 9, 9]], rewards=[1.0, 0.0])
    evaluator = agent.target if agent.target is not None else agent.online
    agent.online.eval()
    with torch.no_grad():
        q_tg = evaluator(batch.next_obs_color, batch.next_obs_depth)
        q_on = agent.online(batch.next_obs_color, batch.next_obs_depth)
    agent.online.train()
    double = target_network
    v = soft_value(q_on[:, [GRASP]] if double else None, q_tg[:, [GRASP]], eta, double)
    y, _ = agent.compute_targets(batch)
    torch.testing.assert_close(y, (torch.tensor([1.0, 0.0], dtype=torch.float64) + 0.6 * v).float())
    assert (y < 50).all()  # the push values (≈ +100) never entered
    both = _agent("grasp-only", gamma=0.6, eta=eta, target_network=target_network, primitives=(0, 1))
    both.load_state_dict(agent.state_dict())
    assert (both.compute_targets(batch)[0] > 50).all()  # ... and would have without the mask


def test_grasp_only_rejects_push_transitions() -> None:
    agent = _agent("grasp-only")
    with pytest.raises(ValueError, match="primitive"):
        agent.train_step(_batch(np.random.default_rng(9), [[GRASP, 0, 1, 1], [PUSH, 0, 1, 1]]))


# ------------------------------------------------------------------------------------ every variant runs


@pytest.mark.parametrize("name", sorted(MEDQN_VARIANTS))
def test_every_variant_trains_and_round_trips(name: str) -> None:
    torch.use_deterministic_algorithms(True)
    try:
        grasp_only = MEDQN_VARIANTS[name].primitives == (GRASP,)
        rng = np.random.default_rng(10)

        def batch() -> ReplaySample:
            b = 2
            acts = [
                [
                    GRASP if grasp_only else int(rng.integers(2)),
                    int(rng.integers(R)),
                    *rng.integers(H, size=2),
                ]
                for _ in range(b)
            ]
            return _batch(rng, acts, rewards=list(rng.choice([0.0, 0.5, 1.0], b)), changed=[True, False])

        batches = [batch() for _ in range(5)]
        agent = _agent(name, seed=1, target_sync_every=2)
        color, depth = _obs(rng, 1)
        obs = {"color": color[0], "depth": depth[0]}
        action, info = agent.act(obs, np.random.default_rng(0), step=3)
        assert 0 <= action.primitive < 2 and math.isfinite(info["max_q"])
        for bt in batches[:3]:
            td, metrics = agent.train_step(bt)
            assert td.shape == (2,) and np.isfinite(td).all() and math.isfinite(metrics["loss"])
        buffer = io.BytesIO()
        torch.save(agent.state_dict(), buffer)
        buffer.seek(0)
        resumed = _agent(name, seed=9, target_sync_every=2)
        resumed.load_state_dict(torch.load(buffer))
        for bt in batches[3:]:
            a, b = agent.train_step(bt)[0], resumed.train_step(bt)[0]
            np.testing.assert_array_equal(a, b)
        sa, sb = agent.online.state_dict(), resumed.online.state_dict()
        assert all(torch.equal(sa[k], sb[k]) for k in sa)
        assert (agent.target is None) == (not MEDQN_VARIANTS[name].target_network)
    finally:
        torch.use_deterministic_algorithms(False)


def test_single_transition_trains_the_current_step() -> None:
    agent = _agent("vpg")
    rng = np.random.default_rng(11)
    color, depth = _obs(rng, 2)
    obs = {"color": color[0], "depth": depth[0]}
    nxt = {"color": color[1], "depth": depth[1]}
    batch = single_transition(
        obs, Action(GRASP, 1, 4, 5), 1.0, nxt, False, extras={"scene_changed": True}, index=17
    )
    assert len(batch) == 1 and batch.indices.tolist() == [17] and batch.weights.tolist() == [1.0]
    assert batch.actions.tolist() == [[GRASP, 1, 4, 5]] and batch.extras["scene_changed"].tolist() == [True]
    td, metrics = agent.train_step(batch)
    assert td.shape == (1,) and metrics["num_updates"] == 1.0
    with pytest.raises(ValueError, match="action"):
        single_transition(obs, [1, 2], 0.0, nxt, False)
