"""What a depth camera's post-processing does to a heightmap before the policy and the primitives read it.

A raw D4xx frame is noisy per pixel, and a heightmap keeps each cell's highest point, so the table reads
as bumps of a few millimetres and a grasp planned on it (the local top, the floor under the open pads)
stops higher than it should. The RealSense SDK ships the remedy with the camera (its spatial and
hole-filling filters; Intel's "Depth Post-Processing for Intel RealSense D400 Depth Cameras"): this module
is the same idea on the heightmap, pure numpy, the same on the simulated and the real cell.

* ``median``: each cell becomes the median of the cells of its 3 × 3 neighbourhood that depth *reached*
  (colour or height non-zero); a hole (black, height 0) counts for nothing and is filled from its seen
  neighbours, as ``network.depth_median`` does inside the network.
* ``median-level``: that, then the table is put back at height 0: the median height of the seen cells
  lower than :data:`TABLE_BAND` (the table and its noise: most of the workspace) is taken off every cell,
  so a depth bias or a camera that sank since its calibration no longer lifts the table. A table seen at 0
  counts: left out, a clean or clipped table leaves only objects' low cells (edges, flat objects) in the
  band, and taking their median off flattened the objects themselves.
* ``median-level-far``: ``median-level``, but a hole takes the *lowest* cell of its 3 × 3 window that depth
  reached, not their median: the SDK's hole filling in its default mode (``farest_from_around``, the
  neighbour farthest from the camera; librealsense's ``hole_fill_def``; the SDK looks at the four nearest
  pixels, this at the median's window). A median over a hole beside an object, where most of what depth
  reached is the object, widens the object into the hole: on tables that lost most of their depth
  (``bright-specular``) grasps planned on the false edges closed on air
  (``benchmarks/transfer/hole_trace.py``).

``none`` leaves the heightmap as the camera gave it (VPG's pipeline and every VPG-faithful figure).
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from pushgrasp.checks import one_of

__all__ = [
    "DEPTH_FILTERS",
    "NO_FILTER",
    "TABLE_BAND",
    "filter_heightmap",
    "level_table",
    "seen_cells",
    "seen_median",
    "seen_windows",
]

NO_FILTER = "none"
"""The heightmap as the camera gave it (VPG's pipeline; every default)."""
DEPTH_FILTERS = (NO_FILTER, "median", "median-level", "median-level-far")
"""The filters by name (``env.depth_filter``, ``pushgrasp evaluate --depth-filter``)."""
TABLE_BAND = 0.012
"""Metres over the table under which a seen cell counts as table for :func:`level_table`: 3 × the D435's
depth RMS at the cell's 0.7 m (≈ 1.75 mm, :func:`~pushgrasp.perception.depth_artifacts.d435_rms`) at twice
its nominal noise, well under the lowest block's 25 mm."""


def seen_cells(color: np.ndarray, height: np.ndarray) -> np.ndarray:
    """The cells depth reached: colour or height non-zero (a hole is black at height 0)."""
    return (np.asarray(color).max(axis=-1) > 0) | (np.asarray(height) > 0)


def seen_windows(values: np.ndarray, seen: np.ndarray, fill: float) -> np.ndarray:
    """The 3 × 3 window of every cell of ``values`` (H × W, or H × W × C per channel) as its last axis of 9,
    the cells not ``seen`` replaced by ``fill`` (the map's edge repeated outward)."""
    values = np.where(seen if values.ndim == 2 else seen[..., None], values, fill)
    pad = ((1, 1), (1, 1)) + ((0, 0),) * (values.ndim - 2)
    windows = sliding_window_view(np.pad(values, pad, mode="edge"), (3, 3), axis=(0, 1))
    return windows.reshape(*values.shape, 9)


def _median_of_seen(height: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """The 3 × 3 median of the ``seen`` cells; NaN where no cell of the window was seen."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-hole window
        return np.nanmedian(seen_windows(height, seen, np.nan), axis=-1)


def _far_filled(height: np.ndarray, seen: np.ndarray, median: np.ndarray) -> np.ndarray:
    """``median`` (of :func:`_median_of_seen`) with each hole given the lowest cell of its 3 × 3 window that
    depth reached (NaN where none did)."""
    lowest = seen_windows(height, seen, np.inf).min(axis=-1)
    return np.where(seen, median, np.where(np.isfinite(lowest), lowest, np.nan)).astype(np.float32)


def seen_median(color: np.ndarray, height: np.ndarray) -> np.ndarray:
    """The 3 × 3 median of the cells depth reached (colour or height non-zero); 0 where none did."""
    height = np.asarray(height, dtype=np.float32)
    return np.nan_to_num(_median_of_seen(height, seen_cells(color, height)), nan=0.0).astype(np.float32)


def level_table(height: np.ndarray, seen: np.ndarray | None = None, band: float = TABLE_BAND) -> np.ndarray:
    """``height`` less the median of its ``seen`` cells (default: all) under ``band`` metres, a table at 0
    among them (the table seen through its noise), clipped at 0; unchanged when that median is 0 or no
    seen cell is under the band."""
    height = np.asarray(height, dtype=np.float32)
    low = height < band
    if seen is not None:
        low &= np.asarray(seen, dtype=bool)
    if not low.any():
        return height.copy()
    table = np.float32(np.median(height[low]))
    if table <= 0:
        return height.copy()
    return np.clip(height - table, 0.0, None).astype(np.float32)


def filter_heightmap(name: str, color: np.ndarray, height: np.ndarray) -> np.ndarray:
    """The height map ``height`` (metres over the table; ``color`` the same cells' uint8 RGB) through the
    filter ``name`` of :data:`DEPTH_FILTERS`: a new float32 array."""
    one_of("depth_filter", name, DEPTH_FILTERS)
    height = np.asarray(height, dtype=np.float32)
    if color.shape[:2] != height.shape:
        raise ValueError(f"color {color.shape} must cover the height map's {height.shape} cells")
    if name == NO_FILTER:
        return height.copy()
    seen = seen_cells(color, height)
    median = _median_of_seen(height, seen)
    if name == "median-level-far":
        median = _far_filled(height, seen, median)
    smooth = np.nan_to_num(median, nan=0.0).astype(np.float32)
    if name == "median":
        return smooth
    return level_table(smooth, seen=~np.isnan(median))  # the cells the median filled vote for the table
