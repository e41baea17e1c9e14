"""PyBullet imported without its banner: its C extension prints its build time on stderr when it is imported,
a line every command — and every worker process a command spawns — would otherwise start with."""

from __future__ import annotations

import os
import sys

__all__ = ["import_pybullet_quietly"]


def import_pybullet_quietly() -> None:
    """Import PyBullet with this process's stderr closed to it (a no-op once it is imported)."""
    if "pybullet" in sys.modules:
        return
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # no real stderr (a notebook, an IDE): nothing to hide
        return
    sys.stderr.flush()
    saved, devnull = os.dup(fd), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        import pybullet  # noqa: F401
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)
