"""Fixtures shared across test folders."""

import pytest

from cli_helpers import TINY_TRAINING, pushgrasp


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory):
    """A 4-iteration training run of the real trainer (fast preset, seed 1): 56² heightmaps, 4 rotations.
    Shared read-only by the tests that evaluate and export checkpoints."""
    run = tmp_path_factory.mktemp("train") / "run"
    pushgrasp(
        "train", "--run-dir", run, "--iterations", "4", "--no-progress", "--preset", "fast", "--seed", "1",
        "--set", *TINY_TRAINING,
    )  # fmt: skip
    return run
