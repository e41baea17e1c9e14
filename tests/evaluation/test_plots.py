"""Training-log reading, the rolling grasp success, Table 5, the PNGs, and Q-map pictures."""

import csv
import gzip
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pushgrasp.agents.policy import Action
from pushgrasp.agents.rollout import EpisodeStats
from pushgrasp.evaluation import plots
from pushgrasp.evaluation.qmaps import KEY_PIXELS, best_rotation, qmap_picture, save_qmap_picture
from pushgrasp.evaluation.report import build_result, load_result, markdown_table
from pushgrasp.io import atomic_write_json

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
OLD_RESULT = (
    Path(__file__).resolve().parents[2]
    / "benchmarks"
    / "results"
    / "learning-holds"
    / "heuristic-clutter.json"
)


def _write_log(path, rows, header=("iteration", "episode", "primitive", "grasp_success", "reward")):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)
    return path


def _synthetic_run(directory, iterations=600, skill=0.9, seed=0):
    """A run whose grasp success rises linearly to ``skill`` over the first half."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(iterations):
        primitive = "grasp" if rng.random() < 0.7 else "push"
        success = int(primitive == "grasp" and rng.random() < skill * min(1.0, 2 * i / iterations))
        rows.append([i, i // 10, primitive, success, 1.0 if success else -0.01])
    return _write_log(directory / "log.csv", rows)


def _assert_png(path):
    data = path.read_bytes()
    assert len(data) > 1000 and data.startswith(PNG_SIGNATURE)
    with Image.open(path) as image:
        assert image.width > 100 and image.height > 100


def test_rolling_grasp_success_by_hand():
    primitive = np.array([1, 0, 1, 1, 0, 1, 1])
    success = np.array([1, 0, 0, 1, 0, 1, 1], dtype=float)
    # window 2, default: successes among the last min(n, 2) grasps up to each row, over min(n, 2)
    rate = plots.rolling_grasp_success(primitive, success, window=2)
    np.testing.assert_allclose(rate, [100, 100, 50, 50, 50, 100, 100])
    # VPG's plot.py: over 2 always, so the first grasp, a success, reads 50 %
    vpg = plots.rolling_grasp_success(primitive, success, window=2, mode="vpg")
    np.testing.assert_allclose(vpg, [50, 50, 50, 50, 50, 100, 100])
    assert np.isnan(plots.rolling_grasp_success(np.array([0, 1]), np.array([0, 1.0]), 3)[0])
    np.testing.assert_array_equal(plots.grasps_seen(primitive, success), [1, 1, 2, 3, 3, 4, 5])
    with pytest.raises(ValueError, match="window"):
        plots.rolling_grasp_success(primitive, success, window=0)


def test_grasp_after_push_stays_inside_an_episode(tmp_path):
    rows = [
        [0, 0, "push", 0, 0],
        [1, 0, "grasp", 1, 1],
        [2, 0, "push", 0, 0],
        [3, 1, "grasp", 1, 1],
        [4, 1, "grasp", 0, 0],
    ]
    log = plots.read_training_log(_write_log(tmp_path / "log.csv", rows))
    np.testing.assert_array_equal(plots.grasp_after_push_mask(log), [False, True, False, False, False])


def test_reader_is_tolerant(tmp_path):
    path = tmp_path / "run" / "progress.csv"
    path.parent.mkdir()
    # aliases, no iteration column, True/False, an empty cell, numeric primitives, a torn last line
    path.write_text("Action,Success,Reward\n1,True,1.0\n0,,0.5\ngrasp,false,\n1,1,-0.1\n0,0,0.")
    log = plots.read_training_log(path.parent)
    assert log.path == path and log.label == "run"
    np.testing.assert_array_equal(log.iteration, [0, 1, 2, 3])
    np.testing.assert_array_equal(log.primitive, [1, 0, 1, 1])
    np.testing.assert_array_equal(log.grasp_success[[0, 2, 3]], [1, 0, 1])
    assert np.isnan(log.grasp_success[1]) and np.isnan(log.reward[2])
    assert log.episode is None
    with pytest.raises(ValueError, match="no training log"):
        plots.read_training_log(tmp_path)
    (tmp_path / "a.csv").write_text("x\n")
    (tmp_path / "b.csv").write_text("x\n")
    with pytest.raises(ValueError, match="several CSV"):
        plots.find_log(tmp_path)


def test_reader_takes_the_seconds_column_and_a_gzipped_log(tmp_path):
    text = "iteration,primitive,grasp_success,reward,seconds\n0,grasp,1,1.0,0.5\n1,push,,0.0,\n2,grasp,0,0.0,2.25\n"
    path = tmp_path / "log.csv.gz"
    with gzip.open(path, "wt") as handle:
        handle.write(text)
    log = plots.read_training_log(path, label="stored")
    np.testing.assert_array_equal(log.seconds, [0.5, np.nan, 2.25])
    np.testing.assert_array_equal(log.primitive, [1, 0, 1])
    assert log.label == "stored" and len(log) == 3
    plain = _write_log(tmp_path / "plain" / "log.csv", [[0, 0, "grasp", 1, 1.0]])
    assert plots.read_training_log(plain).seconds is None  # no seconds column: not a column of NaNs


def test_iterations_to_reach_table5(tmp_path):
    # 10 grasps that all fail, then all succeed: with window 4 the VPG curve is 25, 50, 75, 100 at rows 10..13
    rows = [[i, 0, "grasp", int(i >= 10), 0] for i in range(20)]
    log = plots.read_training_log(_write_log(tmp_path / "r" / "log.csv", rows), label="toy")
    reached = plots.iterations_to_reach(log, thresholds=(25, 60, 90, 101), window=4)
    assert reached == {25: 11, 60: 13, 90: 14, 101: None}
    table = plots.table5_markdown([log], window=4, thresholds=(25, 60, 90, 101))
    assert "| toy | 11 | 13 | 14 | - |" in table
    assert "counted only once the window is full (4 grasps)" in table


def test_table5_credits_no_level_before_the_window_is_full(tmp_path):
    # a policy that succeeds at every grasp from iteration 0, one push every 4th iteration: its rolling
    # success is 100 % from the first grasp, but a level counts only once `window` (here 5) grasps exist
    rows = [[i, 0, "push" if i % 4 == 3 else "grasp", int(i % 4 != 3), 0] for i in range(12)]
    log = plots.read_training_log(_write_log(tmp_path / "r" / "log.csv", rows), label="steady")
    curve = plots.rolling_grasp_success(log.primitive, log.grasp_success, window=5)
    assert curve[0] == 100.0  # the first grasp alone reads 100 %, and the curve says so ...
    # ... but Table 5 waits for the 5th grasp, at row 5 (rows 0, 1, 2, 4, 5): 6 iterations done
    assert plots.iterations_to_reach(log, thresholds=(60, 100), window=5) == {60: 6, 100: 6}
    assert plots.iterations_to_reach(log, thresholds=(100,), window=5, min_grasps=2) == {100: 2}
    assert plots.iterations_to_reach(log, thresholds=(100,), window=20) == {100: None}  # 9 grasps only
    with pytest.raises(ValueError, match="min_grasps"):
        plots.iterations_to_reach(log, window=5, min_grasps=0)
    assert "counted only once 2 grasps exist" in plots.table5_markdown([log], window=5, min_grasps=2)


def test_rolling_success_of_a_steady_policy_does_not_ramp():
    # 97 % from the start: over the grasps that exist the curve is ~97 % throughout; VPG's fixed
    # denominator would ramp it from 0 and put 60 % near grasp 124 (an artefact `pushgrasp plot` avoids)
    rng = np.random.default_rng(0)
    success = (rng.random(400) < 0.97).astype(float)
    primitive = np.ones(400, dtype=int)
    rate = plots.rolling_grasp_success(primitive, success, window=200)
    vpg = plots.rolling_grasp_success(primitive, success, window=200, mode="vpg")
    assert rate[20:].min() > 85.0 and vpg[50] < 30.0
    np.testing.assert_allclose(rate[199:], vpg[199:])  # the two agree once the window is full


def test_plot_command_writes_every_png(tmp_path):
    a = _synthetic_run(tmp_path / "runs" / "medqn", skill=0.9).parent
    b = _synthetic_run(tmp_path / "runs" / "dqn", skill=0.6, seed=1).parent
    results = []
    for agent, successes in (("heuristic", 9), ("random", 3)):
        trials = [EpisodeStats("clutter-10", 10, 12, 10, successes, 2, successes == 10)] * 3
        results.append(
            atomic_write_json(
                tmp_path / f"{agent}.json", build_result("clutter", agent, None, 0, trials), allow_nan=False
            )
        )
    written = plots.plot_all([a, b], results, tmp_path / "out", labels=["ME-DQN", "DQN"], window=50)
    names = sorted(p.name for p in written)
    assert names == ["action_efficiency.png", "grasp_success.png", "reward.png", "table5.md", "tables.md"]
    for path in written:
        if path.suffix == ".png":
            _assert_png(path)
    table5 = (tmp_path / "out" / "table5.md").read_text()
    assert "| ME-DQN |" in table5 and "| DQN |" in table5
    assert "Table 4" in (tmp_path / "out" / "tables.md").read_text()


def test_plot_reads_a_result_of_the_older_format_beside_a_new_one(tmp_path):
    assert isinstance(json.loads(OLD_RESULT.read_text())["action_efficiency"], dict)  # pushgrasp.result/1
    trials = [EpisodeStats("clutter-10", 10, 12, 10, 9, 2, False)] * 3
    new = atomic_write_json(
        tmp_path / "random.json", build_result("clutter", "random", None, 0, trials), allow_nan=False
    )
    written = plots.plot_all([], [OLD_RESULT, new], tmp_path / "out")
    assert sorted(p.name for p in written) == ["action_efficiency.png", "tables.md"]
    _assert_png(tmp_path / "out" / "action_efficiency.png")
    tables = (tmp_path / "out" / "tables.md").read_text()
    assert tables == markdown_table([load_result(OLD_RESULT), load_result(new)]) + "\n"
    old = json.loads(OLD_RESULT.read_text())
    assert f"| {old['completion']['value']:.1f} [" in tables and "| random | clutter-10 | 3 |" in tables


def test_plot_refuses_runs_without_grasps(tmp_path):
    _write_log(tmp_path / "r" / "log.csv", [[0, 0, "push", 0, 0.0]])
    with pytest.raises(ValueError, match="no grasp attempts"):
        plots.plot_all([tmp_path / "r"], [], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_qmap_picture_panels_and_action():
    rng = np.random.default_rng(0)
    color = rng.integers(0, 255, (56, 56, 3), dtype=np.uint8)
    q = rng.random((2, 4, 56, 56)).astype(np.float32)
    q[1, 2, 10, 20] = 5.0
    best, rotation = best_rotation(q)
    assert best.shape == (2, 56, 56) and rotation[1, 10, 20] == 2
    grasp = Action(1, 2, 10, 20)
    picture = qmap_picture(color, q, grasp, resolution=0.008)
    # two panels of at least 224 pixels, side by side, above them a header, below them the colour key
    assert picture.width >= 2 * 224 and picture.height > 224
    key = np.asarray(picture)[-KEY_PIXELS + 5]  # a row through the key's bar: low values blue, high ones red
    assert key[2][2] > key[2][0] and key[-3][0] > key[-3][2]
    plain = qmap_picture(color, q, None, resolution=0.008)
    assert np.asarray(picture).tolist() != np.asarray(plain).tolist()  # the action is drawn
    with pytest.raises(ValueError, match=r"\[2, R, H, W\]"):
        qmap_picture(color, q[0], grasp, resolution=0.008)
    with pytest.raises(ValueError, match="heightmap is"):
        qmap_picture(color[:50], q, grasp, resolution=0.008)


def test_save_qmap_picture_writes_a_png(tmp_path):
    color = np.zeros((28, 28, 3), np.uint8)
    q = np.linspace(0, 1, 2 * 2 * 28 * 28, dtype=np.float32).reshape(2, 2, 28, 28)
    path = save_qmap_picture(tmp_path / "q" / "step-00.png", color, q, Action(0, 1, 5, 5), resolution=0.016)
    _assert_png(path)
