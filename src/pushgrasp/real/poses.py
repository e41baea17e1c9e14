"""UR tool poses ``(x, y, z, rx, ry, rz)`` (metres, axis-angle radians, the robot base frame) for the
primitives' top-down tool: its z-axis straight down, its fingers closing along ``(cos yaw, sin yaw)`` — the
simulator's convention (``sim/robots/base.py``), so a primitive's waypoints mean the same on both."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["position_yaw", "top_down_pose"]

_DOWN = np.diag([1.0, -1.0, -1.0])  # x along the fingers, z down: a half turn about x


def top_down_pose(position: Sequence[float], yaw: float) -> np.ndarray:
    """The UR pose of the top-down tool at ``position`` turned by ``yaw`` about the vertical."""
    p = np.asarray(position, dtype=float).reshape(-1)
    if p.shape != (3,) or not (np.isfinite(p).all() and math.isfinite(yaw)):
        raise ValueError(f"need a finite (x, y, z) position and yaw, got {list(position)} and {yaw!r}")
    rotation = Rotation.from_euler("z", yaw).as_matrix() @ _DOWN
    return np.concatenate([p, Rotation.from_matrix(rotation).as_rotvec()])


def position_yaw(pose: Sequence[float]) -> tuple[np.ndarray, float, float]:
    """``(position, yaw, tilt)`` of a UR pose: where the tool point is, which way the fingers close, and how
    far (radians) the tool's z-axis is from straight down."""
    p = np.asarray(pose, dtype=float).reshape(-1)
    if p.shape != (6,):
        raise ValueError(f"a UR pose is (x, y, z, rx, ry, rz), got {len(p)} numbers")
    m = Rotation.from_rotvec(p[3:]).as_matrix()
    tilt = math.acos(float(np.clip(-m[2, 2], -1.0, 1.0)))
    return p[:3].copy(), math.atan2(m[1, 0], m[0, 0]), tilt
