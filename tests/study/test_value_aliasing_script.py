"""benchmarks/study/value_aliasing.py: a lone block's value, then with a copy of it far away."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from benchmarks.study.value_aliasing import with_copy

REPO = Path(__file__).resolve().parents[2]


def _table():
    color = np.zeros((20, 20, 3), np.uint8)
    depth = np.zeros((20, 20), np.float32)
    depth[2:5, 3:6] = 0.05
    color[2:5, 3:6] = (200, 10, 10)
    depth[2, 3], color[2, 3] = 0.0, 0  # a cell of the box the block does not cover: not copied
    return color, depth, (2, 5, 3, 6), depth > 0.01


def test_the_copy_moves_only_the_blocks_cells():
    color, depth, box, occupied = _table()
    moved_color, moved_depth = with_copy(color, depth, box, occupied, (10, 4))
    assert np.array_equal(moved_depth[2:5, 3:6], depth[2:5, 3:6])  # the block itself is untouched
    assert np.array_equal(moved_depth[12:15, 7:10], depth[2:5, 3:6])
    assert (moved_color[12:15, 7:10][occupied[2:5, 3:6]] == (200, 10, 10)).all()
    assert moved_depth.sum() == 2 * depth.sum() and color.sum() * 2 == moved_color.sum()
    assert depth[12:15, 7:10].sum() == 0  # the input is not written to


def test_a_copy_off_the_map_or_onto_the_block_is_refused():
    color, depth, box, occupied = _table()
    assert with_copy(color, depth, box, occupied, (-3, 0)) is None
    assert with_copy(color, depth, box, occupied, (0, 15)) is None
    assert with_copy(color, depth, box, occupied, (1, 1)) is None


def test_the_script_on_the_shipped_model(tmp_path):
    out = tmp_path / "aliasing.json"
    done = subprocess.run(
        [sys.executable, "-m", "benchmarks.study.value_aliasing", "--models", "default", "--scenes", "1",
         "--out", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    model = json.loads(out.read_text())["models"][0]
    assert model["policy"] == "medqn" and model["gamma"] == 0.5
    assert (model["bound_1_object"], model["bound_2_objects"]) == (10.07, 15.035)
    assert 0 < model["mean"]["alone"] < 30 and set(model["mean"]) == {
        "alone",
        "copy_9cm_change",
        "copy_12cm_change",
        "copy_16cm_change",
        "copy_20cm_change",
    }
    assert "| default | medqn | 10.07 / 15.04 |" in done.stdout


def test_a_model_that_is_not_there_is_refused_before_any_work(tmp_path):
    out = tmp_path / "aliasing.json"
    done = subprocess.run(
        [sys.executable, "-m", "benchmarks.study.value_aliasing", "--models", "default", str(tmp_path / "nope"),
         "--out", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 2 and "--models" in done.stderr and "nope" in done.stderr
    assert "Traceback" not in done.stderr and not out.exists()
