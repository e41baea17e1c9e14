"""Disk-backed replay storage: an observation ring plus transition records that point into it.

Every observation is written once. Observations get consecutive global sequence numbers
``q = 0, 1, 2, …`` and live in slot ``q mod obs_slots`` of memory-mapped ``.npy`` files; a transition
stores only the sequence number ``q`` of its observation, and its next observation is always
``q + 1`` (the observation written right after it). An episode's final observation therefore has a
slot of its own, and the next episode starts in a fresh slot.

The observation ring needs one slot per transition plus one per episode, so it wraps a little faster
than the transition ring. When a slot is overwritten, the transition whose observation lived there is
reported as invalid (its next observation is newer, so it dies no later); the caller must then give it
zero priority so it is never sampled. RAM use is independent of capacity: all per-transition and
per-slot data are memory-mapped, and the files are sparse until written.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pushgrasp.checks import one_of
from pushgrasp.io import atomic_write_json
from pushgrasp.replay.sum_tree import positive_int

__all__ = [
    "DEPTH_UNIT_M",
    "EncodedObs",
    "InsufficientDiskSpaceError",
    "ReplayStorage",
    "StepRecord",
    "StorageCounters",
    "StorageSpec",
    "check_disk_space",
]

DEPTH_UNIT_M = 1e-4
"""Metres per step of the uint16 depth encoding (0.1 mm)."""
_DEPTH_MAX_UINT16_M = np.iinfo(np.uint16).max * DEPTH_UNIT_M
DEPTH_DTYPES = ("uint16", "float16")
"""How stored depth maps are encoded (``StorageSpec.depth_dtype``)."""
_EXTRA_DTYPES = ("bool", "int8", "int16", "int32", "int64", "uint8", "float32", "float64")
_RESERVED = frozenset(
    {"obs_color", "obs_depth", "obs_user", "obs_seq", "action", "reward", "terminated", "truncated"}
)
_OBS_FIELDS = frozenset({"obs_color", "obs_depth", "obs_user"})  # indexed by observation slot
_SPEC_FILE = "storage_spec.json"
_COPY_CHUNK = 16 << 20


class InsufficientDiskSpaceError(OSError):
    """The storage directory's file system cannot hold the requested capacity."""


@dataclass(frozen=True)
class StorageSpec:
    """Shape of a replay store. Files: colour uint8 (H,W,3) and depth per observation slot, records per transition."""

    capacity: int
    """Transitions kept (the paper uses 580,000)."""
    height: int
    """Heightmap rows H."""
    width: int
    """Heightmap columns W."""
    obs_capacity: int | None = None
    """Observation slots; None gives ``capacity + ceil(capacity / 10) + 1``, enough for episodes of ≥ 10
    steps to lose no transition early (shorter episodes invalidate the oldest transitions sooner)."""
    depth_dtype: str = "uint16"
    """``"uint16"`` (0.1 mm units, 0 … 6.5535 m) or ``"float16"`` (metres)."""
    num_rotations: int = 16
    """Valid rotation indices are ``0 … num_rotations − 1``."""
    extra_fields: tuple[tuple[str, str], ...] = (("grasp_success", "bool"), ("push_changed_scene", "bool"))
    """Extra per-transition scalars ``(name, dtype)``; unspecified ones are stored as 0/False."""

    def __post_init__(self) -> None:
        names = ["capacity", "height", "width", "num_rotations"] + (
            ["obs_capacity"] if self.obs_capacity else []
        )
        for name in names:  # plain ints, so the spec round-trips through JSON
            object.__setattr__(self, name, positive_int(name, getattr(self, name)))
        if self.obs_capacity is not None and positive_int("obs_capacity", self.obs_capacity) < 2:
            # Writing a step's next observation must not overwrite that step's own observation.
            raise ValueError(f"obs_capacity must be ≥ 2, got {self.obs_capacity}")
        one_of("depth_dtype", self.depth_dtype, DEPTH_DTYPES)
        extras = [name for name, _ in self.extra_fields]
        if len(set(extras)) != len(extras):
            raise ValueError(f"extra_fields names must be unique, got {extras}")
        for name, dtype in self.extra_fields:
            if not name.isidentifier() or name in _RESERVED:
                raise ValueError(
                    f"extra field name {name!r} must be an identifier not in {sorted(_RESERVED)}"
                )
            if dtype not in _EXTRA_DTYPES:
                raise ValueError(f"extra field {name!r} dtype must be one of {_EXTRA_DTYPES}, got {dtype!r}")

    @property
    def obs_slots(self) -> int:
        """Number of observation slots actually allocated."""
        if self.obs_capacity is not None:
            return self.obs_capacity
        return self.capacity + -(-self.capacity // 10) + 1

    def layout(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """File name stem → (shape, dtype) of every memory-mapped array."""
        s, c, h, w = self.obs_slots, self.capacity, self.height, self.width
        fields: dict[str, tuple[tuple[int, ...], np.dtype]] = {
            "obs_color": ((s, h, w, 3), np.dtype(np.uint8)),
            "obs_depth": ((s, h, w), np.dtype(self.depth_dtype)),
            # 1 + global number of the transition whose observation is in this slot; 0 = none.
            "obs_user": ((s,), np.dtype(np.int64)),
            "obs_seq": ((c,), np.dtype(np.int64)),
            "action": ((c, 4), np.dtype(np.int16)),
            "reward": ((c,), np.dtype(np.float32)),
            "terminated": ((c,), np.dtype(np.bool_)),
            "truncated": ((c,), np.dtype(np.bool_)),
        }
        for name, dtype in self.extra_fields:
            fields[f"extra_{name}"] = ((c,), np.dtype(dtype))
        return fields

    def bytes_needed(self) -> int:
        """Bytes of all files once fully written (headers included)."""
        return sum(int(np.prod(shape)) * dtype.itemsize + 128 for shape, dtype in self.layout().values())

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StorageSpec:
        data = dict(data)
        data["extra_fields"] = tuple((str(n), str(d)) for n, d in data.get("extra_fields", ()))
        return cls(**data)


@dataclass
class StorageCounters:
    """Ring positions; together with the files they are the whole storage state."""

    obs_written: int = 0
    """Observations ever written (the next one gets this sequence number)."""
    transitions_written: int = 0
    """Transitions ever written (the next one goes to index ``transitions_written mod capacity``)."""
    open_obs: int = -1
    """Sequence number of the open episode's latest observation, −1 when no episode is open."""


@dataclass(frozen=True)
class EncodedObs:
    """A validated observation in storage dtypes."""

    color: np.ndarray
    depth: np.ndarray


@dataclass(frozen=True)
class StepRecord:
    """A validated transition record (everything except the observations)."""

    action: np.ndarray
    reward: float
    terminated: bool
    truncated: bool
    extras: dict[str, Any]


def _existing_ancestor(directory: Path) -> Path:
    path = directory.absolute()
    while not path.exists():
        path = path.parent
    return path


def check_disk_space(directory: Path, needed: int) -> None:
    """Raise InsufficientDiskSpaceError when ``directory``'s file system has fewer than ``needed`` bytes free."""
    free = shutil.disk_usage(_existing_ancestor(Path(directory))).free
    if free < needed:
        raise InsufficientDiskSpaceError(
            f"replay storage in {str(directory)!r} needs {needed:,} bytes ({needed / 2**30:.2f} GiB) "
            f"but only {free:,} bytes ({free / 2**30:.2f} GiB) are free there; "
            "lower the capacity or heightmap size, or choose another directory"
        )


class ReplayStorage:
    """Observation ring + transition records in memory-mapped ``.npy`` files under ``directory``.

    ``ReplayStorage(directory, spec)`` creates fresh (sparse) files, after checking free disk space;
    ``ReplayStorage.open(directory, spec, counters)`` reattaches existing ones. Writing goes
    ``encode_obs``/``encode_step`` (validation only) → ``start_episode``/``add_step``, so nothing is
    written unless every input is valid.
    """

    def __init__(self, directory: str | os.PathLike[str], spec: StorageSpec) -> None:
        self._dir = Path(directory)
        self._spec = spec
        layout = spec.layout()
        existing = [stem for stem in layout if (self._dir / f"{stem}.npy").exists()]
        if existing:
            raise FileExistsError(f"{str(self._dir)!r} already holds replay files ({existing[0]}.npy …)")
        check_disk_space(self._dir, spec.bytes_needed())
        self._dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(self._dir / _SPEC_FILE, spec.to_dict())
        self._arrays = {
            stem: np.lib.format.open_memmap(self._dir / f"{stem}.npy", mode="w+", dtype=dtype, shape=shape)
            for stem, (shape, dtype) in layout.items()
        }
        self.counters = StorageCounters()

    @classmethod
    def open(
        cls, directory: str | os.PathLike[str], spec: StorageSpec, counters: StorageCounters
    ) -> ReplayStorage:
        """Reattach the files in ``directory`` (read-write) with the given ring positions."""
        self = cls.__new__(cls)
        self._dir = Path(directory)
        self._spec = spec
        self._arrays = {}
        for stem, (shape, dtype) in spec.layout().items():
            array = np.load(self._dir / f"{stem}.npy", mmap_mode="r+", allow_pickle=False)
            if array.shape != shape or array.dtype != dtype:
                raise ValueError(
                    f"{stem}.npy in {str(self._dir)!r} has shape {array.shape} dtype {array.dtype}, "
                    f"expected {shape} {dtype}"
                )
            self._arrays[stem] = array
        self.counters = StorageCounters(**asdict(counters))
        return self

    # -- properties ---------------------------------------------------------------------------
    @property
    def spec(self) -> StorageSpec:
        return self._spec

    @property
    def directory(self) -> Path:
        return self._dir

    @property
    def oldest_live_obs(self) -> int:
        """Smallest observation sequence number still stored."""
        return max(0, self.counters.obs_written - self._spec.obs_slots)

    # -- validation ---------------------------------------------------------------------------
    def encode_obs(self, color: np.ndarray, depth: np.ndarray) -> EncodedObs:
        """Validate a colour (H,W,3) uint8 / depth (H,W) float metres pair and convert to storage dtypes.

        Depth below 0 is stored as 0 (heightmaps are heights above the table).
        """
        h, w = self._spec.height, self._spec.width
        color = np.asarray(color)
        depth = np.asarray(depth)
        if color.shape != (h, w, 3) or color.dtype != np.uint8:
            raise ValueError(f"color must be uint8 of shape {(h, w, 3)}, got {color.dtype} {color.shape}")
        if depth.shape != (h, w) or not np.issubdtype(depth.dtype, np.floating):
            raise ValueError(f"depth must be float metres of shape {(h, w)}, got {depth.dtype} {depth.shape}")
        if not np.isfinite(depth).all():
            raise ValueError(
                "depth contains NaN or inf; replace missing heights (e.g. with 0) before storing"
            )
        top = _DEPTH_MAX_UINT16_M if self._spec.depth_dtype == "uint16" else float(np.finfo(np.float16).max)
        if depth.max() > top:
            raise ValueError(f"depth max {float(depth.max())!r} m exceeds {top} m (is it in metres?)")
        depth = np.maximum(depth, 0.0)
        if self._spec.depth_dtype == "uint16":
            encoded = np.rint(depth / DEPTH_UNIT_M).astype(np.uint16)
        else:
            encoded = depth.astype(np.float16)
        return EncodedObs(np.ascontiguousarray(color), encoded)

    def encode_step(
        self, action: Any, reward: float, terminated: bool, truncated: bool, extras: dict[str, Any]
    ) -> StepRecord:
        """Validate an action ``(primitive, rotation, row, col)``, reward, flags and extra fields."""
        spec = self._spec
        act = np.asarray(action)
        if act.shape != (4,) or not np.issubdtype(act.dtype, np.integer):
            raise ValueError(f"action must be 4 integers (primitive, rotation, row, col), got {action!r}")
        limits = (2, spec.num_rotations, spec.height, spec.width)
        for value, limit, name in zip(act.tolist(), limits, ("primitive", "rotation", "row", "col")):
            if not 0 <= value < limit:
                raise ValueError(f"action {name} must lie in [0, {limit}), got {value} in {action!r}")
        reward = float(reward)
        if not np.isfinite(reward):
            raise ValueError(f"reward must be finite, got {reward!r}")
        known = dict(spec.extra_fields)
        unknown = sorted(set(extras) - set(known))
        if unknown:
            raise ValueError(f"unknown extra fields {unknown}; declared: {sorted(known)}")
        values = {}
        for name, value in extras.items():
            array = np.asarray(value)
            if array.shape != ():
                raise ValueError(f"extra field {name!r} must be a scalar, got shape {array.shape}")
            values[name] = array.astype(known[name]).item()
        return StepRecord(act.astype(np.int16), reward, bool(terminated), bool(truncated), values)

    # -- writing ------------------------------------------------------------------------------
    def _write_obs(self, obs: EncodedObs) -> list[int]:
        """Write the next observation slot; return the transition index invalidated by the overwrite."""
        c = self.counters
        slot = c.obs_written % self._spec.obs_slots
        invalid = []
        user = int(self._arrays["obs_user"][slot])
        if c.obs_written >= self._spec.obs_slots and user > 0:
            transition = user - 1
            # Only if that record has not itself been overwritten by a newer transition.
            if transition >= c.transitions_written - self._spec.capacity:
                invalid.append(transition % self._spec.capacity)
        self._arrays["obs_user"][slot] = 0
        self._arrays["obs_color"][slot] = obs.color
        self._arrays["obs_depth"][slot] = obs.depth
        c.obs_written += 1
        return invalid

    def start_episode(self, obs: EncodedObs) -> list[int]:
        """Store an episode's first observation (abandons any open episode); return invalidated indices."""
        invalid = self._write_obs(obs)
        self.counters.open_obs = self.counters.obs_written - 1
        return invalid

    def add_step(self, step: StepRecord, next_obs: EncodedObs) -> tuple[int, list[int]]:
        """Store a step of the open episode; return its index and the indices it invalidated."""
        c = self.counters
        if c.open_obs < 0:
            raise ValueError(
                "no open episode: call start_episode(obs) first (or after a terminated/truncated step)"
            )
        obs_seq = c.open_obs
        invalid = self._write_obs(next_obs)
        index = c.transitions_written % self._spec.capacity
        a = self._arrays
        a["obs_seq"][index] = obs_seq
        a["action"][index] = step.action
        a["reward"][index] = step.reward
        a["terminated"][index] = step.terminated
        a["truncated"][index] = step.truncated
        for name, _ in self._spec.extra_fields:
            a[f"extra_{name}"][index] = step.extras.get(name, 0)
        a["obs_user"][obs_seq % self._spec.obs_slots] = c.transitions_written + 1
        c.transitions_written += 1
        c.open_obs = -1 if (step.terminated or step.truncated) else c.obs_written - 1
        return index, invalid

    def continues_episode(self, obs: EncodedObs) -> bool:
        """Whether ``obs`` equals the open episode's latest stored observation."""
        if self.counters.open_obs < 0:
            return False
        slot = self.counters.open_obs % self._spec.obs_slots
        return bool(
            np.array_equal(self._arrays["obs_color"][slot], obs.color)
            and np.array_equal(self._arrays["obs_depth"][slot], obs.depth)
        )

    # -- reading ------------------------------------------------------------------------------
    def is_live(self, indices: np.ndarray) -> np.ndarray:
        """Whether each transition index holds a record whose observation and next observation are stored."""
        idx = np.asarray(indices, dtype=np.int64)
        written = idx < min(self.counters.transitions_written, self._spec.capacity)
        obs_seq = self._arrays["obs_seq"][np.where(written, idx, 0)]
        return written & (obs_seq >= self.oldest_live_obs)

    def read(self, indices: np.ndarray, *, raw: bool = False) -> dict[str, Any]:
        """Gather transitions. ``raw`` keeps storage dtypes; otherwise colour float32 in [0, 1], depth float32 metres."""
        idx = np.asarray(indices, dtype=np.int64)
        live = self.is_live(idx)
        if not live.all():
            bad = idx[~live]
            raise RuntimeError(
                f"transitions {bad[:5].tolist()} are not stored (overwritten or never written)"
            )
        a = self._arrays
        obs_seq = a["obs_seq"][idx]
        # One gather for obs and next obs together; the memmap reads only the pages it needs.
        slots = np.concatenate([obs_seq, obs_seq + 1]) % self._spec.obs_slots
        color = a["obs_color"][slots]
        depth = a["obs_depth"][slots]
        if not raw:
            color = color.astype(np.float32) * np.float32(1 / 255)
            if self._spec.depth_dtype == "uint16":
                depth = depth.astype(np.float32) * np.float32(DEPTH_UNIT_M)
            else:
                depth = depth.astype(np.float32)
        b = idx.size
        return {
            "obs_color": color[:b],
            "obs_depth": depth[:b],
            "next_obs_color": color[b:],
            "next_obs_depth": depth[b:],
            "actions": a["action"][idx].astype(np.int64),
            "rewards": a["reward"][idx].astype(np.float32),
            "terminated": a["terminated"][idx].astype(bool),
            "truncated": a["truncated"][idx].astype(bool),
            "extras": {name: np.asarray(a[f"extra_{name}"][idx]) for name, _ in self._spec.extra_fields},
        }

    # -- files --------------------------------------------------------------------------------
    def flush(self) -> None:
        """Write dirty pages back to the files."""
        for array in self._arrays.values():
            array.flush()

    def close(self) -> None:
        """Flush and unmap (files stay on disk; the caller owns the directory)."""
        self.flush()
        self._arrays = {}

    def copy_files(self, directory: Path) -> None:
        """Copy the written part of every file to ``directory`` (the unwritten tail stays sparse)."""
        self.flush()
        written_obs = min(self.counters.obs_written, self._spec.obs_slots)
        written_transitions = min(self.counters.transitions_written, self._spec.capacity)
        plan = []
        for stem, array in self._arrays.items():
            rows = written_obs if stem in _OBS_FIELDS else written_transitions
            row_bytes = array.itemsize * int(np.prod(array.shape[1:], dtype=np.int64))
            plan.append((stem, array.offset + rows * row_bytes, array.offset + array.nbytes))
        clash = [stem for stem, _, _ in plan if (directory / f"{stem}.npy").exists()]
        if clash:
            raise FileExistsError(f"{str(directory)!r} already holds replay files ({clash[0]}.npy …)")
        check_disk_space(directory, sum(used for _, used, _ in plan))
        directory.mkdir(parents=True, exist_ok=True)
        for stem, used, size in plan:
            _copy_prefix(self._dir / f"{stem}.npy", directory / f"{stem}.npy", used, size)
        atomic_write_json(directory / _SPEC_FILE, self._spec.to_dict())


def _copy_prefix(src: Path, dst: Path, used: int, size: int) -> None:
    """Copy the first ``used`` bytes of ``src`` into a new ``dst`` of ``size`` bytes (sparse beyond ``used``)."""
    with open(src, "rb") as source, open(dst, "xb") as target:
        remaining = used
        while remaining > 0:
            chunk = source.read(min(_COPY_CHUNK, remaining))
            if not chunk:
                raise OSError(f"{src} is shorter than the {used} bytes it should hold")
            target.write(chunk)
            remaining -= len(chunk)
        target.truncate(size)
        target.flush()
        os.fsync(target.fileno())
