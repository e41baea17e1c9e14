"""Prioritized experience replay (Schaul et al. 2016; ME-DQN Eq. 5–6) over disk-backed storage.

Priorities (Eq. 5): ``P(i) = p_i^α / Σ_k p_k^α`` with ``p_i = |δ_i| + ε`` ("proportional") or
``p_i = 1 / rank(i)``, ranks by ``|δ|`` descending, ties sharing the best rank ("rank"). Importance
weights (Eq. 6): ``w_i = (N·P(i))^−β / max_j w_j``, the max over the *batch* (N = sampleable
transitions), with ``β`` annealed linearly from ``beta0`` to 1 over ``beta_steps`` calls of ``sample``.
Normalising by the batch rather than by the buffer's least likely transition keeps one stale tiny priority
from shrinking every weight toward 0 (the step size would then depend on the rarest item in the buffer).
New transitions get the largest priority *now stored* (not the largest ever seen, which only grows: one
early outlier would put every later transition at the top of the queue), so each is replayed at least
about once before its TD error is known.

Writing API (the primary one): ``start_episode(obs)`` once per episode, then ``add_step(action, reward,
next_obs, terminated, truncated, **extra)`` per step; every observation is stored once. ``add(obs, …,
next_obs, …)`` is the conventional (s, a, r, s′) form on top of it: it starts a new episode unless ``obs``
equals (after depth quantisation) the open episode's latest observation.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pushgrasp.checks import one_of
from pushgrasp.io import atomic_write_json, atomic_write_npy
from pushgrasp.replay.storage import (
    EncodedObs,
    ReplayStorage,
    StepRecord,
    StorageCounters,
    StorageSpec,
    check_disk_space,
)
from pushgrasp.replay.sum_tree import SumTree, check_indices, last_wins, positive_int, stratified_values

__all__ = ["PrioritizedReplay", "PriorityConfig", "ReplaySample"]

PRIORITY_MODES = ("proportional", "rank")
"""How priorities become sampling probabilities (``PriorityConfig.mode``)."""
_META_FILE = "replay.json"
_CONSUMED_META_FILE = "replay.consumed.json"
_PRIORITY_PREFIX = "priority_"
_FORMAT = "pushgrasp.replay/1"


@dataclass(frozen=True)
class PriorityConfig:
    """Prioritization settings (defaults: Schaul et al.'s proportional variant)."""

    mode: str = "proportional"
    """``"proportional"`` (p = |δ| + ε) or ``"rank"`` (p = 1/rank)."""
    alpha: float = 0.6
    """Exponent α of Eq. 5; 0 gives uniform sampling."""
    beta0: float = 0.4
    """Initial importance-sampling exponent β of Eq. 6."""
    beta_steps: int = 100_000
    """``sample`` calls over which β rises linearly to 1 (0: β = 1 from the start)."""
    eps: float = 1e-6
    """ε of the proportional priority, keeps zero-error transitions sampleable."""
    initial_priority: float = 1.0
    """Priority (|δ| + ε, or |δ| for rank) given to new transitions before any update raises the max."""

    def __post_init__(self) -> None:
        one_of("mode", self.mode, PRIORITY_MODES)
        if not (np.isfinite(self.alpha) and self.alpha >= 0):
            raise ValueError(f"alpha must be finite and ≥ 0, got {self.alpha!r}")
        if not 0 <= self.beta0 <= 1:
            raise ValueError(f"beta0 must lie in [0, 1], got {self.beta0!r}")
        steps = self.beta_steps
        if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 0:
            raise ValueError(f"beta_steps must be an integer ≥ 0, got {steps!r}")
        object.__setattr__(
            self, "beta_steps", int(steps)
        )  # plain int, so the config round-trips through JSON
        if not (np.isfinite(self.eps) and self.eps > 0):
            raise ValueError(f"eps must be finite and > 0, got {self.eps!r}")
        if not (np.isfinite(self.initial_priority) and self.initial_priority > 0):
            raise ValueError(f"initial_priority must be finite and > 0, got {self.initial_priority!r}")


@dataclass(frozen=True)
class ReplaySample:
    """A batch of B transitions. Decoded: colour float32 in [0, 1], depth float32 metres; raw: storage dtypes.

    Bootstrap with ``~terminated`` only: a truncated episode's next state still has a value.
    """

    obs_color: np.ndarray
    """(B, H, W, 3)."""
    obs_depth: np.ndarray
    """(B, H, W)."""
    actions: np.ndarray
    """(B, 4) int64: primitive (0 = push, 1 = grasp), rotation, row, col."""
    rewards: np.ndarray
    """(B,) float32."""
    next_obs_color: np.ndarray
    """(B, H, W, 3)."""
    next_obs_depth: np.ndarray
    """(B, H, W)."""
    terminated: np.ndarray
    """(B,) bool."""
    truncated: np.ndarray
    """(B,) bool."""
    indices: np.ndarray
    """(B,) int64 replay indices, for ``update_priorities``."""
    weights: np.ndarray
    """(B,) float32 importance weights in (0, 1]."""
    extras: dict[str, np.ndarray]
    """Extra per-transition fields declared in the storage spec, (B,) each."""

    def __len__(self) -> int:
        return int(self.indices.size)


class ProportionalPriorities:
    """p_i^α with p_i = |δ_i| + ε in a sum tree; validity ⇔ leaf > 0."""

    def __init__(self, capacity: int, config: PriorityConfig) -> None:
        self._alpha, self._eps = config.alpha, config.eps
        self.tree = SumTree(capacity)
        self._initial = config.initial_priority
        self._raw = np.zeros(capacity)  # |δ| + ε of each valid transition (0: none), for the current max

    @property
    def max_priority(self) -> float:
        """The largest priority stored now (``initial_priority`` while none is)."""
        top = float(self._raw.max()) if len(self) else 0.0
        return top if top > 0 else self._initial

    def __len__(self) -> int:
        return self.tree.num_positive

    def _scaled(self, priority: np.ndarray) -> np.ndarray:
        with np.errstate(over="ignore"):
            scaled = priority**self._alpha
        if not np.isfinite(scaled).all():
            raise ValueError(f"priority^alpha overflows for priorities up to {float(priority.max())!r}")
        # A valid transition must keep positive mass even if p^α underflows.
        return np.maximum(scaled, np.finfo(np.float64).tiny)

    def insert(self, index: int) -> None:
        self._raw[index] = 0.0  # a transition this slot held no longer counts toward the maximum
        priority = self.max_priority
        self.tree.update_batch(np.array([index]), self._scaled(np.array([priority])))
        self._raw[index] = priority

    def invalidate(self, indices: np.ndarray) -> None:
        self.tree.update_batch(indices, np.zeros(len(indices)))
        self._raw[indices] = 0.0

    def is_valid(self, indices: np.ndarray) -> np.ndarray:
        return self.tree.priorities(indices) > 0

    def update(self, indices: np.ndarray, abs_td: np.ndarray) -> None:
        priority = abs_td + self._eps
        self.tree.update_batch(indices, self._scaled(priority))
        if priority.size:
            unique, values = last_wins(indices, priority)
            self._raw[unique] = values

    def probabilities(self, indices: np.ndarray) -> np.ndarray:
        return self.tree.priorities(indices) / self.tree.total

    def min_probability(self) -> float:
        return self.tree.min / self.tree.total

    def sample(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        indices = self.tree.sample(batch_size, rng)
        return indices, self.probabilities(indices)

    def state(self) -> tuple[dict[str, np.ndarray], dict[str, float]]:
        return {"leaves": self.tree.priorities(), "raw": self._raw.copy()}, {
            "max_priority": self.max_priority
        }

    def load_state(self, arrays: dict[str, np.ndarray], scalars: dict[str, float]) -> None:
        self.tree.set_all(arrays["leaves"])
        if "raw" in arrays:
            self._raw[:] = arrays["raw"]
        else:  # states saved before the raw copy existed: invert p^α (α > 0; α = 0 keeps no magnitude)
            leaves = arrays["leaves"]
            alpha = self._alpha if self._alpha > 0 else 1.0
            self._raw[:] = np.where(leaves > 0, leaves ** (1.0 / alpha), 0.0)


class RankPriorities:
    """p_i = rank(i)^−α, ranks by |δ| descending among valid transitions; ties share the best rank.

    Sampling walks the sorted order: each sorted position carries its transition's p^α, and a stratified
    draw over their cumulative sum picks positions (as the sum tree does over leaves). The order is
    re-sorted lazily before the first query after a change, starting from the previous order, which a
    stable (tim)sort finishes in near-linear time when only a batch of keys moved (≈ 20 ms at 580k).
    """

    def __init__(self, capacity: int, config: PriorityConfig) -> None:
        self.keys = np.full(capacity, -1.0)  # |δ|; −1 marks "not sampleable"
        self._initial = config.initial_priority
        self._pow = (np.arange(capacity) + 1.0) ** -config.alpha  # p^α by 0-based rank
        self._order = np.arange(capacity, dtype=np.int32)  # sorted position → index
        self._rank_of = np.zeros(capacity, dtype=np.int32)  # index → 0-based (tie-shared) rank
        self._cum = np.zeros(capacity, dtype=np.float64)  # cumulative p^α along sorted positions
        self._num_valid = 0
        self._dirty = False

    @property
    def max_priority(self) -> float:
        """The largest |δ| stored now (``initial_priority`` while none is)."""
        top = float(self.keys.max()) if self._num_valid else -1.0
        return top if top > 0 else self._initial

    def __len__(self) -> int:
        return self._num_valid

    def _set(self, indices: np.ndarray, keys: np.ndarray) -> None:
        indices, keys = last_wins(indices, keys)
        self._num_valid += int(np.count_nonzero(keys >= 0)) - int(np.count_nonzero(self.keys[indices] >= 0))
        self.keys[indices] = keys
        self._dirty = True

    def insert(self, index: int) -> None:
        self._set(np.array([index]), np.array([-1.0]))  # the slot's previous key no longer counts
        self._set(np.array([index]), np.array([self.max_priority]))

    def invalidate(self, indices: np.ndarray) -> None:
        self._set(np.asarray(indices, dtype=np.int64), np.full(len(indices), -1.0))

    def is_valid(self, indices: np.ndarray) -> np.ndarray:
        return self.keys[indices] >= 0

    def update(self, indices: np.ndarray, abs_td: np.ndarray) -> None:
        if indices.size:
            self._set(indices, abs_td)

    def _sorted(self) -> None:
        if not self._dirty:
            return
        # Invalid keys (−1) sort last. Ties keep their previous relative order; with shared ranks that
        # order does not change any probability, and it is saved with the state for an exact resume.
        order = self._order[np.argsort(-self.keys[self._order], kind="stable")]
        n = self._num_valid
        ordered = self.keys[order[:n]]
        # Competition ranking: a run of equal |δ| (e.g. new transitions at the max) shares its first rank.
        starts = np.ones(n, dtype=bool)
        starts[1:] = ordered[1:] != ordered[:-1]
        ranks = np.maximum.accumulate(np.where(starts, np.arange(n), 0))
        self._order[:] = order
        self._rank_of[order[:n]] = ranks
        np.cumsum(self._pow[ranks], out=self._cum[:n])
        self._dirty = False

    def _rank_probability(self, ranks: np.ndarray) -> np.ndarray:
        """Probability of transitions with these 0-based ranks."""
        return self._pow[ranks] / self._cum[self._num_valid - 1]

    def probabilities(self, indices: np.ndarray) -> np.ndarray:
        self._sorted()
        if self._num_valid == 0:
            return np.zeros(indices.shape)
        return np.where(self.is_valid(indices), self._rank_probability(self._rank_of[indices]), 0.0)

    def min_probability(self) -> float:
        self._sorted()
        return float(self._rank_probability(self._rank_of[self._order[self._num_valid - 1]]))

    def sample(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        self._sorted()
        n = self._num_valid
        total = self._cum[n - 1]
        positions = np.searchsorted(self._cum[:n], stratified_values(total, batch_size, rng), side="right")
        indices = self._order[np.minimum(positions, n - 1)].astype(np.int64)
        return indices, self._rank_probability(self._rank_of[indices])

    def state(self) -> tuple[dict[str, np.ndarray], dict[str, float]]:
        return {"keys": self.keys.copy(), "order": self._order.copy()}, {"max_priority": self.max_priority}

    def load_state(self, arrays: dict[str, np.ndarray], scalars: dict[str, float]) -> None:
        keys, order = arrays["keys"], arrays["order"]
        if keys.shape != self.keys.shape or order.shape != self._order.shape:
            raise ValueError(f"rank keys and order must have shape {self.keys.shape}")
        self.keys[:] = keys
        self._order[:] = order
        self._num_valid = int(np.count_nonzero(keys >= 0))
        self._dirty = True


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.integer):
        return int(value)
    return value


class PrioritizedReplay:
    """Prioritized replay of push/grasp transitions stored in memory-mapped files under ``directory``.

    RAM: 32 bytes × capacity for priorities (sum + min tree, or rank keys/order/CDF), independent of the
    heightmap size; observations live on disk (page cache). ``save``/``load`` checkpoint everything
    (storage files, priorities, counters, β schedule, optionally the caller's rng) for an exact resume.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        spec: StorageSpec,
        config: PriorityConfig | None = None,
    ) -> None:
        self._config = config or PriorityConfig()
        self._priorities = self._make_priorities(spec.capacity, self._config)
        self._storage = ReplayStorage(directory, spec)
        self._sample_calls = 0

    @staticmethod
    def _make_priorities(capacity: int, config: PriorityConfig) -> ProportionalPriorities | RankPriorities:
        return (ProportionalPriorities if config.mode == "proportional" else RankPriorities)(capacity, config)

    # -- settings -----------------------------------------------------------------------------
    @property
    def spec(self) -> StorageSpec:
        return self._storage.spec

    @property
    def config(self) -> PriorityConfig:
        return self._config

    @property
    def capacity(self) -> int:
        return self._storage.spec.capacity

    @property
    def directory(self) -> Path:
        return self._storage.directory

    @property
    def beta(self) -> float:
        """β the next ``sample`` call will use."""
        if self._config.beta_steps == 0:
            return 1.0
        fraction = min(1.0, self._sample_calls / self._config.beta_steps)
        return self._config.beta0 + (1.0 - self._config.beta0) * fraction

    @property
    def max_priority(self) -> float:
        """Priority new transitions get (largest |δ| + ε, or |δ| in rank mode, seen so far)."""
        return self._priorities.max_priority

    @property
    def num_added(self) -> int:
        """Transitions ever added."""
        return self._storage.counters.transitions_written

    def __len__(self) -> int:
        """Transitions that can be sampled now."""
        return len(self._priorities)

    # -- writing ------------------------------------------------------------------------------
    def start_episode(self, obs_color: np.ndarray, obs_depth: np.ndarray) -> None:
        """Store an episode's first observation (an open episode without a final step is abandoned)."""
        self._priorities_invalidate(
            self._storage.start_episode(self._storage.encode_obs(obs_color, obs_depth))
        )

    def add_step(
        self,
        action: Any,
        reward: float,
        next_obs_color: np.ndarray,
        next_obs_depth: np.ndarray,
        terminated: bool,
        truncated: bool,
        **extra: Any,
    ) -> int:
        """Store one step of the open episode and return its replay index."""
        step = self._storage.encode_step(action, reward, terminated, truncated, extra)
        return self._append(step, self._storage.encode_obs(next_obs_color, next_obs_depth))

    def add(
        self,
        obs_color: np.ndarray,
        obs_depth: np.ndarray,
        action: Any,
        reward: float,
        next_obs_color: np.ndarray,
        next_obs_depth: np.ndarray,
        terminated: bool,
        truncated: bool,
        **extra: Any,
    ) -> int:
        """Store (s, a, r, s′); ``s`` is written only if it is not the open episode's latest observation."""
        obs = self._storage.encode_obs(obs_color, obs_depth)
        step = self._storage.encode_step(action, reward, terminated, truncated, extra)
        next_obs = self._storage.encode_obs(next_obs_color, next_obs_depth)
        if not self._storage.continues_episode(obs):
            self._priorities_invalidate(self._storage.start_episode(obs))
        return self._append(step, next_obs)

    def _append(self, step: StepRecord, next_obs: EncodedObs) -> int:
        index, invalid = self._storage.add_step(step, next_obs)
        self._priorities_invalidate(invalid)
        self._priorities.insert(index)
        return index

    def _priorities_invalidate(self, indices: list[int]) -> None:
        if indices:
            self._priorities.invalidate(np.asarray(indices, dtype=np.int64))

    # -- sampling -----------------------------------------------------------------------------
    def sample(self, batch_size: int, rng: np.random.Generator, *, raw: bool = False) -> ReplaySample:
        """Stratified prioritized batch (with replacement) and its importance weights; advances β."""
        batch_size = positive_int("batch_size", batch_size)
        n = len(self)
        if n == 0:
            raise ValueError("the replay holds no sampleable transition yet")
        indices, probs = self._priorities.sample(batch_size, rng)
        beta = self.beta
        # Eq. 6, normalised by the largest weight in the batch (see the module docstring).
        unnormalised = (n * probs) ** -beta
        weights = unnormalised / unnormalised.max()
        self._sample_calls += 1
        data = self._storage.read(indices, raw=raw)
        return ReplaySample(indices=indices, weights=weights.astype(np.float32), **data)

    def probabilities(self, indices: np.ndarray) -> np.ndarray:
        """Current sampling probability P(i) (Eq. 5) of each index; 0 for unsampleable ones."""
        return self._priorities.probabilities(check_indices(indices, self.capacity))

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        """Set priorities from TD errors δ (any sign). Indices no longer sampleable are skipped.

        Raises ValueError, changing nothing, if any δ is NaN or infinite or an index is out of range.
        """
        idx = check_indices(indices, self.capacity)
        td = np.asarray(td_errors, dtype=np.float64)
        if td.shape != idx.shape:
            raise ValueError(f"td_errors shape {td.shape} must match indices shape {idx.shape}")
        if not np.isfinite(td).all():
            raise ValueError(f"td_errors must be finite, got {td[~np.isfinite(td)][:5].tolist()}")
        # An index overwritten-and-invalidated since sampling must not be revived.
        keep = self._priorities.is_valid(idx)
        self._priorities.update(idx[keep], np.abs(td[keep]))

    # -- persistence --------------------------------------------------------------------------
    def flush(self) -> None:
        """Write dirty storage pages back to disk."""
        self._storage.flush()

    def close(self) -> None:
        """Flush and unmap the storage files (they stay on disk)."""
        self._storage.close()

    def __enter__(self) -> PrioritizedReplay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def save(self, directory: str | os.PathLike[str], rng: np.random.Generator | None = None) -> Path:
        """Checkpoint into a new (or empty) ``directory``: storage files, priorities, counters, β, rng state.

        ``replay.json`` is written last and atomically, so its presence marks a complete checkpoint.
        """
        directory = Path(directory)
        if directory.exists() and any(directory.iterdir()):
            raise FileExistsError(f"replay checkpoint directory {str(directory)!r} must be new or empty")
        self._storage.copy_files(directory)
        arrays, scalars = self._priorities.state()
        for name, array in arrays.items():
            atomic_write_npy(directory / f"{_PRIORITY_PREFIX}{name}.npy", array)
        meta = {
            "format": _FORMAT,
            "storage_spec": self.spec.to_dict(),
            "priority_config": asdict(self._config),
            "counters": asdict(self._storage.counters),
            "sample_calls": self._sample_calls,
            "priority_arrays": sorted(arrays),
            "priority_scalars": scalars,
            "rng_state": None if rng is None else _jsonable(rng.bit_generator.state),
        }
        atomic_write_json(directory / _META_FILE, meta)
        return directory

    @classmethod
    def load(
        cls,
        checkpoint: str | os.PathLike[str],
        storage_dir: str | os.PathLike[str] | None = None,
        rng: np.random.Generator | None = None,
    ) -> PrioritizedReplay:
        """Restore a ``save``d replay. With ``storage_dir`` the files are copied there (the checkpoint stays
        untouched); without, the checkpoint's own files become the live storage and its ``replay.json`` is
        renamed to ``replay.consumed.json``, so the now-changing directory cannot be loaded again as if it
        were still the snapshot. ``rng``, if given, is set to the state saved with the checkpoint.
        """
        checkpoint = Path(checkpoint)
        meta_path = checkpoint / _META_FILE
        if not meta_path.is_file():
            raise FileNotFoundError(
                f"{str(checkpoint)!r} is not a complete replay checkpoint (no {_META_FILE})"
            )
        meta = json.loads(meta_path.read_text())
        if meta.get("format") != _FORMAT:
            raise ValueError(f"{str(meta_path)!r} has format {meta.get('format')!r}, expected {_FORMAT!r}")
        spec = StorageSpec.from_dict(meta["storage_spec"])
        config = PriorityConfig(**meta["priority_config"])
        counters = StorageCounters(**meta["counters"])
        if rng is not None:
            state = meta["rng_state"]
            if state is None:
                raise ValueError(f"{str(meta_path)!r} holds no rng state (save was called without rng)")
            if state["bit_generator"] != type(rng.bit_generator).__name__:
                raise ValueError(
                    f"checkpoint rng is {state['bit_generator']}, got {type(rng.bit_generator).__name__}"
                )
        arrays = {
            name: np.load(checkpoint / f"{_PRIORITY_PREFIX}{name}.npy", allow_pickle=False)
            for name in meta["priority_arrays"]
        }

        self = cls.__new__(cls)
        self._config = config
        self._priorities = cls._make_priorities(spec.capacity, config)
        self._priorities.load_state(arrays, meta["priority_scalars"])
        self._sample_calls = int(meta["sample_calls"])
        storage = ReplayStorage.open(checkpoint, spec, counters)
        if storage_dir is not None:
            storage_dir = Path(storage_dir)
            check_disk_space(storage_dir, spec.bytes_needed())
            storage.copy_files(storage_dir)
            storage.close()
            storage = ReplayStorage.open(storage_dir, spec, counters)
        else:
            os.replace(meta_path, checkpoint / _CONSUMED_META_FILE)
        self._storage = storage
        if rng is not None:
            rng.bit_generator.state = meta["rng_state"]
        return self
