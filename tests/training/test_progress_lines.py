"""Without a progress bar (a study's worker, ``--no-progress``) a training still says where it is: a line at
the checkpoints that close each tenth of the run, with the recent grasp success and the pace."""

import re

from cli_helpers import TINY_TRAINING
from pushgrasp.config.presets import make_config
from pushgrasp.training.loop import train


def test_a_training_without_a_bar_says_its_progress_at_checkpoints(tmp_path):
    overrides = [*TINY_TRAINING, "training.checkpoint_every=2", "training.torch_threads=1"]
    config = make_config("fast", overrides=overrides, iterations=6, seed=1)
    notes: list[str] = []
    train(config, tmp_path / "run", progress=False, report=notes.append)
    lines = [n for n in notes if "iteration" in n and "to go" in n]
    assert [re.search(r"iteration (\d+) of 6", line).group(1) for line in lines] == ["2", "4", "6"]
    assert lines[-1].startswith("run: iteration 6 of 6, grasp success ") and "about 0 min to go" in lines[-1]
    assert re.search(r"over the last 6 iterations, \d+\.\d\d s an iteration", lines[-1])

    bar: list[str] = []  # with the bar, no such lines: the bar says it
    train(config, tmp_path / "bar", progress=True, report=bar.append)
    assert not [n for n in bar if "to go" in n]
