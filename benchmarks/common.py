"""Shared helpers for the benchmarks: machine description, timing, atomic JSON output."""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from pushgrasp.io import atomic_write_json, machine


def time_calls(fn: Callable[[], object], repeats: int) -> dict:
    """Wall seconds of ``repeats`` calls: mean, median, min."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return {
        "mean_s": statistics.fmean(times),
        "median_s": statistics.median(times),
        "min_s": min(times),
        "n": repeats,
    }


def write_json(path: str | Path, payload: dict) -> Path:
    """Write ``payload`` to ``path`` atomically."""
    return atomic_write_json(path, payload)


def write_report(path: str | Path, **fields: object) -> Path:
    """A diagnostic's JSON: the machine and the command that made it, then ``fields``, written atomically."""
    return write_json(path, {"machine": machine(), "command": " ".join(sys.argv), **fields})


def pushgrasp(*args: object) -> float:
    """Run ``python -m pushgrasp ARGS``; its wall seconds (fails loudly, with its stderr, on an error)."""
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "pushgrasp", *map(str, args)], capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise SystemExit(f"pushgrasp {' '.join(map(str, args))} failed:\n{done.stderr[-3000:]}")
    return time.perf_counter() - start
