"""benchmarks/transfer/noisy_depth_parts.py's hole variants: the package's far fill, holes kept, colour filled."""

import numpy as np
import pytest

from benchmarks.transfer.noisy_depth_parts import FILTERS, PACKAGE_FILTER, _fill_color, _filtered
from pushgrasp.perception.depth_filter import DEPTH_FILTERS, filter_heightmap


def _block_with_holes() -> tuple[np.ndarray, np.ndarray]:
    color = np.full((40, 40, 3), 120, np.uint8)
    color[10:20, 10:20] = (200, 40, 10)
    height = np.zeros((40, 40), np.float32)
    height[10:20, 10:20] = 0.05
    holes = np.zeros(height.shape, bool)
    holes[9, 12:18] = holes[14, 14] = True  # above the block's edge, and inside it
    color[holes], height[holes] = 0, 0.0
    return color, height


def test_the_hole_variants():
    color, height = _block_with_holes()
    assert set(PACKAGE_FILTER.values()) <= set(DEPTH_FILTERS) and set(PACKAGE_FILTER) <= set(FILTERS)
    np.testing.assert_array_equal(
        _filtered("level-far", color, height), filter_heightmap("median-level-far", color, height)
    )
    kept = _filtered("level-keep", color, height)
    assert kept[14, 14] == 0.0 and kept[9, 14] == 0.0  # a hole stays a hole
    assert _filtered("level", color, height)[14, 14] == pytest.approx(0.05)  # the median fills it
    filled = _fill_color(color, height)
    np.testing.assert_array_equal(filled[14, 14], (200, 40, 10))
    unchanged = color.max(axis=-1) > 0
    np.testing.assert_array_equal(filled[unchanged], color[unchanged])
