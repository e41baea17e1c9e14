"""Array-based sum tree (with min tracking) for proportional prioritized replay.

Layout: ``2·capacity`` float64 nodes, node 1 is the root, node ``i`` has children ``2i`` and ``2i+1``
and the leaves are nodes ``capacity … 2·capacity−1``. For a capacity that is not a power of two the
leaves sit on two levels; their left-to-right (in-order) sequence is a rotation of the node numbers,
so leaf *index* ``i`` lives at node ``P + i`` (wrapping to ``P + i − capacity``), ``P`` being the
smallest power of two ≥ capacity. That keeps prefix sums in index order without padding to a power
of two (memory stays exactly 16 bytes × 2 × capacity for the sum and min arrays).

Descent guards: a query value is clamped below the total, and at every node the walk only enters a
child with positive mass, so float rounding can never land on an empty (zero-priority) leaf.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SumTree", "check_indices", "last_wins", "positive_int", "stratified_values"]


def positive_int(name: str, value: object) -> int:
    """``value`` as an int, or ValueError naming ``name`` if it is not an integer ≥ 1."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be an integer ≥ 1, got {value!r}")
    return int(value)


def check_indices(indices: np.ndarray, capacity: int) -> np.ndarray:
    """``indices`` as a 1-D int64 array, or ValueError unless every one lies in [0, capacity)."""
    idx = np.asarray(indices)
    if idx.ndim != 1 or not (np.issubdtype(idx.dtype, np.integer) or idx.size == 0):
        raise ValueError(f"indices must be a 1-D integer array, got dtype {idx.dtype} shape {idx.shape}")
    idx = idx.astype(np.int64, copy=False)
    if idx.size and (idx.min() < 0 or idx.max() >= capacity):
        raise ValueError(f"indices must lie in [0, {capacity}), got range [{idx.min()}, {idx.max()}]")
    return idx


def last_wins(indices: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique indices with the value of each one's last occurrence (numpy fancy assignment with
    repeated indices has no defined order)."""
    unique, first_in_reversed = np.unique(indices[::-1], return_index=True)
    return unique, values[::-1][first_in_reversed]


def stratified_values(total: float, batch_size: int, rng: np.random.Generator) -> np.ndarray:
    """One uniform draw in each of ``batch_size`` equal segments of [0, total), clamped below total."""
    values = (np.arange(batch_size) + rng.random(batch_size)) * (total / batch_size)
    return np.minimum(values, np.nextafter(total, 0.0))


class SumTree:
    """Sum tree over ``capacity`` non-negative float64 priorities (all 0 at start).

    ``total`` is the sum, ``min`` the smallest *positive* priority (``inf`` when none), ``find(v)``
    returns the index whose prefix-sum interval ``[S_{i-1}, S_i)`` holds ``v``. Leaves with priority 0
    (never written, or invalidated) are never returned.
    """

    def __init__(self, capacity: int) -> None:
        n = positive_int("capacity", capacity)
        self._n = n
        self._p2 = 1 << (n - 1).bit_length()  # smallest power of two ≥ n
        self._depth = self._p2.bit_length() - 1  # deepest leaf level (root = level 0)
        self._sum = np.zeros(2 * n, dtype=np.float64)
        # Zero-priority leaves hold +inf so the min ignores them (they carry no probability).
        self._min = np.full(2 * n, np.inf, dtype=np.float64)
        self._num_positive = 0

    # -- layout -------------------------------------------------------------------------------
    def _node(self, indices: np.ndarray) -> np.ndarray:
        pos = indices + self._p2
        return np.where(pos >= 2 * self._n, pos - self._n, pos)

    def _index(self, nodes: np.ndarray) -> np.ndarray:
        return np.where(nodes >= self._p2, nodes - self._p2, nodes + self._n - self._p2)

    # -- queries ------------------------------------------------------------------------------
    @property
    def capacity(self) -> int:
        return self._n

    @property
    def total(self) -> float:
        """Sum of all priorities."""
        return float(self._sum[1])

    @property
    def min(self) -> float:
        """Smallest positive priority, ``inf`` when every leaf is 0."""
        return float(self._min[1])

    @property
    def num_positive(self) -> int:
        """How many leaves have priority > 0."""
        return self._num_positive

    def __getitem__(self, index: int) -> float:
        return float(self.priorities(np.array([index]))[0])

    def priorities(self, indices: np.ndarray | None = None) -> np.ndarray:
        """Leaf priorities in index order (a copy); all of them when ``indices`` is None."""
        if indices is None:
            return np.concatenate([self._sum[self._p2 : 2 * self._n], self._sum[self._n : self._p2]])
        return self._sum[self._node(check_indices(indices, self._n))]

    # -- updates ------------------------------------------------------------------------------
    def update(self, index: int, priority: float) -> None:
        """Set one leaf; O(log n)."""
        self.update_batch(np.array([index]), np.array([priority], dtype=np.float64))

    def update_batch(self, indices: np.ndarray, priorities: np.ndarray) -> None:
        """Set many leaves at once (the last value wins for a repeated index); O(B log n).

        Raises ValueError, leaving the tree untouched, if any priority is NaN, infinite or negative.
        """
        idx = check_indices(indices, self._n)
        pri = np.asarray(priorities, dtype=np.float64)
        if pri.shape != idx.shape:
            raise ValueError(f"priorities shape {pri.shape} must match indices shape {idx.shape}")
        bad = ~np.isfinite(pri) | (pri < 0)
        if bad.any():
            raise ValueError(
                f"priorities must be finite and ≥ 0, got {pri[bad][:5].tolist()} at indices {idx[bad][:5].tolist()}"
            )
        if idx.size == 0:
            return
        idx, pri = last_wins(idx, pri)
        nodes = self._node(idx)
        self._num_positive += int(np.count_nonzero(pri > 0)) - int(np.count_nonzero(self._sum[nodes] > 0))
        self._sum[nodes] = pri
        self._min[nodes] = np.where(pri > 0, pri, np.inf)
        # Recompute ancestors level by level. With leaves on two levels a node may be computed
        # before one of its children; it is recomputed again on a later pass once that child is
        # final, because every pass halves every path (the last pass for a node is the correct one).
        parents = nodes >> 1
        parents = parents[parents > 0]  # a 1-leaf tree has its root as its only leaf
        while parents.size:
            left = 2 * parents
            self._sum[parents] = self._sum[left] + self._sum[left + 1]
            self._min[parents] = np.minimum(self._min[left], self._min[left + 1])
            parents = parents >> 1
            parents = parents[parents > 0]

    def set_all(self, priorities: np.ndarray) -> None:
        """Replace every leaf (index order) and rebuild the tree in O(n)."""
        pri = np.asarray(priorities, dtype=np.float64)
        if pri.shape != (self._n,):
            raise ValueError(f"priorities must have shape ({self._n},), got {pri.shape}")
        if not (np.isfinite(pri).all() and (pri >= 0).all()):
            raise ValueError("priorities must all be finite and ≥ 0")
        nodes = self._node(np.arange(self._n))
        self._sum[nodes] = pri
        self._min[nodes] = np.where(pri > 0, pri, np.inf)
        self._num_positive = int(np.count_nonzero(pri > 0))
        # Internal nodes are 1 … n−1; rebuild one level at a time, deepest first.
        for level in range(self._depth - 1, -1, -1):
            lo, hi = 1 << level, min(2 << level, self._n)
            if lo >= hi:
                continue
            parents = np.arange(lo, hi)
            self._sum[parents] = self._sum[2 * parents] + self._sum[2 * parents + 1]
            self._min[parents] = np.minimum(self._min[2 * parents], self._min[2 * parents + 1])

    # -- sampling -----------------------------------------------------------------------------
    def find(self, value: float) -> int:
        """Index whose prefix-sum interval holds ``value`` (0 ≤ value ≤ total; total is clamped)."""
        return int(self.find_batch(np.array([value], dtype=np.float64))[0])

    def find_batch(self, values: np.ndarray) -> np.ndarray:
        """Vectorised ``find``: one descent over the tree levels for all values."""
        total = self.total
        if not total > 0:
            raise ValueError("cannot search a sum tree whose total is 0 (no positive priority)")
        v = np.asarray(values, dtype=np.float64)
        if v.ndim != 1:
            raise ValueError(f"values must be 1-D, got shape {v.shape}")
        if not (np.isfinite(v).all() and (v >= 0).all() and (v <= total).all()):
            raise ValueError(f"values must lie in [0, total={total!r}], got range [{v.min()!r}, {v.max()!r}]")
        return self._descend(np.minimum(v, np.nextafter(total, 0.0)))

    def _descend(self, v: np.ndarray) -> np.ndarray:
        n, s = self._n, self._sum
        v = v.copy()
        nodes = np.ones(v.shape, dtype=np.int64)
        for _ in range(self._depth):
            internal = nodes < n
            if not internal.any():
                break
            left = np.where(internal, 2 * nodes, nodes)
            left_mass = s[left]
            right_mass = s[np.minimum(left + 1, 2 * n - 1)]
            # Enter the right child only if it has mass; take it when the left one has none.
            go_right = internal & (((v >= left_mass) & (right_mass > 0)) | (left_mass <= 0))
            v = np.where(go_right, v - left_mass, v)
            nodes = np.where(internal, left + go_right, nodes)
        return self._index(nodes)

    def sample(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        """Stratified sample: split [0, total) into ``batch_size`` equal segments, one draw in each."""
        batch_size = positive_int("batch_size", batch_size)
        total = self.total
        if not total > 0:
            raise ValueError("cannot sample from a sum tree whose total is 0 (no positive priority)")
        return self._descend(stratified_values(total, batch_size, rng))
