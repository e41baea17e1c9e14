"""The workspace: the table region the camera sees and the robot acts in, and its pixel grid.

Coordinates follow VPG (Zeng et al. 2018): metres in the robot base frame, the table top at z = 0.
Heightmap pixel ``[row, col]`` covers ``x ∈ [x_min + col·res, x_min + (col+1)·res)`` and
``y ∈ [y_min + row·res, y_min + (row+1)·res)``: columns run along x, rows along y.
Pure data and numpy; no simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned box above the table, in metres, and the heightmap resolution."""

    x_min: float = -0.724
    """Lower x bound (VPG's workspace)."""
    x_max: float = -0.276
    """Upper x bound."""
    y_min: float = -0.224
    """Lower y bound."""
    y_max: float = 0.224
    """Upper y bound."""
    z_min: float = 0.0
    """Table top height."""
    z_max: float = 0.4
    """Highest point that counts as part of the scene."""
    resolution: float = 0.002
    """Heightmap cell size in metres (2 mm gives 224×224; 4 mm gives 112×112)."""

    def __post_init__(self) -> None:
        if not (self.x_max > self.x_min and self.y_max > self.y_min and self.z_max > self.z_min):
            raise ValueError(f"workspace bounds must be increasing, got {self}")
        if not self.resolution > 0:
            raise ValueError(f"resolution must be > 0 metres, got {self.resolution!r}")

    @property
    def shape(self) -> tuple[int, int]:
        """Heightmap shape ``(rows, cols)`` = ``(H, W)``."""
        rows = round((self.y_max - self.y_min) / self.resolution)
        cols = round((self.x_max - self.x_min) / self.resolution)
        return rows, cols

    @property
    def center(self) -> tuple[float, float]:
        return (0.5 * (self.x_min + self.x_max), 0.5 * (self.y_min + self.y_max))

    @property
    def size(self) -> tuple[float, float]:
        return (self.x_max - self.x_min, self.y_max - self.y_min)

    def with_resolution(self, resolution: float) -> Workspace:
        return replace(self, resolution=resolution)

    def shrunk(self, margin: float) -> Workspace:
        """The same workspace with ``margin`` metres taken off every side in x and y."""
        return replace(
            self,
            x_min=self.x_min + margin,
            x_max=self.x_max - margin,
            y_min=self.y_min + margin,
            y_max=self.y_max - margin,
        )

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """Whether (x, y) lies inside the workspace grown by ``margin`` (negative shrinks)."""
        return (
            self.x_min - margin <= x <= self.x_max + margin
            and self.y_min - margin <= y <= self.y_max + margin
        )

    def pixel_to_world(self, row: float | np.ndarray, col: float | np.ndarray) -> tuple:
        """Centre of heightmap cell ``[row, col]`` in world (x, y)."""
        x = self.x_min + (np.asarray(col) + 0.5) * self.resolution
        y = self.y_min + (np.asarray(row) + 0.5) * self.resolution
        if np.ndim(x) == 0:
            return float(x), float(y)
        return x, y

    def world_to_pixel(self, x: float | np.ndarray, y: float | np.ndarray) -> tuple:
        """Heightmap cell ``(row, col)`` holding world point (x, y); may fall outside the grid."""
        col = np.floor((np.asarray(x) - self.x_min) / self.resolution).astype(np.int64)
        row = np.floor((np.asarray(y) - self.y_min) / self.resolution).astype(np.int64)
        if np.ndim(col) == 0:
            return int(row), int(col)
        return row, col


VPG_WORKSPACE = Workspace()
"""VPG's workspace at 2 mm: 224×224 heightmaps."""


def resolution_for_shape(shape: tuple[int, int], workspace: Workspace = VPG_WORKSPACE) -> float:
    """The heightmap cell that gives ``shape`` over ``workspace`` (VPG's: 224×224 → 0.002)."""
    resolution = (workspace.x_max - workspace.x_min) / shape[1]
    if replace(workspace, resolution=resolution).shape != tuple(shape):
        raise ValueError(f"no heightmap resolution gives shape {tuple(shape)} over the workspace")
    return resolution
