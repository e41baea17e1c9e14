"""benchmarks/transfer/level_shift.py: what the depth filter's flawed levelling took off, against the fix."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks.transfer.level_shift import flawed_level
from pushgrasp.perception.depth_filter import filter_heightmap

REPO = Path(__file__).resolve().parents[2]


def test_the_flawed_levelling_flattens_a_low_object_on_a_clean_table_and_the_fix_does_not():
    color = np.full((40, 40, 3), 120, np.uint8)
    height = np.zeros((40, 40), np.float32)
    height[10:20, 10:20] = 0.015
    height[9, 9:21] = height[20, 9:21] = 0.008  # the object's edge cells
    old, shift = flawed_level(height)
    assert shift == np.float32(0.008)
    assert old.max() == pytest.approx(0.007, abs=1e-6)  # 15 mm read as 7
    np.testing.assert_array_equal(filter_heightmap("median-level", color, height).max(), np.float32(0.015))


def test_the_script_measures_a_look_and_writes_its_rows(tmp_path):
    out = tmp_path / "shift.json"
    done = subprocess.run(
        [sys.executable, "-m", "benchmarks.transfer.level_shift", "--looks", "none", "camouflage",
         "--scenes", "2", "--objects", "3", "--resolution", "0.008", "--out", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    rows = json.loads(out.read_text())["rows"]
    assert [(r["look"], r["objects"], r["scenes"]) for r in rows] == [("none", 3, 2), ("camouflage", 3, 2)]
    assert rows[0]["lowered_share"] == 0.0  # a clean grey table: nothing to level either way
    assert all(0.0 <= r["object_cells_kept_fixed"] <= 1.0 for r in rows)
    assert "| none | 3 |" in done.stdout
