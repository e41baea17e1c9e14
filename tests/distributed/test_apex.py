"""Ape-X on a real local Ray: actors act, the learner learns at the serial replay ratio, logs, checkpoints,
survives an actor killed mid-run, and resumes with the actors continuing their episodes."""

import threading
import time

import pytest

from cli_helpers import TINY_TRAINING, pushgrasp
from pushgrasp.config.presets import make_config
from pushgrasp.distributed import RayOptions
from pushgrasp.distributed.apex import actor_name, train_distributed
from pushgrasp.runs.logs import read_csv_rows

pytestmark = pytest.mark.slow  # real actor processes and training runs


def _config(iterations, actors=2, *changes):
    return make_config(
        "fast",
        overrides=[*TINY_TRAINING, f"distributed.actors={actors}", *changes],
        iterations=iterations,
        seed=1,
    )


def test_two_actors_feed_one_learner_at_the_serial_replay_ratio(ray_local, tmp_path):
    # long enough that the actor whose process starts second delivers too (chunks go to whoever is ready)
    n = 60
    config = _config(n)
    result = train_distributed(config, tmp_path / "run", ray=RayOptions(workers=2), progress=False)
    rows = read_csv_rows(tmp_path / "run" / "log.csv")
    assert [int(r["iteration"]) for r in rows] == list(range(n))
    # actor i plays episodes i, i + 2, …: both actors' episodes are in the log
    assert {int(r["episode"]) % 2 for r in rows} == {0, 1}
    # one gradient step per environment step from learning_starts on, as the serial loop takes
    starts = config.training.learning_starts
    assert int(rows[-1]["gradient_steps"]) == n - starts + 1
    assert result.iterations == n and result.actor_restarts == 0 and result.lost_transitions == 0
    assert result.last_checkpoint.name == f"ckpt-{n:08d}"
    ended = [r for r in rows if r["terminated"] == "1" or r["truncated"] == "1"]
    assert ended and all(r["episode_value_error"] != "" for r in ended)


def test_a_killed_actor_is_restarted_and_the_run_goes_on(ray_local, tmp_path):
    run_dir = tmp_path / "run"
    # long enough to outlast the kill: at 24 iterations a busy machine finished the run before the death
    # reached the learner (0 restarts counted)
    n = 60
    config = _config(n, 2, "distributed.max_restarts=2")
    killed = []

    def kill_when_running():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if (run_dir / "log.csv").exists() and len(read_csv_rows(run_dir / "log.csv")) >= 4:
                handle = ray_local.get_actor(actor_name(run_dir, 0, 0))
                ray_local.kill(handle, no_restart=False)
                killed.append(True)
                return
            time.sleep(0.2)

    killer = threading.Thread(target=kill_when_running, daemon=True)
    killer.start()
    notes = []
    result = train_distributed(
        config, run_dir, ray=RayOptions(workers=2), progress=False, report=notes.append
    )
    killer.join()
    assert killed
    # one death, one restart: the tasks that fail while it restarts are not counted as more deaths
    assert result.iterations == n and result.actor_restarts == 1
    assert result.lost_transitions == config.distributed.chunk_steps
    assert sum("actor 0 died" in note for note in notes) == 1
    assert len(read_csv_rows(run_dir / "log.csv")) == n


def test_resume_continues_the_learner_and_the_actors_episodes(ray_local, tmp_path):
    run_dir = tmp_path / "run"
    train_distributed(_config(8, 1), run_dir, ray=RayOptions(workers=1), progress=False)
    before = {int(r["episode"]) for r in read_csv_rows(run_dir / "log.csv")}
    result = train_distributed(
        _config(12, 1), run_dir, ray=RayOptions(workers=1), resume=True, progress=False
    )
    assert result.resumed_from == 8 and result.iterations == 12
    rows = read_csv_rows(run_dir / "log.csv")
    assert [int(r["iteration"]) for r in rows] == list(range(12))
    after = {int(r["episode"]) for r in rows[8:]}
    assert min(after) > max(before)  # no scene played twice: the actor went on from its next episode


def test_bad_requests_are_refused_before_work(ray_local, tmp_path):
    with pytest.raises(ValueError, match=r"distributed\.actors must be >= 1"):
        train_distributed(_config(4, 0), tmp_path / "a", ray=RayOptions(workers=1))
    with pytest.raises(ValueError, match="3 workers × 1 CPU need 3 CPUs, but Ray reports 2"):
        train_distributed(_config(4, 3), tmp_path / "b", ray=RayOptions(workers=3))
    assert not (tmp_path / "b").exists()  # refused before the run directory was made


def test_cli_refusals_name_the_problem(tmp_path):
    rule = pushgrasp(
        "train", "--agent", "heuristic", "--workers", "2", "--run-dir", tmp_path / "h", check=False
    )
    assert rule.returncode == 2 and "rule agent" in rule.stderr
    address = pushgrasp("train", "--ray-address", "auto", "--run-dir", tmp_path / "r", check=False)
    assert address.returncode == 2 and "--ray-address needs --workers" in address.stderr
