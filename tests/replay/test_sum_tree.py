"""SumTree against a brute-force prefix-sum reference."""

import numpy as np
import pytest
from scipy import stats

from pushgrasp.replay.sum_tree import SumTree


def reference_find(leaves: np.ndarray, value: float) -> int:
    """First index whose cumulative sum exceeds ``value`` (always a positive leaf)."""
    return int(np.searchsorted(np.cumsum(leaves), value, side="right"))


def assert_matches(tree: SumTree, leaves: np.ndarray) -> None:
    np.testing.assert_array_equal(tree.priorities(), leaves)
    assert tree.total == pytest.approx(leaves.sum(), rel=1e-12, abs=0)
    positive = leaves[leaves > 0]
    assert tree.min == (positive.min() if positive.size else np.inf)
    assert tree.num_positive == positive.size


@pytest.mark.parametrize("capacity", [1, 2, 3, 5, 7, 8, 13, 64, 100, 1000])
def test_random_operations_match_brute_force(capacity):
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity)
    leaves = np.zeros(capacity)
    for step in range(60):
        if step % 3 == 0:
            i = int(rng.integers(capacity))
            p = float(rng.integers(0, 5))  # integers: every sum is exact, so find is exact too
            tree.update(i, p)
            leaves[i] = p
        else:
            size = int(rng.integers(1, 40))
            idx = rng.integers(capacity, size=size)  # repeats included: the last value must win
            pri = rng.integers(0, 9, size=size).astype(float)
            tree.update_batch(idx, pri)
            for i, p in zip(idx, pri):
                leaves[i] = p
        assert_matches(tree, leaves)
        assert tree.total == leaves.sum()
        if leaves.sum() > 0:
            values = rng.uniform(0, leaves.sum(), size=50)
            boundaries = np.cumsum(leaves)[:-1]  # exact segment boundaries
            values = np.concatenate([values, boundaries[boundaries < leaves.sum()], [0.0]])
            expected = [reference_find(leaves, v) for v in values]
            np.testing.assert_array_equal(tree.find_batch(values), expected)
            assert tree.find(float(values[0])) == expected[0]


def test_float_priorities_find_consistent_with_prefix_sums():
    rng = np.random.default_rng(1)
    capacity = 777
    leaves = rng.exponential(size=capacity) * (rng.random(capacity) < 0.7)
    tree = SumTree(capacity)
    tree.update_batch(np.arange(capacity), leaves)
    assert_matches(tree, leaves)
    cum = np.cumsum(leaves)
    values = rng.uniform(0, tree.total, size=5000)
    # Away from boundaries the tree's and the reference's rounding cannot disagree.
    gap = np.min(np.abs(values[:, None] - cum[None, :]), axis=1)
    values = values[gap > 1e-9 * tree.total]
    found = tree.find_batch(values)
    np.testing.assert_array_equal(found, np.searchsorted(cum, values, side="right"))
    assert (leaves[found] > 0).all()


def test_set_all_equals_incremental_updates():
    rng = np.random.default_rng(2)
    for capacity in (1, 6, 37, 256):
        leaves = rng.random(capacity) * (rng.random(capacity) < 0.5)
        incremental, rebuilt = SumTree(capacity), SumTree(capacity)
        for i in rng.permutation(capacity):
            incremental.update(int(i), leaves[i])
        rebuilt.set_all(leaves)
        assert_matches(rebuilt, leaves)
        assert rebuilt.total == pytest.approx(incremental.total, rel=1e-14)
        values = rng.uniform(0, rebuilt.total, 200) if rebuilt.total > 0 else np.zeros(0)
        if values.size:
            np.testing.assert_array_equal(rebuilt.find_batch(values), incremental.find_batch(values))


def test_zero_priority_leaves_are_never_returned():
    capacity = 1000
    tree = SumTree(capacity)
    filled = 600  # leaves 600… stay 0, like an unfilled buffer
    pri = np.where(np.arange(filled) % 3 == 0, 0.0, np.linspace(0.1, 0.7, filled))
    tree.update_batch(np.arange(filled), pri)
    leaves = tree.priorities()
    total = tree.total
    cum = np.cumsum(leaves)
    last_positive = int(np.flatnonzero(leaves)[-1])
    queries = np.concatenate(
        [
            cum[cum < total],  # exact prefix-sum boundaries (as the reference rounds them)
            np.nextafter(cum[cum < total], 0),
            np.arange(33) * (total / 32),  # stratified segment boundaries, incl. total itself
            [0.0, total, np.nextafter(total, 0), total - 1e-12, total * (1 - 1e-15)],
        ]
    )
    found = tree.find_batch(queries)
    assert (leaves[found] > 0).all()
    assert tree.find(total) == last_positive
    assert tree.find(np.nextafter(total, 0)) == last_positive
    assert tree.find(0.0) == 1  # index 0 has priority 0
    # Float error beyond the total (what the clamp prevents) still lands on a positive leaf.
    overshoot = tree._descend(np.array([total * (1 + 1e-9), total * 2]))
    assert (overshoot == last_positive).all()
    rng = np.random.default_rng(3)
    for _ in range(200):
        assert (leaves[tree.sample(32, rng)] > 0).all()


def test_descent_prefers_positive_sibling_under_rounding():
    # Tiny right masses next to huge left ones: v − left rounds, the guard must keep the walk on mass.
    tree = SumTree(8)
    tree.update_batch(np.arange(4), np.array([1e16, 1.0, 1e-3, 0.0]))
    total = tree.total
    for value in (np.nextafter(total, 0), total, 1e16, 1e16 + 1.0):
        assert tree.priorities(np.array([tree.find(value)]))[0] > 0


def test_boundary_queries():
    tree = SumTree(5)
    tree.update_batch(np.arange(5), np.array([2.0, 0.0, 3.0, 1.0, 0.0]))
    assert tree.find(0.0) == 0
    assert tree.find(1.999) == 0
    assert tree.find(2.0) == 2  # skips the empty leaf 1
    assert tree.find(4.999) == 2
    assert tree.find(5.0) == 3
    assert tree.find(np.nextafter(6.0, 0)) == 3
    assert tree.find(6.0) == 3  # value = total is clamped just below it
    for bad in (-1e-12, 6.0 * (1 + 1e-12), np.nan, np.inf):
        with pytest.raises(ValueError):
            tree.find(bad)
    with pytest.raises(ValueError, match="total is 0"):
        SumTree(4).find(0.0)
    with pytest.raises(ValueError, match="total is 0"):
        SumTree(4).sample(2, np.random.default_rng(0))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, -1.0, -1e-300])
def test_bad_priorities_raise_and_leave_tree_unchanged(bad):
    tree = SumTree(10)
    tree.update_batch(np.arange(10), np.arange(10, dtype=float))
    before = (tree.priorities(), tree.total, tree.min, tree.num_positive, tree._sum.copy(), tree._min.copy())
    with pytest.raises(ValueError, match="finite and ≥ 0"):
        tree.update_batch(np.array([1, 2, 3]), np.array([5.0, bad, 7.0]))
    with pytest.raises(ValueError, match="finite and ≥ 0"):
        tree.update(4, bad)
    with pytest.raises(ValueError, match="finite and ≥ 0"):
        tree.set_all(np.full(10, bad))
    after = (tree.priorities(), tree.total, tree.min, tree.num_positive, tree._sum, tree._min)
    np.testing.assert_array_equal(before[0], after[0])
    assert before[1:4] == after[1:4]
    np.testing.assert_array_equal(before[4], after[4])
    np.testing.assert_array_equal(before[5], after[5])


def test_bad_indices_and_sizes_raise():
    tree = SumTree(4)
    with pytest.raises(ValueError, match=r"\[0, 4\)"):
        tree.update(4, 1.0)
    with pytest.raises(ValueError, match=r"\[0, 4\)"):
        tree.update_batch(np.array([0, -1]), np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="integer"):
        tree.update_batch(np.array([0.5]), np.array([1.0]))
    with pytest.raises(ValueError, match="match"):
        tree.update_batch(np.array([0, 1]), np.array([1.0]))
    for capacity in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="capacity"):
            SumTree(capacity)
    tree.update(0, 1.0)
    with pytest.raises(ValueError, match="batch_size"):
        tree.sample(0, np.random.default_rng(0))


def test_min_tracks_positive_leaves():
    tree = SumTree(6)
    assert tree.min == np.inf
    tree.update_batch(np.arange(6), np.array([5.0, 3.0, 0.0, 4.0, 9.0, 0.5]))
    assert tree.min == 0.5
    tree.update(5, 0.0)  # zeroed leaves drop out of the min
    assert tree.min == 3.0
    tree.update(1, 7.0)
    assert tree.min == 4.0


def test_stratified_sample_hits_every_segment_once():
    # Equal priorities and B = capacity: segment k is exactly leaf k.
    tree = SumTree(16)
    tree.update_batch(np.arange(16), np.ones(16))
    rng = np.random.default_rng(4)
    for _ in range(20):
        np.testing.assert_array_equal(np.sort(tree.sample(16, rng)), np.arange(16))


def test_sampling_frequencies_match_priorities():
    rng = np.random.default_rng(5)
    capacity = 50
    leaves = rng.uniform(0.05, 1.0, capacity) * (rng.random(capacity) < 0.8)
    leaves[-5:] = 0.0
    tree = SumTree(capacity)
    tree.update_batch(np.arange(capacity), leaves)
    draws = np.concatenate([tree.sample(32, rng) for _ in range(3000)])
    counts = np.bincount(draws, minlength=capacity)
    assert counts[leaves == 0].sum() == 0
    positive = leaves > 0
    expected = leaves[positive] / leaves.sum() * draws.size
    result = stats.chisquare(counts[positive], expected)
    assert result.pvalue > 0.001
    # And the test can fail: uniform expectations are rejected.
    uniform = np.full(positive.sum(), draws.size / positive.sum())
    assert stats.chisquare(counts[positive], uniform).pvalue < 1e-6
