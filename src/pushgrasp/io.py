"""Files that are never half-written, and one process per directory: the package's only home for both.

Every result, log, checkpoint part, picture and GIF is written through :func:`atomic_write` (or a helper
built on it): a temporary file beside the target, flushed and fsynced, renamed onto the target with
``os.replace``, and the directory fsynced so that the rename survives a power cut. The temporary file is
opened with :func:`open`, so the result has the permissions the user's umask gives any new file (``0644``
under the usual ``022``) — :func:`tempfile.mkstemp` would leave ``0600``, a file colleagues cannot read.

:func:`exclusive_lock` holds an ``flock`` on a lock file for a block of work and raises the caller's error
when another process holds it (two trainers in one run directory would interleave rows and checkpoints).
:func:`check_writable` lets a command refuse an output path before it spends minutes on the work.
:func:`interrupts_deferred` holds Ctrl-C back until a block of writes (a checkpoint) is done.
"""

from __future__ import annotations

import datetime
import fcntl
import json
import os
import platform
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np

INTERRUPTED = 130
"""A command's exit status after Ctrl-C (128 + SIGINT), once what it was writing is saved."""
_STOPS = (signal.SIGINT, signal.SIGTERM)


def _temporary(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def fsync_path(path: str | os.PathLike[str]) -> None:
    """``fsync`` a file or a directory (a directory's, so that a rename in it survives a power cut)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _replace_atomically(path: str | os.PathLike[str], fill: Callable[[Path], Any]) -> Path:
    """``fill(tmp)`` writes a temporary file beside ``path`` (parents created); it is fsynced and renamed onto
    ``path``, and the directory fsynced. On any error the target is untouched and the temporary removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary(path)
    try:
        fill(tmp)
        with open(tmp, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
        fsync_path(path.parent)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def atomic_write(path: str | os.PathLike[str], write: Callable[[IO[bytes]], Any]) -> Path:
    """Call ``write(handle)`` on a temporary binary file beside ``path`` and put it in place atomically."""

    def fill(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            write(handle)

    return _replace_atomically(path, fill)


def atomic_save(path: str | os.PathLike[str], save: Callable[[str], Any]) -> Path:
    """Like :func:`atomic_write` for libraries that write to a file name (``PIL.Image.save``,
    ``Figure.savefig``; pass the format explicitly, the temporary name has no image suffix)."""
    return _replace_atomically(path, lambda tmp: save(str(tmp)))


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """``text`` (UTF-8) to ``path`` atomically."""
    data = text.encode("utf-8")
    return atomic_write(path, lambda handle: handle.write(data))


def atomic_write_json(path: str | os.PathLike[str], document: Any, *, allow_nan: bool = True) -> Path:
    """``document`` as indented JSON to ``path`` atomically (``allow_nan=False``: refuse NaN/inf, which
    strict JSON readers such as ``jq`` reject)."""
    return atomic_write_text(path, json.dumps(document, indent=2, allow_nan=allow_nan) + "\n")


def atomic_write_npy(path: str | os.PathLike[str], array: np.ndarray) -> Path:
    """``np.save`` to ``path`` atomically (no pickles)."""
    return atomic_write(path, lambda handle: np.save(handle, array, allow_pickle=False))


@contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Ctrl-C (SIGINT) and SIGTERM during the block take effect when it ends: a ``KeyboardInterrupt`` raised
    inside ``torch.save``'s writer comes out as an opaque ``RuntimeError`` (and a half-written part), so a
    checkpoint is written whole first. Outside the main thread (where no signal handler can be set) a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: caught.append(signum)) for sig in _STOPS}
    try:
        yield
    finally:  # None: a handler not set from Python, which cannot be put back; the default is the nearest
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
    if caught:
        handler = previous[caught[0]]
        if callable(handler):
            handler(caught[0], None)  # Python's SIGINT handler (or terminate_as_interrupt's) raises here
        elif handler in (None, signal.SIG_DFL):
            signal.raise_signal(caught[0])  # the default action, now that the block is done


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C's ``KeyboardInterrupt`` would be, so a stop is handled as one."""


TERMINATED = 128 + signal.SIGTERM
"""A command's exit status after SIGTERM, once what it was writing is saved."""


@contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM (``kill``, a scheduler's stop) raises :class:`Terminated` in the block, so it stops as Ctrl-C
    does — where it was, its checkpoints whole, saying how to resume — rather than silently. Outside the main
    thread a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: Any) -> None:
        raise Terminated(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


@contextmanager
def exclusive_lock(path: str | os.PathLike[str], busy: Callable[[], Exception]) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``path`` (created, parents too) for the block; raise ``busy()`` at
    once if another process holds it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise busy() from None
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def check_writable(path: str | os.PathLike[str], what: str, directory: bool = False) -> Path:
    """Raise ``ValueError`` naming ``what`` unless ``path`` (a file, or with ``directory`` a folder) can be
    created or replaced: its nearest existing ancestor must be a writable directory, and an existing
    ``path`` must be of the right kind. Nothing is created."""
    path = Path(path)
    if path.exists():
        if directory and not path.is_dir():
            raise ValueError(f"{what} {str(path)!r} exists and is not a directory")
        if not directory and path.is_dir():
            raise ValueError(f"{what} {str(path)!r} is a directory, expected a file path")
    parent = path if directory and path.is_dir() else path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{what} {str(path)!r}: {str(parent)!r} is a file, so the path cannot be created")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{what} {str(path)!r}: directory {str(parent)!r} is not writable")
    return path


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict[str, Any]:
    """The machine a record is made on: platform, Python, processor, load, CPUs and the UTC date."""
    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "processor": _cpu_model(),
        "load_average_1min": os.getloadavg()[0],
        "cpus": os.cpu_count(),
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d"),
    }
