"""The heightmap's depth filter: a median over what depth reached, the table put back at 0, and the work
cell, the environment and evaluation passing the chosen filter to what reads the heightmap."""

from __future__ import annotations

import numpy as np
import pytest

from pushgrasp.perception.depth_filter import (
    DEPTH_FILTERS,
    TABLE_BAND,
    filter_heightmap,
    level_table,
    seen_median,
)
from pushgrasp.sim.env import PushGraspEnv
from pushgrasp.sim.settings import EnvConfig, env_from
from pushgrasp.sim.workcell import WorkCellConfig


def _scene(noise: float = 0.0, offset: float = 0.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A grey 56² table, a 5 cm block on rows/cols 20–31, Gaussian noise and an offset on every height."""
    rng = np.random.default_rng(seed)
    height = np.zeros((56, 56), np.float32)
    height[20:32, 20:32] = 0.05
    height = np.clip(height + offset + rng.normal(0.0, noise, height.shape), 0.0, None).astype(np.float32)
    return np.full((56, 56, 3), 120, np.uint8), height


def test_the_median_fills_a_hole_from_what_depth_reached_and_keeps_a_block_where_it_was():
    color, height = _scene()
    color[25, 25], height[25, 25] = 0, 0.0  # a hole on the block's top: black, height 0
    out = seen_median(color, height)
    assert out[25, 25] == pytest.approx(0.05)  # filled from its seen neighbours, not pulled to the table
    np.testing.assert_array_equal(out[21:31, 21:31], np.float32(0.05))
    assert out[:18].max() == 0.0 and out[34:].max() == 0.0  # the table stays flat
    all_holes = seen_median(np.zeros_like(color), np.zeros_like(height))
    assert not all_holes.any()  # nothing seen: height 0, no NaN


def test_the_median_takes_most_of_the_tables_noise_off():
    color, height = _scene(noise=0.005)
    table = np.s_[:15, :]
    raw, out = height[table], seen_median(color, height)[table]
    assert np.percentile(out, 90) < 0.6 * np.percentile(raw, 90)


def test_levelling_puts_a_lifted_table_back_at_zero_and_the_block_at_its_height():
    _, height = _scene(offset=0.004)
    out = level_table(height)
    assert out[:15].max() == pytest.approx(0.0, abs=1e-6)
    assert out[25, 25] == pytest.approx(0.05, abs=1e-6)
    # Nothing in the table band (a clean table at 0): nothing is changed.
    _, clean = _scene()
    np.testing.assert_array_equal(level_table(clean), clean)
    assert 0.01 <= TABLE_BAND < 0.025  # under the lowest block's height


def test_levelling_leaves_a_table_seen_at_zero_and_its_low_objects_alone():
    # A clean (or bias-clipped) table at 0 with a flat 15 mm object whose edge cells read 8 mm: the table,
    # not the object's low cells, is what the band holds, so nothing moves. (Counting only cells above 0
    # took the edges' 8 mm off every cell and flattened the object to 7 mm.)
    color, height = _scene()
    height[40:48, 40:48] = 0.015
    height[39, 39:49] = height[48, 39:49] = 0.008
    for seen in (None, np.ones(height.shape, bool)):
        np.testing.assert_array_equal(level_table(height, seen), height)
    np.testing.assert_array_equal(filter_heightmap("median-level", color, height), seen_median(color, height))
    # Unseen cells (holes, black at 0) do not vote for the table: a lifted table is still put back at 0.
    _, lifted = _scene(offset=0.004)
    holes = np.zeros(lifted.shape, bool)
    holes[:, 34:] = True  # the table's right part has no depth
    lifted[holes] = 0.0
    out = level_table(lifted, ~holes)
    assert out[:15, :34].max() == pytest.approx(0.0, abs=1e-6)
    assert out[25, 25] == pytest.approx(0.05, abs=1e-6)


def test_the_named_filters_and_bad_input():
    color, height = _scene(noise=0.003, offset=0.003)
    assert DEPTH_FILTERS[0] == "none"
    np.testing.assert_array_equal(filter_heightmap("none", color, height), height)
    np.testing.assert_array_equal(filter_heightmap("median", color, height), seen_median(color, height))
    np.testing.assert_array_equal(
        filter_heightmap("median-level", color, height), level_table(seen_median(color, height))
    )  # every cell seen here, so every cell votes
    np.testing.assert_array_equal(
        filter_heightmap("median-level-far", color, height), filter_heightmap("median-level", color, height)
    )  # no hole, nothing for the fill to do
    with pytest.raises(ValueError, match="depth_filter must be one of"):
        filter_heightmap("bilateral", color, height)
    with pytest.raises(ValueError, match="must cover"):
        filter_heightmap("median", color[:10], height)
    with pytest.raises(ValueError, match=r"env\.depth_filter must be one of"):
        EnvConfig(depth_filter="bilateral")
    with pytest.raises(ValueError, match="depth_filter must be one of"):
        WorkCellConfig(depth_filter="bilateral")


def test_the_far_fill_does_not_widen_an_object_into_the_holes_beside_it():
    # A 5 cm block (rows/cols 20-31) on a table that lost most of its depth around it: the hole at (19, 25),
    # above the block's edge, sees six block cells and one table cell in its window. The median makes it
    # block; the SDK's farthest-neighbour fill makes it table. A hole inside the block is block either way.
    color, height = _scene()
    holes = np.zeros(height.shape, bool)
    holes[17:20, :] = True
    holes[18, 24] = False  # one table cell reached above the hole
    holes[25, 25] = True  # a hole inside the block
    holes[2:7, 2:7] = True  # a 5 x 5 hole in the table: its centre's window reaches nothing
    color[holes], height[holes] = 0, 0.0
    median = filter_heightmap("median-level", color, height)
    far = filter_heightmap("median-level-far", color, height)
    assert median[19, 25] == pytest.approx(0.05) and far[19, 25] == 0.0
    assert median[25, 25] == pytest.approx(0.05) and far[25, 25] == pytest.approx(0.05)
    assert far[4, 4] == 0.0
    # Only a hole whose window reached nothing but block is filled as block: fewer than the median's.
    assert 144 < (far > 0.01).sum() < (median > 0.01).sum()
    assert (far[19, 23:26] == 0.0).all() and (median[19, 20:32] > 0.01).all()
    seen = ~holes
    np.testing.assert_array_equal(far[seen], median[seen])  # what depth reached is smoothed as before


def test_the_env_filters_what_the_policy_and_the_primitives_see():
    kwargs = {"num_objects": 3, "resolution": 0.008, "appearance": "noisy-depth"}
    raw = PushGraspEnv(**kwargs, num_rotations=4)
    filtered = env_from(EnvConfig(**kwargs, depth_filter="median-level"), 4)
    try:
        assert filtered.cell.config.depth_filter == "median-level"
        obs_raw, _ = raw.reset(seed=5)
        obs, _ = filtered.reset(seed=5)
        # The same draw, filtered: the table's noise reads lower, the objects are still there.
        table = obs_raw["depth"] < TABLE_BAND
        assert np.percentile(obs["depth"][table], 95) < np.percentile(obs_raw["depth"][table], 95)
        assert obs["depth"].max() > 0.02
        np.testing.assert_array_equal(obs["color"], obs_raw["color"])
    finally:
        raw.close()
        filtered.close()
