"""Helpers shared by the tests that run the ``pushgrasp`` command line (on ``sys.path`` through pytest's
``pythonpath`` setting in pyproject.toml)."""

from __future__ import annotations

import subprocess
import sys

TINY_TRAINING = [
    "env.num_objects=2",
    "env.resolution=0.008",
    "env.max_actions=3",
    "network.rotations=4",
    "replay.capacity=64",
    "training.learning_starts=2",
    "training.checkpoint_every=4",
    "training.eval_every=0",
    "training.torch_threads=1",
]
"""Overrides that make a real training run take seconds: 56² heightmaps, 4 rotations, 2 objects."""


def pushgrasp(*args, check: bool = True, cwd=None) -> subprocess.CompletedProcess:
    """Run ``python -m pushgrasp ARGS`` as a user would; with ``check``, fail the test on a non-zero exit."""
    result = subprocess.run(
        [sys.executable, "-m", "pushgrasp", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )
    if check:
        assert result.returncode == 0, result.stderr[-3000:]
    return result
