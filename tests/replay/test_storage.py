"""Replay storage: round trips, validation, the observation ring, memory and disk checks."""

import os
import shutil
from collections import namedtuple

import numpy as np
import pytest

from pushgrasp.replay import (
    DEPTH_UNIT_M,
    InsufficientDiskSpaceError,
    PrioritizedReplay,
    ReplayStorage,
    StorageSpec,
)

H, W = 6, 5


def obs(k: int, h: int = H, w: int = W) -> tuple[np.ndarray, np.ndarray]:
    """Observation number ``k``: colour and depth both encode k, so any mix-up is visible."""
    color = np.full((h, w, 3), k % 251, np.uint8)
    color[0, 0] = (k // 251) % 256, k % 7, 3
    depth = np.linspace(0.0, 0.3, h * w, dtype=np.float32).reshape(h, w) + np.float32(1e-3 * (k % 97))
    return color, depth


def step(storage: ReplayStorage, k: int, reward: float, terminated=False, truncated=False, **extras):
    record = storage.encode_step((k % 2, k % 16, k % H, k % W), reward, terminated, truncated, extras)
    return storage.add_step(record, storage.encode_obs(*obs(k)))


def rss_bytes() -> int:
    with open("/proc/self/statm") as handle:
        return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def test_round_trip_decoded_and_raw(tmp_path):
    storage = ReplayStorage(tmp_path / "r", StorageSpec(capacity=10, height=H, width=W, obs_capacity=20))
    storage.start_episode(storage.encode_obs(*obs(0)))
    for k in range(1, 5):
        index, invalid = step(storage, k, reward=0.5 * k, terminated=k == 4, grasp_success=k % 2 == 1)
        assert index == k - 1 and invalid == []
    assert storage.counters.obs_written == 5 and storage.counters.open_obs == -1
    data = storage.read(np.array([0, 3, 1]))
    for row, t in enumerate([0, 3, 1]):
        color, depth = obs(t)
        next_color, next_depth = obs(t + 1)
        np.testing.assert_allclose(data["obs_color"][row], color / 255.0, atol=1e-7)
        np.testing.assert_allclose(data["next_obs_color"][row], next_color / 255.0, atol=1e-7)
        # uint16 at 0.1 mm: rounding error at most half a unit.
        assert np.abs(data["obs_depth"][row] - depth).max() <= 0.5 * DEPTH_UNIT_M + 1e-7
        assert np.abs(data["next_obs_depth"][row] - next_depth).max() <= 0.5 * DEPTH_UNIT_M + 1e-7
        k = t + 1
        np.testing.assert_array_equal(data["actions"][row], [k % 2, k % 16, k % H, k % W])
        assert data["rewards"][row] == np.float32(0.5 * k)
        assert data["terminated"][row] == (k == 4) and not data["truncated"][row]
        assert data["extras"]["grasp_success"][row] == (k % 2 == 1)
        assert not data["extras"]["push_changed_scene"][row]  # unspecified extras store 0
    assert data["obs_color"].dtype == np.float32 and data["obs_depth"].dtype == np.float32
    assert data["actions"].dtype == np.int64 and data["actions"].shape == (3, 4)
    raw = storage.read(np.array([2]), raw=True)
    assert raw["obs_color"].dtype == np.uint8 and raw["obs_depth"].dtype == np.uint16
    np.testing.assert_array_equal(raw["obs_color"][0], obs(2)[0])
    np.testing.assert_array_equal(raw["obs_depth"][0], np.rint(obs(2)[1] / DEPTH_UNIT_M).astype(np.uint16))


def test_float16_depth_and_custom_extras(tmp_path):
    spec = StorageSpec(
        capacity=4, height=H, width=W, depth_dtype="float16", extra_fields=(("objects_left", "int16"),)
    )
    storage = ReplayStorage(tmp_path, spec)
    storage.start_episode(storage.encode_obs(*obs(0)))
    step(storage, 1, 1.0, objects_left=7)
    data = storage.read(np.array([0]))
    np.testing.assert_allclose(data["next_obs_depth"][0], obs(1)[1], rtol=1e-3, atol=1e-4)
    assert data["extras"] == {"objects_left": np.array([7], np.int16)}
    assert storage.read(np.array([0]), raw=True)["obs_depth"].dtype == np.float16


def test_negative_depth_stored_as_zero(tmp_path):
    storage = ReplayStorage(tmp_path, StorageSpec(capacity=2, height=H, width=W))
    color, depth = obs(0)
    depth[0, 0] = -0.002
    assert storage.encode_obs(color, depth).depth[0, 0] == 0


def test_invalid_inputs_raise_before_writing(tmp_path):
    storage = ReplayStorage(tmp_path, StorageSpec(capacity=4, height=H, width=W))
    color, depth = obs(0)
    bad_obs = [
        (color[..., :2], depth),
        (color.astype(np.float32), depth),
        (color, depth[:-1]),
        (color, depth.astype(np.int32)),
        (color, np.where(depth > 0.1, np.nan, depth)),
        (color, depth + 10.0),  # millimetres or centimetres passed as metres
    ]
    for c, d in bad_obs:
        with pytest.raises(ValueError):
            storage.encode_obs(c, d)
    bad_steps = [
        ((2, 0, 0, 0), 0.0, {}),
        ((0, 16, 0, 0), 0.0, {}),
        ((0, 0, H, 0), 0.0, {}),
        ((0, 0, 0, -1), 0.0, {}),
        ((0, 0, 0), 0.0, {}),
        ((0.0, 0, 0, 0), 0.0, {}),
        ((0, 0, 0, 0), float("nan"), {}),
        ((0, 0, 0, 0), 0.0, {"unknown_field": 1}),
        ((0, 0, 0, 0), 0.0, {"grasp_success": [1, 0]}),
    ]
    for action, reward, extras in bad_steps:
        with pytest.raises(ValueError):
            storage.encode_step(action, reward, False, False, extras)
    record = storage.encode_step((0, 0, 0, 0), 0.0, False, False, {})
    with pytest.raises(ValueError, match="start_episode"):
        storage.add_step(record, storage.encode_obs(color, depth))
    assert storage.counters.obs_written == 0 and storage.counters.transitions_written == 0


def test_spec_validation():
    for kwargs in (
        {"capacity": 0},
        {"height": -1},
        {"obs_capacity": 1},
        {"depth_dtype": "float32"},
        {"extra_fields": (("reward", "bool"),)},
        {"extra_fields": (("a", "bool"), ("a", "int8"))},
        {"extra_fields": (("a", "object"),)},
    ):
        with pytest.raises(ValueError):
            StorageSpec(**{"capacity": 4, "height": 2, "width": 2, **kwargs})
    assert StorageSpec(capacity=100, height=2, width=2).obs_slots == 111
    spec = StorageSpec(capacity=3, height=2, width=2, extra_fields=(("x", "float32"),))
    assert StorageSpec.from_dict(spec.to_dict()) == spec


def test_ring_invalidates_exactly_the_transitions_whose_observations_are_gone(tmp_path):
    rng = np.random.default_rng(0)
    capacity, slots = 9, 7
    storage = ReplayStorage(tmp_path, StorageSpec(capacity=capacity, height=H, width=W, obs_capacity=slots))
    obs_seq_of = {}  # global transition number → its observation's sequence number (brute force)
    live_before = set()
    invalidated = 0
    for t in range(60):
        if storage.counters.open_obs < 0 or rng.random() < 0.15:
            invalid = storage.start_episode(storage.encode_obs(*obs(storage.counters.obs_written)))
        else:
            invalid = []
        first = storage.counters.open_obs
        index, more = step(storage, storage.counters.obs_written, float(t), terminated=rng.random() < 0.3)
        invalid += more
        obs_seq_of[t] = first
        oldest = storage.counters.obs_written - slots
        live = {u % capacity for u, q in obs_seq_of.items() if q >= oldest and u > t - capacity}
        # Indices that were live, are not now, and were not simply overwritten by this step.
        expected = sorted((live_before - live) - {index})
        assert sorted(set(invalid) - {index}) == expected
        invalidated += len(expected)
        np.testing.assert_array_equal(np.flatnonzero(storage.is_live(np.arange(capacity))), sorted(live))
        for i in sorted(live):
            data = storage.read(np.array([i]), raw=True)
            u = max(u for u in obs_seq_of if u % capacity == i)
            np.testing.assert_array_equal(data["obs_color"][0], obs(obs_seq_of[u])[0])
            np.testing.assert_array_equal(data["next_obs_color"][0], obs(obs_seq_of[u] + 1)[0])
            assert data["rewards"][0] == u
        live_before = live
    assert invalidated >= 10  # the ring really wrapped past live transitions
    dead = sorted(set(range(capacity)) - live_before)
    assert dead
    with pytest.raises(RuntimeError, match="not stored"):
        storage.read(np.array(dead[:1]))


def test_rss_does_not_grow_with_capacity(tmp_path):
    spec_kwargs = {"height": 32, "width": 32}
    PrioritizedReplay(tmp_path / "warm", StorageSpec(capacity=100, **spec_kwargs)).close()  # imports, caches
    before = rss_bytes()
    capacity = 100_000
    replay = PrioritizedReplay(tmp_path / "big", StorageSpec(capacity=capacity, **spec_kwargs))
    color = np.zeros((32, 32, 3), np.uint8)
    depth = np.zeros((32, 32), np.float32)
    replay.start_episode(color, depth)
    for k in range(50):
        replay.add_step((0, 0, 0, 0), 0.0, color + k, depth, False, False)
    growth = rss_bytes() - before
    file_bytes = replay.spec.bytes_needed()
    assert file_bytes > 500e6  # the files really are big …
    tree_bytes = 32 * capacity
    print(f"RSS growth {growth / 1e6:.2f} MB, files {file_bytes / 1e6:.0f} MB")
    assert growth < tree_bytes + 8e6, f"RSS grew {growth / 1e6:.1f} MB for {file_bytes / 1e6:.0f} MB of files"
    replay.close()


def test_disk_space_error_names_directory_and_bytes(tmp_path, monkeypatch):
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**9, 10**9 - 12345, 12345))
    spec = StorageSpec(capacity=1000, height=32, width=32)
    target = tmp_path / "replay"
    with pytest.raises(InsufficientDiskSpaceError) as info:
        ReplayStorage(target, spec)
    message = str(info.value)
    assert str(target) in message and f"{spec.bytes_needed():,}" in message and "12,345" in message
    assert not target.exists()


def test_refuses_to_clobber_existing_files(tmp_path):
    spec = StorageSpec(capacity=2, height=2, width=2)
    ReplayStorage(tmp_path, spec).close()
    with pytest.raises(FileExistsError):
        ReplayStorage(tmp_path, spec)


def test_copy_files_copies_written_prefix_sparsely(tmp_path):
    spec = StorageSpec(capacity=1000, height=32, width=32)
    storage = ReplayStorage(tmp_path / "a", spec)
    storage.start_episode(storage.encode_obs(*obs(0, 32, 32)))
    for k in range(1, 4):
        record = storage.encode_step((0, 0, 0, 0), float(k), False, False, {})
        storage.add_step(record, storage.encode_obs(*obs(k, 32, 32)))
    storage.copy_files(tmp_path / "b")
    for name in ("obs_color.npy", "obs_depth.npy", "obs_seq.npy", "reward.npy"):
        a, b = np.load(tmp_path / "a" / name), np.load(tmp_path / "b" / name)
        np.testing.assert_array_equal(a, b)
    copy = os.stat(tmp_path / "b" / "obs_color.npy")
    assert copy.st_size == os.stat(tmp_path / "a" / "obs_color.npy").st_size
    assert copy.st_blocks * 512 < copy.st_size / 10  # only 4 of 1101 slots hold data
    with pytest.raises(FileExistsError):
        storage.copy_files(tmp_path / "b")
