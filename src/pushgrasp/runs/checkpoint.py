"""Self-describing, atomically written training checkpoints with a checksum manifest.

Layout of a run directory's ``checkpoints/``::

    ckpt-00000200/              one complete checkpoint (the number is the iteration it resumes from)
        manifest.json           format, iteration, versions, caller's metadata, sha256 + size of every file
        <files written by the caller's parts>   (e.g. state.pt, trainer.json, replay/…)
    .tmp-ckpt-00000300-<pid>/   a checkpoint being written (removed on the next write or load)

Writing (``write_checkpoint``): every part is written into a temporary directory next to the final one,
each file is fsynced, its sha256 recorded (of the bytes before a sparse file's trailing hole, which the
replay's memory-mapped files have; on loading, the tail is checked to be zeros instead of hashing
gigabytes of them); ``manifest.json`` is written last (fsynced), the temporary
directory is renamed onto its final name with ``os.replace`` and the parent directory fsynced. A process
killed at any point leaves either the previous checkpoints untouched or the new one complete; only the
newest ``keep`` complete checkpoints are kept.

Loading (``latest_checkpoint``): checkpoints are tried newest first; one with a missing or unparsable
manifest, a missing file, or a size or checksum mismatch is reported by path (``report``, default stderr)
and the previous one is tried.

Test hook: with ``PUSHGRASP_CHECKPOINT_PAUSE=STAGE:FLAGFILE`` in the environment, the writer creates
``FLAGFILE`` at the stage named ``STAGE`` (``after:<part>``, ``before-manifest``, ``before-rename``,
``after-rename``) and
then waits (a bounded number of short sleeps), so a test can SIGKILL it mid-write.
"""

from __future__ import annotations

import datetime as _dt
import errno
import hashlib
import json
import os
import platform
import re
import shutil
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pushgrasp.io import fsync_path

__all__ = [
    "CHECKPOINT_FORMAT",
    "MANIFEST_NAME",
    "CheckpointError",
    "CheckpointWriteError",
    "LoadedCheckpoint",
    "checkpoint_name",
    "data_end",
    "latest_checkpoint",
    "list_checkpoints",
    "remove_stale_temporaries",
    "set_aside",
    "sha256_file",
    "verify_checkpoint",
    "write_checkpoint",
]

CHECKPOINT_FORMAT = "pushgrasp.checkpoint/1"
"""Bumped when the layout changes incompatibly; ``verify_checkpoint`` refuses other formats."""
MANIFEST_NAME = "manifest.json"
PAUSE_ENV = "PUSHGRASP_CHECKPOINT_PAUSE"
_NAME = re.compile(r"^ckpt-(\d{8,})$")
_TMP_PREFIX = ".tmp-"
_HASH_CHUNK = 8 << 20
_PAUSE_SLEEPS = 600  # × 0.1 s: a paused writer gives up after a minute, so a broken test cannot hang CI


class CheckpointError(Exception):
    """A checkpoint that cannot be used; ``path`` says which, ``reason`` why."""

    def __init__(self, path: Path, reason: str) -> None:
        super().__init__(f"checkpoint {str(path)!r} is unusable: {reason}")
        self.path = path
        self.reason = reason


class CheckpointWriteError(RuntimeError):
    """A checkpoint could not be written (a full disk, an unwritable directory); nothing of it was kept."""


@dataclass(frozen=True)
class LoadedCheckpoint:
    """A verified checkpoint: its directory, iteration and manifest."""

    path: Path
    iteration: int
    manifest: dict[str, Any]

    @property
    def metadata(self) -> dict[str, Any]:
        """What the writer passed as ``metadata``."""
        return self.manifest.get("metadata", {})


def checkpoint_name(iteration: int) -> str:
    """``ckpt-00000200`` for iteration 200 (zero-padded so names sort like numbers)."""
    if isinstance(iteration, bool) or not isinstance(iteration, int) or iteration < 0:
        raise ValueError(f"iteration must be an integer >= 0, got {iteration!r}")
    return f"ckpt-{iteration:08d}"


def data_end(path: Path) -> int:
    """Offset after the last byte of ``path`` that is not in a hole (sparse tail); the size if the file
    system cannot tell (no ``SEEK_DATA``)."""
    size = path.stat().st_size
    if not hasattr(os, "SEEK_DATA"):
        return size
    fd = os.open(path, os.O_RDONLY)
    try:
        end = offset = 0
        while offset < size:  # each pass moves past one data extent, so this ends
            try:
                start = os.lseek(fd, offset, os.SEEK_DATA)
            except OSError as error:
                if error.errno == errno.ENXIO:  # no data after offset
                    break
                return size  # SEEK_DATA unsupported here: treat everything as data
            offset = end = os.lseek(fd, start, os.SEEK_HOLE)
        return min(end, size)
    finally:
        os.close(fd)


def _zero_beyond(path: Path, start: int) -> bool:
    """Whether every byte of ``path`` from ``start`` on is zero; reads only the data extents (holes are
    zeros), so a sparse tail costs nothing and a densely copied one (``cp`` without ``--sparse``) is read."""
    size = path.stat().st_size
    with open(path, "rb") as handle:
        fd = handle.fileno()
        offset = start
        while offset < size:  # each pass moves past one data extent
            try:
                begin = os.lseek(fd, offset, os.SEEK_DATA) if hasattr(os, "SEEK_DATA") else offset
                end = os.lseek(fd, begin, os.SEEK_HOLE) if hasattr(os, "SEEK_HOLE") else size
            except OSError as error:
                if error.errno == errno.ENXIO:
                    return True
                begin, end = offset, size
            handle.seek(begin)
            remaining = end - begin
            while remaining > 0 and (chunk := handle.read(min(_HASH_CHUNK, remaining))):
                if chunk.count(0) != len(chunk):
                    return False
                remaining -= len(chunk)
            offset = end
    return True


def sha256_file(path: Path, length: int | None = None) -> str:
    """Hex sha256 of the first ``length`` bytes of a file (default all)."""
    digest = hashlib.sha256()
    remaining = path.stat().st_size if length is None else length
    with open(path, "rb") as handle:
        while remaining > 0 and (chunk := handle.read(min(_HASH_CHUNK, remaining))):
            digest.update(chunk)
            remaining -= len(chunk)
    return digest.hexdigest()


def _pause_if_asked(stage: str) -> None:
    """The test hook: announce ``stage`` through a flag file and wait to be killed."""
    wanted = os.environ.get(PAUSE_ENV)
    if not wanted:
        return
    name, _, flag = wanted.rpartition(":")
    if name != stage:
        return
    Path(flag).write_text(f"{os.getpid()} {stage}\n")
    for _ in range(_PAUSE_SLEEPS):
        time.sleep(0.1)


def _files_under(directory: Path) -> list[Path]:
    return sorted(p for p in directory.rglob("*") if p.is_file())


def list_checkpoints(root: str | os.PathLike[str]) -> list[tuple[int, Path]]:
    """Complete-looking checkpoint directories under ``root``, newest (highest iteration) first."""
    root = Path(root)
    if not root.is_dir():
        return []
    found = []
    for entry in root.iterdir():
        match = _NAME.match(entry.name)
        if match and entry.is_dir():
            found.append((int(match.group(1)), entry))
    return sorted(found, reverse=True)


def remove_stale_temporaries(root: str | os.PathLike[str]) -> list[Path]:
    """Delete half-written checkpoints left by a killed writer; returns what was removed."""
    root = Path(root)
    if not root.is_dir():
        return []
    stale = [p for p in root.iterdir() if p.name.startswith(_TMP_PREFIX)]
    for path in stale:
        shutil.rmtree(path, ignore_errors=True)
    return stale


def write_checkpoint(
    root: str | os.PathLike[str],
    iteration: int,
    parts: Mapping[str, Callable[[Path], None]],
    metadata: Mapping[str, Any] | None = None,
    keep: int = 3,
) -> Path:
    """Write checkpoint ``iteration`` under ``root`` atomically and return its directory.

    ``parts`` maps a name to a function that writes that part's file(s) into the directory it is given
    (file names are the function's choice; they must not be ``manifest.json``). ``metadata`` (JSON-able) is
    stored in the manifest. Afterwards only the newest ``keep`` (≥ 1) checkpoints remain.
    """
    if isinstance(keep, bool) or not isinstance(keep, int) or keep < 1:
        raise ValueError(f"keep must be an integer >= 1, got {keep!r}")
    root = Path(root)
    final = root / checkpoint_name(iteration)
    if final.exists():
        raise FileExistsError(f"checkpoint {str(final)!r} already exists")
    metadata = dict(metadata or {})
    json.dumps(metadata)  # fail before writing anything if it is not JSON-able
    root.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(root)
    tmp = root / f"{_TMP_PREFIX}{final.name}-{os.getpid()}"
    tmp.mkdir()
    try:
        for name, write in parts.items():
            write(tmp)
            _pause_if_asked(f"after:{name}")
        if (tmp / MANIFEST_NAME).exists():
            raise ValueError(f"a part wrote {MANIFEST_NAME!r}, which is reserved for the manifest")
        files = {}
        for path in _files_under(tmp):
            fsync_path(path)  # the data must be on disk before the manifest vouches for it
            hashed = data_end(path)
            files[path.relative_to(tmp).as_posix()] = {
                "sha256": sha256_file(path, hashed),
                "bytes": path.stat().st_size,
                "hashed_bytes": hashed,
            }
        for directory in sorted({p.parent for p in _files_under(tmp)} | {tmp}, reverse=True):
            fsync_path(directory)
        _pause_if_asked("before-manifest")
        manifest = {
            "format": CHECKPOINT_FORMAT,
            "iteration": iteration,
            "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "versions": _versions(),
            "metadata": metadata,
            "files": files,
        }
        manifest_path = tmp / MANIFEST_NAME
        with open(manifest_path, "w") as handle:
            json.dump(manifest, handle, indent=1, sort_keys=True)
            handle.flush()
            os.fsync(handle.fileno())
        fsync_path(tmp)
        _pause_if_asked("before-rename")
        os.replace(tmp, final)
        fsync_path(root)
        _pause_if_asked("after-rename")
    except (OSError, RuntimeError) as error:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(error, RuntimeError) and "writ" not in str(error):
            raise  # not a failed write: a bug, shown as such
        # torch.save reports a full disk as a RuntimeError ("file write failed")
        raise CheckpointWriteError(
            f"cannot write checkpoint {final.name} in {str(root)!r}: {error}; the unfinished one was removed and "
            "the earlier checkpoints are kept (free some disk space, then --resume)"
        ) from error
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    for _, old in list_checkpoints(root)[keep:]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def verify_checkpoint(path: str | os.PathLike[str], check_hashes: bool = True) -> LoadedCheckpoint:
    """Check a checkpoint's manifest and files; raise :class:`CheckpointError` naming what is wrong."""
    path = Path(path)
    manifest_path = path / MANIFEST_NAME
    if not manifest_path.is_file():
        raise CheckpointError(path, f"no {MANIFEST_NAME}")
    try:
        manifest = json.loads(manifest_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CheckpointError(path, f"{MANIFEST_NAME} is unparsable ({error})") from error
    if not isinstance(manifest, dict) or not isinstance(manifest.get("files"), dict):
        raise CheckpointError(path, f"{MANIFEST_NAME} has no file table")
    if manifest.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(path, f"format {manifest.get('format')!r}, expected {CHECKPOINT_FORMAT!r}")
    iteration = manifest.get("iteration")
    match = _NAME.match(path.name)
    if not isinstance(iteration, int) or (match and int(match.group(1)) != iteration):
        raise CheckpointError(path, f"manifest iteration {iteration!r} does not match the directory name")
    for relative, entry in sorted(manifest["files"].items()):
        file = path / relative
        if not file.is_file():
            raise CheckpointError(path, f"file {relative!r} is missing")
        try:
            size, digest = int(entry["bytes"]), str(entry["sha256"])
            hashed = int(entry.get("hashed_bytes", size))
        except (KeyError, TypeError, ValueError) as error:
            raise CheckpointError(path, f"manifest entry for {relative!r} is malformed") from error
        if file.stat().st_size != size:
            raise CheckpointError(path, f"file {relative!r} has {file.stat().st_size} bytes, expected {size}")
        if not check_hashes:
            continue
        if hashed < size and not _zero_beyond(file, hashed):
            raise CheckpointError(path, f"file {relative!r} has data in its tail, which should be zeros")
        if sha256_file(file, hashed) != digest:
            raise CheckpointError(path, f"file {relative!r} fails its sha256 check")
    return LoadedCheckpoint(path=path, iteration=iteration, manifest=manifest)


def set_aside(path: str | os.PathLike[str]) -> Path:
    """Rename an unusable checkpoint to ``<name>.unusable[-N]`` (kept for inspection, never loaded or
    counted again), so the run can write that iteration's checkpoint anew."""
    path = Path(path)
    target = path.with_name(f"{path.name}.unusable")
    for n in range(1, 1000):
        if not target.exists():
            break
        target = path.with_name(f"{path.name}.unusable-{n}")
    os.replace(path, target)
    return target


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def latest_checkpoint(
    root: str | os.PathLike[str],
    report: Callable[[str], None] = _stderr,
    usable: Callable[[LoadedCheckpoint], None] | None = None,
) -> LoadedCheckpoint | None:
    """The newest checkpoint under ``root`` that verifies, or ``None`` if there is none.

    Each unusable newer one is reported by path through ``report``. ``usable``, if given, is called on each
    verified candidate and may raise :class:`CheckpointError` (e.g. when a file does not parse) to reject it.
    """
    for _, path in list_checkpoints(root):
        try:
            loaded = verify_checkpoint(path)
            if usable is not None:
                usable(loaded)
        except CheckpointError as error:
            report(f"pushgrasp: {error}; trying the previous checkpoint")
            continue
        return loaded
    return None


def _versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for module in ("pushgrasp", "torch", "numpy"):
        mod = sys.modules.get(module)
        version = getattr(mod, "__version__", None) if mod else None
        if version is None and module == "pushgrasp":
            try:
                from importlib.metadata import version as _dist_version

                version = _dist_version("pushgrasp")
            except Exception:  # an uninstalled source tree has no distribution metadata
                version = "unknown"
        versions[module] = str(version)
    return versions
