"""A run directory's config on resume: what may change (how long, on how many threads) and what may not."""

from dataclasses import replace

import pytest

from pushgrasp.config.presets import make_config
from pushgrasp.config.schema import config_to_dict, save_config
from pushgrasp.runs.directory import RESUMABLE_TRAINING_FIELDS, ResumeError, RunPaths, config_diff
from pushgrasp.training.resume import resolve_learned_config


def _saved_run(tmp_path):
    saved = make_config("fast", overrides=["training.torch_threads=1"], iterations=2000)
    paths = RunPaths(tmp_path)
    save_config(saved, paths.config)
    return saved, paths


def test_resume_takes_the_new_iteration_count_and_thread_count(tmp_path):
    saved, paths = _saved_run(tmp_path)
    asked = make_config("fast", overrides=["training.torch_threads=2"], iterations=4000)
    resumed = resolve_learned_config(asked, paths, resume=True)
    assert resumed.training.iterations == 4000 and resumed.training.torch_threads == 2
    # everything else is the saved run's
    assert resumed == replace(saved, training=replace(saved.training, iterations=4000, torch_threads=2))
    assert set(RESUMABLE_TRAINING_FIELDS) == {"iterations", "torch_threads"}


def test_resume_refuses_any_other_change_naming_it(tmp_path):
    _, paths = _saved_run(tmp_path)
    asked = make_config("fast", overrides=["training.torch_threads=2", "agent.gamma=0.9"], iterations=2000)
    with pytest.raises(ResumeError, match=r"agent\.gamma: 0\.5 → 0\.9") as error:
        resolve_learned_config(asked, paths, resume=True)
    assert "torch_threads" not in str(error.value).split("differs:")[1]


def test_config_diff_ignores_only_the_resumable_fields():
    a = make_config("fast", iterations=10)
    b = replace(a, training=replace(a.training, iterations=20, torch_threads=3, seed=9))
    assert config_diff(config_to_dict(a), config_to_dict(b)) == ["training.seed: 0 → 9"]


def test_the_serial_loop_refuses_a_config_for_ray(tmp_path):
    from pushgrasp.training.loop import train

    config = make_config("fast", overrides=["distributed.actors=2"], iterations=4)
    with pytest.raises(ValueError, match="train it on Ray"):
        train(config, tmp_path / "run", progress=False)
    assert not (tmp_path / "run" / "config.json").exists()
