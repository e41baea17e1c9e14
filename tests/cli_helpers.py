"""Helpers shared by the tests that run the ``pushgrasp`` command line (importable through pytest's
``pythonpath`` setting in pyproject.toml): one way to run the command, and the tiny training configs.

Every test that trains starts from :data:`TINY_TRAINING`; a test that needs another value for a key takes a
named variant below (whose docstring says why) or :func:`tiny_training` with the change inline and a comment.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Mapping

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
"""Overrides that make a real training run take seconds: 56² heightmaps, 4 rotations, 2 objects, episodes of
at most 3 actions; learning from the 2nd transition on, a checkpoint every 4 iterations, no evaluations."""


def tiny_training(*changes: str) -> list[str]:
    """:data:`TINY_TRAINING` with each ``key=value`` of ``changes`` replacing that key's entry (or appended
    when the key is not there), so every key is set once."""
    keys = [change.partition("=")[0] for change in changes]
    kept = [entry for entry in TINY_TRAINING if entry.partition("=")[0] not in keys]
    return [*kept, *changes]


SMOKE_TRAINING = tiny_training(
    "training.learning_starts=10",
    "training.checkpoint_every=15",
    "training.eval_every=15",
    "training.eval_episodes=1",
    "training.eval_max_actions=2",
)
"""For the 30-iteration smoke run of ``pushgrasp train``: learning starts with the 10th transition, so the
first 9 log rows have no loss and 21 gradient steps follow (the test counts them); a checkpoint and an
in-training evaluation (one episode of ≤ 2 actions) at iteration 15, so the run writes both of each."""

RESUME_CHECKPOINT_EVERY = 5
"""K of the exact-resume tests: odd against episodes of ≤ 3 actions, so the checkpoint falls inside one, and
past learning's start (the 2nd transition), so the resumed run continues a learner that has taken steps."""

RESUME_TRAINING = tiny_training(
    f"training.checkpoint_every={RESUME_CHECKPOINT_EVERY}",
    # ε and the learning rate relative to the run length would stretch when a run of K is resumed to 2K:
    # a fixed ε ramp and a constant rate here.
    "agent.epsilon_decay_fraction=none",
    "agent.lr_end=none",
)
"""For runs of K iterations resumed to 2K that must equal a straight 2K run (K =
:data:`RESUME_CHECKPOINT_EVERY`)."""


def pushgrasp_command(*args) -> list[str]:
    """The argv of ``python -m pushgrasp ARGS`` (for :class:`subprocess.Popen`; :func:`pushgrasp` runs it)."""
    return [sys.executable, "-m", "pushgrasp", *map(str, args)]


def pushgrasp(
    *args,
    check: bool = True,
    cwd=None,
    env: Mapping[str, str] | None = None,
    timeout: float = 300,
) -> subprocess.CompletedProcess:
    """Run ``python -m pushgrasp ARGS`` as a user would (in ``cwd``, with ``env`` for the environment when
    given); with ``check``, fail the test on a non-zero exit, showing the end of stderr."""
    result = subprocess.run(
        pushgrasp_command(*args),
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env=None if env is None else dict(env),
    )
    if check:
        assert result.returncode == 0, result.stderr[-3000:]
    return result


WALL_TIME_KEYS = ("wall_seconds", "wall_seconds_per_object", "wall_grasps_per_hour")


def without_wall_times(tree):
    """A result document (``pushgrasp evaluate --out``) without its wall times: what a parallel evaluation
    must reproduce exactly."""
    if isinstance(tree, dict):
        return {k: without_wall_times(v) for k, v in tree.items() if k not in WALL_TIME_KEYS}
    if isinstance(tree, list):
        return [without_wall_times(v) for v in tree]
    return tree
