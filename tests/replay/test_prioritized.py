"""PrioritizedReplay: Eq. 5–6 on hand-worked cases, sampling statistics, wrap-around, checkpoints."""

import numpy as np
import pytest
from scipy import stats

from pushgrasp.replay import PrioritizedReplay, PriorityConfig, StorageSpec

H, W = 4, 3


def obs(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Observation number ``k`` (k < 2**16), recoverable from colour and depth."""
    color = np.zeros((H, W, 3), np.uint8)
    color[..., 0], color[..., 1] = k % 256, (k // 256) % 256
    depth = np.full((H, W), 1e-4 * (k % 1000), np.float32)
    return color, depth


def obs_number(color: np.ndarray) -> np.ndarray:
    """Inverse of ``obs`` for raw (B, H, W, 3) uint8 colour."""
    return color[:, 0, 0, 0].astype(int) + 256 * color[:, 0, 0, 1].astype(int)


def make(tmp_path, capacity=8, name="r", obs_capacity=None, **config):
    spec = StorageSpec(capacity=capacity, height=H, width=W, obs_capacity=obs_capacity)
    return PrioritizedReplay(tmp_path / name, spec, PriorityConfig(**config))


def add_chain(replay: PrioritizedReplay, n: int, start: int = 0) -> list[int]:
    """One open episode of ``n`` steps through the (s, a, r, s′) API; obs numbers start..start+n."""
    return [
        replay.add(*obs(start + t), (0, 0, 0, 0), float(start + t), *obs(start + t + 1), False, False)
        for t in range(n)
    ]


# -- Eq. 5 and Eq. 6 by hand --------------------------------------------------------------------
def test_proportional_probabilities_and_weights_by_hand(tmp_path):
    replay = make(tmp_path, capacity=3, alpha=0.5, eps=1.0, beta0=0.5, beta_steps=2)
    indices = add_chain(replay, 3)
    assert indices == [0, 1, 2]
    replay.update_priorities(np.array([0, 1, 2]), np.array([3.0, 0.0, -8.0]))
    # p = |δ| + ε = 4, 1, 9; p^α = 2, 1, 3; Σ = 6; P = 1/3, 1/6, 1/2.
    np.testing.assert_allclose(replay.probabilities(np.arange(3)), [1 / 3, 1 / 6, 1 / 2], rtol=1e-12)
    # N·P = 1, 1/2, 3/2; w = (N·P)^−β / max w, the max at P = 1/6: w_i = (P_min / P_i)^β.
    expected = {
        0.5: [0.5**0.5, 1.0, (1 / 3) ** 0.5],  # 0.7071, 1, 0.5774
        0.75: [0.5**0.75, 1.0, (1 / 3) ** 0.75],
        1.0: [0.5, 1.0, 1 / 3],
    }
    rng = np.random.default_rng(0)
    for beta in (0.5, 0.75, 1.0, 1.0):  # β0 = 0.5 rises to 1 over 2 sample calls, then stays
        assert replay.beta == pytest.approx(beta)
        batch = replay.sample(64, rng)
        np.testing.assert_allclose(batch.weights, np.take(expected[beta], batch.indices), rtol=1e-6)
    # The max is over the batch, not the buffer: a lone draw always weighs 1, and a pair of indices 0
    # and 2 weighs relative to index 0 (P = 1/3): w = 1 and (1/3 / 1/2) = 2/3 at β = 1.
    for _ in range(20):
        batch = replay.sample(1, rng)
        np.testing.assert_allclose(batch.weights, [1.0])
    replay.update_priorities(np.array([1]), np.array([100.0]))  # index 1 now dominates every batch
    replay.update_priorities(np.array([1]), np.array([0.0]))
    assert replay.max_priority == 9.0
    # New transitions get the largest priority stored now, which falls when that one is lowered.
    replay.update_priorities(np.array([2]), np.array([2.0]))
    assert replay.max_priority == 4.0  # |δ| + ε of index 0


def test_batch_weights_never_exceed_one_and_one_is_one(tmp_path):
    replay = make(tmp_path, capacity=50, alpha=1.0, eps=1e-6, beta0=1.0)
    add_chain(replay, 50)
    rng = np.random.default_rng(3)
    replay.update_priorities(np.arange(50), rng.random(50) * 10)
    replay.update_priorities(np.array([7]), np.array([0.0]))  # one tiny priority must not shrink others
    for _ in range(20):
        w = replay.sample(4, rng).weights
        assert w.max() == pytest.approx(1.0) and (w > 0.0).all() and (w <= 1.0).all()


def test_rank_probabilities_and_weights_by_hand(tmp_path):
    replay = make(tmp_path, capacity=3, mode="rank", alpha=1.0, beta0=1.0)
    add_chain(replay, 3)
    replay.update_priorities(np.array([0, 1, 2]), np.array([0.5, -2.0, 1.0]))
    # |δ| ranks: index 1 → 1, index 2 → 2, index 0 → 3; p = 1/3, 1, 1/2; Σ = 11/6; P = 2/11, 6/11, 3/11.
    np.testing.assert_allclose(replay.probabilities(np.arange(3)), [2 / 11, 6 / 11, 3 / 11], rtol=1e-12)
    batch = replay.sample(64, np.random.default_rng(1))
    # β = 1: w_i = P_min / P_i = 1, 1/3, 2/3.
    np.testing.assert_allclose(batch.weights, np.take([1.0, 1 / 3, 2 / 3], batch.indices), rtol=1e-6)


def test_beta_anneals_linearly(tmp_path):
    replay = make(tmp_path, beta0=0.2, beta_steps=4)
    add_chain(replay, 2)
    rng = np.random.default_rng(0)
    seen = []
    for _ in range(6):
        seen.append(replay.beta)
        replay.sample(2, rng)
    np.testing.assert_allclose(seen, [0.2, 0.4, 0.6, 0.8, 1.0, 1.0])
    assert make(tmp_path, name="b", beta0=0.3, beta_steps=0).beta == 1.0


# -- priorities of new samples, bad errors ------------------------------------------------------
@pytest.mark.parametrize("mode", ["proportional", "rank"])
def test_new_transitions_get_max_priority(tmp_path, mode):
    replay = make(tmp_path, mode=mode, alpha=1.0, eps=0.5)
    add_chain(replay, 3)
    replay.update_priorities(np.array([0, 1, 2]), np.array([0.1, 4.0, 0.2]))
    [new] = add_chain(replay, 1, start=3)
    probs = replay.probabilities(np.arange(4))
    if mode == "proportional":
        assert replay.max_priority == 4.5
        np.testing.assert_allclose(probs[new], probs[1])  # same p = 4 + ε
        np.testing.assert_allclose(probs * (0.6 + 4.5 + 0.7 + 4.5), [0.6, 4.5, 0.7, 4.5])
    else:
        # |δ| = 4 for both: they share rank 1; then index 2 (rank 3) and index 0 (rank 4).
        np.testing.assert_allclose(probs * (1 + 1 + 1 / 3 + 1 / 4), [1 / 4, 1, 1 / 3, 1])


@pytest.mark.parametrize("mode", ["proportional", "rank"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_bad_td_errors_raise_and_change_nothing(tmp_path, mode, bad):
    replay = make(tmp_path, mode=mode)
    add_chain(replay, 4)
    replay.update_priorities(np.array([0, 1, 2, 3]), np.array([1.0, 2.0, 3.0, 4.0]))
    before = replay.probabilities(np.arange(8)), replay.max_priority
    with pytest.raises(ValueError, match="finite"):
        replay.update_priorities(np.array([0, 1, 2]), np.array([10.0, bad, 0.5]))
    with pytest.raises(ValueError, match=r"\[0, 8\)"):
        replay.update_priorities(np.array([0, 8]), np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="match"):
        replay.update_priorities(np.array([0, 1]), np.array([1.0]))
    np.testing.assert_array_equal(replay.probabilities(np.arange(8)), before[0])
    assert replay.max_priority == before[1]


def test_priority_overflow_raises(tmp_path):
    replay = make(tmp_path, alpha=3.0)
    add_chain(replay, 2)
    with pytest.raises(ValueError, match="overflow"):
        replay.update_priorities(np.array([0]), np.array([1e200]))


def test_config_validation():
    for kwargs in (
        {"mode": "uniform"},
        {"alpha": -0.1},
        {"beta0": 1.5},
        {"beta_steps": -1},
        {"eps": 0.0},
        {"initial_priority": 0.0},
    ):
        with pytest.raises(ValueError):
            PriorityConfig(**kwargs)


# -- sampling statistics ------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["proportional", "rank"])
def test_sampling_frequencies_match_priorities(tmp_path, mode):
    rng = np.random.default_rng(7)
    capacity = 40
    replay = make(tmp_path, capacity=capacity, mode=mode, alpha=0.7)
    add_chain(replay, 30)  # 10 empty slots must never be drawn
    td = rng.exponential(size=30)
    replay.update_priorities(np.arange(30), td)
    draws = np.concatenate([replay.sample(32, rng, raw=True).indices for _ in range(600)])
    counts = np.bincount(draws, minlength=capacity)
    assert counts[30:].sum() == 0
    expected = replay.probabilities(np.arange(30))
    if mode == "proportional":
        np.testing.assert_allclose(expected, (td + 1e-6) ** 0.7 / ((td + 1e-6) ** 0.7).sum(), rtol=1e-12)
    else:
        ranks = np.empty(30)
        ranks[np.argsort(-td)] = np.arange(1, 31)
        np.testing.assert_allclose(expected, ranks**-0.7 / (ranks**-0.7).sum(), rtol=1e-12)
    assert stats.chisquare(counts[:30], expected * draws.size).pvalue > 0.001


def test_rank_mode_orders_by_absolute_td_error(tmp_path):
    replay = make(tmp_path, capacity=6, mode="rank", alpha=1.0)
    add_chain(replay, 6)
    td = np.array([0.3, -5.0, 0.0, 2.0, -0.1, 1.0])
    replay.update_priorities(np.arange(6), td)
    probs = replay.probabilities(np.arange(6))
    order = np.argsort(-np.abs(td))
    assert (np.diff(probs[order]) < 0).all()
    np.testing.assert_allclose(probs[order] * np.sum(1 / np.arange(1, 7)), 1 / np.arange(1, 7))


# -- wrap-around and invalid next observations --------------------------------------------------
@pytest.mark.parametrize("mode", ["proportional", "rank"])
def test_capacity_wrap_replaces_transitions_and_priorities(tmp_path, mode):
    replay = make(tmp_path, capacity=8, mode=mode, alpha=1.0, obs_capacity=64)
    add_chain(replay, 8)
    replay.update_priorities(np.arange(8), np.array([9.0, 0, 0, 0, 0, 0, 0, 0]))  # old index 0 is hot
    rng = np.random.default_rng(3)
    assert set(replay.sample(64, rng, raw=True).indices) <= set(range(8))
    indices = add_chain(replay, 12, start=8)
    assert indices == [i % 8 for i in range(8, 20)] and len(replay) == 8 and replay.num_added == 20
    batch = replay.sample(256, rng, raw=True)
    # Only the newest 8 transitions remain (reward = step number), with matching observations.
    assert set(batch.rewards.astype(int)) == set(range(12, 20))
    np.testing.assert_array_equal(batch.rewards.astype(int) % 8, batch.indices)
    np.testing.assert_array_equal(obs_number(batch.obs_color), batch.rewards.astype(int))
    np.testing.assert_array_equal(obs_number(batch.next_obs_color), batch.rewards.astype(int) + 1)
    # All are new, so all carry the max priority: the old hot priority of index 0 is gone.
    np.testing.assert_allclose(replay.probabilities(np.arange(8)), 1 / 8)


@pytest.mark.parametrize("mode", ["proportional", "rank"])
def test_overwritten_next_observation_is_never_sampled(tmp_path, mode):
    # One-step episodes use two observation slots per transition: the ring of 13 slots wraps long
    # before the 20 transition records do, so most records lose their observations.
    replay = make(tmp_path, capacity=20, mode=mode, obs_capacity=13)
    rng = np.random.default_rng(5)
    for t in range(45):
        replay.add(*obs(2 * t), (0, 0, 0, 0), float(t), *obs(2 * t + 1), True, False)
        live = [u for u in range(t + 1) if 2 * u >= 2 * (t + 1) - 13 and u > t - 20]
        assert len(replay) == len(live)
        batch = replay.sample(16, rng, raw=True)
        rewards = batch.rewards.astype(int)
        assert set(rewards) <= set(live)
        np.testing.assert_array_equal(obs_number(batch.obs_color), 2 * rewards)
        np.testing.assert_array_equal(obs_number(batch.next_obs_color), 2 * rewards + 1)
        # Updating a sampled index after it died must not bring it back.
        replay.update_priorities(batch.indices, np.ones(16))
    dead = sorted(set(range(20)) - {u % 20 for u in live})
    replay.update_priorities(np.array(dead), np.full(len(dead), 100.0))
    assert (replay.probabilities(np.array(dead)) == 0).all() and len(replay) == len(live)


# -- the writing API -----------------------------------------------------------------------------
def test_add_stores_each_observation_once(tmp_path):
    replay = make(tmp_path, capacity=16, obs_capacity=32)
    counters = replay._storage.counters
    add_chain(replay, 4)
    assert counters.obs_written == 5  # 4 steps of one episode: 5 observations
    replay.add(*obs(4), (0, 0, 0, 0), 4.0, *obs(5), True, False)
    assert counters.obs_written == 6 and counters.open_obs == -1
    replay.add(*obs(5), (0, 0, 0, 0), 5.0, *obs(6), False, False)  # same obs, but a new episode
    assert counters.obs_written == 8
    replay.add(*obs(40), (0, 0, 0, 0), 6.0, *obs(41), False, False)  # a jump: new episode
    assert counters.obs_written == 10
    batch = replay.sample(64, np.random.default_rng(0), raw=True)
    expected_obs = {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 5, 6: 40}
    np.testing.assert_array_equal(
        obs_number(batch.obs_color), [expected_obs[r] for r in batch.rewards.astype(int)]
    )
    np.testing.assert_array_equal(obs_number(batch.next_obs_color), obs_number(batch.obs_color) + 1)


def test_start_episode_and_add_step(tmp_path):
    replay = make(tmp_path)
    with pytest.raises(ValueError, match="start_episode"):
        replay.add_step((0, 0, 0, 0), 0.0, *obs(1), False, False)
    replay.start_episode(*obs(0))
    assert replay.add_step((1, 3, 2, 1), 1.0, *obs(1), False, False, grasp_success=True) == 0
    assert replay.add_step((0, 2, 1, 0), 0.5, *obs(2), False, True, push_changed_scene=True) == 1
    with pytest.raises(ValueError, match="start_episode"):  # the truncated step closed the episode
        replay.add_step((0, 0, 0, 0), 0.0, *obs(3), False, False)
    batch = replay.sample(32, np.random.default_rng(0))
    first = batch.indices == 0
    np.testing.assert_array_equal(batch.actions[first][0], [1, 3, 2, 1])
    assert batch.extras["grasp_success"][first].all() and not batch.truncated[first].any()
    assert batch.truncated[~first].all() and batch.extras["push_changed_scene"][~first].all()
    assert batch.obs_color.dtype == np.float32 and batch.obs_color.max() <= 1.0
    np.testing.assert_allclose(batch.next_obs_depth[first][0], obs(1)[1], atol=6e-5)
    assert len(batch) == 32 and batch.weights.dtype == np.float32


def test_invalid_add_changes_nothing(tmp_path):
    replay = make(tmp_path)
    add_chain(replay, 2)
    counters = (replay._storage.counters.obs_written, replay.num_added, len(replay))
    with pytest.raises(ValueError):
        replay.add(*obs(7), (0, 99, 0, 0), 0.0, *obs(8), False, False)  # bad rotation after a new obs
    with pytest.raises(ValueError):
        replay.add(*obs(2), (0, 0, 0, 0), 0.0, *obs(3), False, False, not_a_field=1)
    assert (replay._storage.counters.obs_written, replay.num_added, len(replay)) == counters
    with pytest.raises(ValueError, match="no sampleable"):
        make(tmp_path, name="empty").sample(4, np.random.default_rng(0))
    with pytest.raises(ValueError, match="batch_size"):
        replay.sample(0, np.random.default_rng(0))


# -- checkpoints ---------------------------------------------------------------------------------
def drive(replay: PrioritizedReplay, rng: np.random.Generator, steps: int, start: int) -> list:
    """A training-loop stand-in: add, sample, update; returns everything observable."""
    out = []
    for t in range(start, start + steps):
        replay.add(*obs(t), (t % 2, t % 16, t % H, t % W), float(t), *obs(t + 1), t % 7 == 6, False)
        batch = replay.sample(4, rng, raw=True)
        replay.update_priorities(batch.indices, np.round(rng.normal(size=4), 1))  # ties in rank mode
        out.append((batch.indices.tolist(), batch.weights.tolist(), obs_number(batch.obs_color).tolist()))
    return out


@pytest.mark.parametrize("mode", ["proportional", "rank"])
@pytest.mark.parametrize("in_place", [False, True])
def test_save_load_resumes_exactly(tmp_path, mode, in_place):
    rng = np.random.default_rng(11)
    replay = make(tmp_path, capacity=12, mode=mode, obs_capacity=14, beta_steps=50)
    drive(replay, rng, 30, start=0)  # wrapped both rings
    replay.save(tmp_path / "ckpt", rng=rng)
    expected = drive(replay, rng, 15, start=30)

    restored_rng = np.random.default_rng(999)
    storage_dir = None if in_place else tmp_path / "resumed"
    restored = PrioritizedReplay.load(tmp_path / "ckpt", storage_dir, rng=restored_rng)
    assert restored.config.mode == mode and restored.capacity == 12
    assert drive(restored, restored_rng, 15, start=30) == expected
    if in_place:  # the checkpoint became live storage: it must not load again as a snapshot
        with pytest.raises(FileNotFoundError, match="complete replay checkpoint"):
            PrioritizedReplay.load(tmp_path / "ckpt", tmp_path / "again")
    else:  # the checkpoint itself stays as it was saved
        again = PrioritizedReplay.load(tmp_path / "ckpt", tmp_path / "again", rng=restored_rng)
        assert drive(again, restored_rng, 15, start=30) == expected


def test_checkpoint_errors(tmp_path):
    replay = make(tmp_path)
    add_chain(replay, 3)
    replay.save(tmp_path / "ckpt")
    with pytest.raises(FileExistsError):
        replay.save(tmp_path / "ckpt")
    with pytest.raises(FileNotFoundError, match="complete replay checkpoint"):
        PrioritizedReplay.load(tmp_path / "r")
    with pytest.raises(ValueError, match="no rng state"):
        PrioritizedReplay.load(tmp_path / "ckpt", tmp_path / "x", rng=np.random.default_rng(0))
    with pytest.raises(FileExistsError):  # never copies over live storage
        PrioritizedReplay.load(tmp_path / "ckpt", tmp_path / "r")
    assert not list((tmp_path / "ckpt").glob(".*tmp*"))  # no leftover temporary files


def test_rank_probabilities_match_reference_under_random_updates(tmp_path):
    rng = np.random.default_rng(21)
    capacity = 30
    replay = make(tmp_path, capacity=capacity, mode="rank", alpha=0.8, obs_capacity=40)
    abs_td = {}  # index → |δ| (brute force)
    for t in range(120):
        [index] = add_chain(replay, 1, start=t)
        # A new transition takes the largest |δ| stored now (1.0, the initial priority, when none is > 0).
        others = [i for i in np.flatnonzero(replay.probabilities(np.arange(capacity)) > 0) if i != index]
        stored_max = max((abs_td[i] for i in others), default=0.0)
        abs_td[index] = stored_max if stored_max > 0 else 1.0
        if t % 3 == 0:
            batch = replay.sample(5, rng, raw=True)
            td = np.round(rng.normal(size=5), 1)  # rounding makes ties common
            replay.update_priorities(batch.indices, td)
            for i, d in zip(batch.indices, td):
                abs_td[int(i)] = abs(d)
        live = np.flatnonzero(replay.probabilities(np.arange(capacity)) > 0)
        keys = np.array([abs_td[i] for i in live])
        ranks = stats.rankdata(-keys, method="min")
        expected = ranks**-0.8 / np.sum(ranks**-0.8)
        np.testing.assert_allclose(replay.probabilities(live), expected, rtol=1e-12)
        assert len(live) == len(replay)
