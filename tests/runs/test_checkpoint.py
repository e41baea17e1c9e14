"""Checkpoint files: atomic writes, manifests and checksums, fallback past corrupt ones, SIGKILL mid-write."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from pushgrasp.replay import PrioritizedReplay, StorageSpec
from pushgrasp.runs.checkpoint import (
    MANIFEST_NAME,
    PAUSE_ENV,
    CheckpointError,
    checkpoint_name,
    data_end,
    latest_checkpoint,
    list_checkpoints,
    verify_checkpoint,
    write_checkpoint,
)


def _parts(value: int):
    def write_a(directory: Path) -> None:
        (directory / "a.json").write_text(json.dumps({"value": value}))

    def write_b(directory: Path) -> None:
        np.save(directory / "b.npy", np.arange(1000) * value)

    return {"a": write_a, "b": write_b}


def test_write_and_verify_round_trip(tmp_path):
    path = write_checkpoint(tmp_path, 5, _parts(5), metadata={"note": "hi"})
    assert path.name == checkpoint_name(5) == "ckpt-00000005"
    loaded = verify_checkpoint(path)
    assert loaded.iteration == 5 and loaded.metadata == {"note": "hi"}
    manifest = json.loads((path / MANIFEST_NAME).read_text())
    assert set(manifest["files"]) == {"a.json", "b.npy"}
    assert manifest["format"] == "pushgrasp.checkpoint/1" and "torch" in manifest["versions"]
    assert all(len(entry["sha256"]) == 64 for entry in manifest["files"].values())
    with pytest.raises(FileExistsError):
        write_checkpoint(tmp_path, 5, _parts(5))


def test_only_the_newest_are_kept_and_stale_temporaries_go(tmp_path):
    (tmp_path / ".tmp-ckpt-00000099-123").mkdir()
    for it in (1, 2, 3, 4, 5):
        write_checkpoint(tmp_path, it, _parts(it), keep=3)
    assert [it for it, _ in list_checkpoints(tmp_path)] == [5, 4, 3]
    assert not (tmp_path / ".tmp-ckpt-00000099-123").exists()


@pytest.mark.parametrize(
    ("damage", "reason"),
    [
        ("flip", "fails its sha256 check"),
        ("delete", "is missing"),
        ("truncate", "bytes, expected"),
        ("manifest", "unparsable"),
        ("no-manifest", "no manifest.json"),
    ],
)
def test_corrupt_newest_is_reported_and_the_previous_used(tmp_path, damage, reason):
    write_checkpoint(tmp_path, 1, _parts(1))
    newest = write_checkpoint(tmp_path, 2, _parts(2))
    target = newest / "b.npy"
    if damage == "flip":
        data = bytearray(target.read_bytes())
        data[-1] ^= 0xFF
        target.write_bytes(bytes(data))
    elif damage == "delete":
        target.unlink()
    elif damage == "truncate":
        target.write_bytes(target.read_bytes()[:-8])
    elif damage == "manifest":
        (newest / MANIFEST_NAME).write_text("{not json")
    else:
        (newest / MANIFEST_NAME).unlink()
    with pytest.raises(CheckpointError, match=reason):
        verify_checkpoint(newest)
    messages = []
    loaded = latest_checkpoint(tmp_path, report=messages.append)
    assert loaded is not None and loaded.iteration == 1
    assert len(messages) == 1 and str(newest) in messages[0] and reason in messages[0]


def test_rejecting_callback_falls_back_too(tmp_path):
    write_checkpoint(tmp_path, 1, _parts(1))
    write_checkpoint(tmp_path, 2, _parts(2))

    def usable(ckpt):
        if ckpt.iteration == 2:
            raise CheckpointError(ckpt.path, "cannot be parsed (test)")

    messages = []
    assert latest_checkpoint(tmp_path, report=messages.append, usable=usable).iteration == 1
    assert "ckpt-00000002" in messages[0]
    assert latest_checkpoint(tmp_path / "nothing-here") is None


def _replay_part(directory: Path, root: Path):
    replay = PrioritizedReplay(
        root / "live", StorageSpec(capacity=2000, height=32, width=32, num_rotations=4)
    )
    rng = np.random.default_rng(0)
    replay.start_episode(np.zeros((32, 32, 3), np.uint8), np.zeros((32, 32), np.float32))
    for t in range(5):
        replay.add_step(
            (0, 1, 2, 3), 0.5, np.full((32, 32, 3), t, np.uint8), np.zeros((32, 32), np.float32), False, False
        )
    return replay, rng


def test_sparse_replay_files_are_hashed_up_to_their_hole(tmp_path):
    replay, rng = _replay_part(tmp_path, tmp_path)
    path = write_checkpoint(tmp_path / "ckpts", 1, {"replay": lambda d: replay.save(d / "replay", rng=rng)})
    manifest = verify_checkpoint(path).manifest
    color = manifest["files"]["replay/obs_color.npy"]
    assert color["hashed_bytes"] < color["bytes"]  # the unwritten tail was not hashed …
    obs_color = path / "replay" / "obs_color.npy"
    assert data_end(obs_color) <= color["hashed_bytes"]
    with open(obs_color, "r+b") as handle:  # … but data written into it is caught
        handle.seek(color["bytes"] - 10)
        handle.write(b"x")
    with pytest.raises(CheckpointError, match="tail, which should be zeros"):
        verify_checkpoint(path)
    replay.close()


def test_a_dense_copy_of_a_sparse_checkpoint_still_verifies(tmp_path):
    replay, rng = _replay_part(tmp_path, tmp_path)
    path = write_checkpoint(tmp_path / "ckpts", 1, {"replay": lambda d: replay.save(d / "replay", rng=rng)})
    replay.close()
    copy = tmp_path / "copy" / path.name
    copy.mkdir(parents=True)
    for file in path.rglob("*"):  # byte by byte, holes become written zeros
        target = copy / file.relative_to(path)
        if file.is_dir():
            target.mkdir(parents=True, exist_ok=True)
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(file.read_bytes())
    assert data_end(copy / "replay" / "obs_color.npy") > data_end(path / "replay" / "obs_color.npy")
    verify_checkpoint(copy)


_WRITER = textwrap.dedent(
    """
    import os, sys
    from pathlib import Path
    import numpy as np
    from pushgrasp.replay import PrioritizedReplay, StorageSpec
    from pushgrasp.runs.checkpoint import PAUSE_ENV, write_checkpoint

    root, stage, flag = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    replay = PrioritizedReplay(root / "live", StorageSpec(capacity=500, height=32, width=32, num_rotations=4))
    rng = np.random.default_rng(0)
    replay.start_episode(np.zeros((32, 32, 3), np.uint8), np.zeros((32, 32), np.float32))

    def parts(it):
        def write_agent(d):
            np.save(d / "weights.npy", np.full(10_000, it, np.float32))
        def write_replay(d):
            replay.save(d / "replay", rng=rng)
        def write_trainer(d):
            (d / "trainer.json").write_text('{"iteration": %d}' % it)
        return {"agent": write_agent, "replay": write_replay, "trainer": write_trainer}

    for it in (1, 2):
        replay.add_step((0, 1, 2, 3), 0.5, np.full((32, 32, 3), it, np.uint8), np.zeros((32, 32), np.float32), False, False)
        if it == 2:
            os.environ[PAUSE_ENV] = f"{stage}:{flag}"  # pause only while writing the second one
        write_checkpoint(root / "checkpoints", it, parts(it))
    print("finished without pausing", flush=True)
    """
)


@pytest.mark.parametrize(
    ("stage", "expected"),
    [
        ("after:agent", 1),
        ("after:replay", 1),
        ("before-manifest", 1),
        ("before-rename", 1),
        ("after-rename", 2),
    ],
)
def test_sigkill_during_a_save_leaves_a_loadable_checkpoint(tmp_path, stage, expected):
    flag = tmp_path / "paused"
    env = {k: v for k, v in os.environ.items() if k != PAUSE_ENV}
    proc = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(tmp_path), stage, str(flag)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        for _ in range(600):  # ≤ 60 s for the writer to reach the hook
            if flag.exists() or proc.poll() is not None:
                break
            try:
                proc.wait(timeout=0.1)
            except subprocess.TimeoutExpired:
                pass
        assert flag.exists(), f"writer never paused: {proc.communicate()}"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    root = tmp_path / "checkpoints"
    half_written = [p for p in root.iterdir() if p.name.startswith(".tmp-")]
    assert bool(half_written) == (expected == 1)  # the kill did leave a partial write behind
    messages = []
    loaded = latest_checkpoint(root, report=messages.append)
    assert loaded is not None and loaded.iteration == expected and messages == []
    assert json.loads((loaded.path / "trainer.json").read_text()) == {"iteration": expected}
    replay = PrioritizedReplay.load(loaded.path / "replay", storage_dir=tmp_path / "restored")
    assert replay.num_added == expected
    replay.close()
    # the next write cleans up after the killed one
    write_checkpoint(root, 3, _parts(3))
    assert not [p for p in root.iterdir() if p.name.startswith(".tmp-")]
