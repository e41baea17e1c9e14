"""What every real motion is checked against before anything is sent to the arm.

A target is refused — with the value and the limit named — unless it is finite, inside the workspace box,
above the table by a margin, reachable (the arm answers: inverse kinematics within its joint limits), and
asked at a speed and acceleration under the caps; a push's whole path must stay inside the box (the box is
convex, so its end points decide). The checks are pure functions of the command and the limits, tested
without hardware; the arm calls them on every ``moveL``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["SafetyLimits", "UnsafeCommand", "check_motion", "check_path", "check_pose"]


class UnsafeCommand(ValueError):
    """A motion refused before it was sent."""


@dataclass(frozen=True)
class SafetyLimits:
    """The box the tool point may be in (robot base frame, metres) and the motion caps."""

    box_min: tuple[float, float, float] = (-0.75, -0.25, 0.0)
    box_max: tuple[float, float, float] = (-0.25, 0.4, 0.45)
    """By default VPG's workspace with 2.6 cm around it, 0.45 m high, and on its +y side room for the home
    pose and the bin (``RealCellConfig``); set it to the table the arm stands at."""
    table_z: float = 0.0
    """The table top's height in the base frame."""
    table_margin: float = 0.003
    """The tool point stays this far above the table (a grasp descends to it)."""
    max_speed: float = 0.25
    """Tool speed cap, m/s (UR's collaborative default is 0.25)."""
    max_acceleration: float = 1.2
    """Tool acceleration cap, m/s²."""

    def __post_init__(self) -> None:
        low, high = np.asarray(self.box_min, float), np.asarray(self.box_max, float)
        if (
            low.shape != (3,)
            or high.shape != (3,)
            or not (np.isfinite(low).all() and np.isfinite(high).all())
        ):
            raise ValueError(
                f"box_min and box_max must be 3 finite numbers, got {self.box_min}, {self.box_max}"
            )
        if not (high > low).all():
            raise ValueError(
                f"box_max must exceed box_min on every axis, got {self.box_min} .. {self.box_max}"
            )
        for name in ("table_margin", "max_speed", "max_acceleration"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0 and (value > 0 or name == "table_margin")):
                raise ValueError(f"{name} must be a finite number > 0 (table_margin >= 0), got {value!r}")
        if not self.table_z + self.table_margin < high[2]:
            raise ValueError(
                f"table_z + table_margin ({self.table_z + self.table_margin}) is above the box's top"
            )


_AXES = "xyz"


def check_pose(
    pose: Sequence[float], limits: SafetyLimits, reachable: Callable[[np.ndarray], bool] | None = None
) -> None:
    """Refuse a tool pose ``(x, y, z, rx, ry, rz)`` (metres, axis-angle) that is not finite, outside the box,
    too close to the table, or that ``reachable`` (the arm's inverse kinematics) says it cannot reach."""
    p = np.asarray(pose, dtype=float).reshape(-1)
    if p.shape != (6,):
        raise UnsafeCommand(f"a tool pose is (x, y, z, rx, ry, rz), got {len(p)} numbers: {list(pose)}")
    if not np.isfinite(p).all():
        raise UnsafeCommand(f"the pose {p.tolist()} is not finite")
    low, high = np.asarray(limits.box_min), np.asarray(limits.box_max)
    for axis in range(3):
        if not low[axis] <= p[axis] <= high[axis]:
            raise UnsafeCommand(
                f"{_AXES[axis]} = {p[axis]:.4f} m is outside the workspace box "
                f"[{low[axis]:.4f}, {high[axis]:.4f}] (pose {np.round(p, 4).tolist()})"
            )
    floor = limits.table_z + limits.table_margin
    if p[2] < floor:
        raise UnsafeCommand(
            f"z = {p[2]:.4f} m is below the table ({limits.table_z:.4f} m) plus its margin "
            f"({limits.table_margin:.4f} m)"
        )
    if reachable is not None and not reachable(p):
        raise UnsafeCommand(
            f"the pose {np.round(p, 4).tolist()} is not reachable within the arm's joint limits"
        )


def check_motion(speed: float, acceleration: float, limits: SafetyLimits) -> None:
    """Refuse a speed or acceleration that is not finite and positive, or over its cap."""
    for name, value, cap, unit in (
        ("speed", speed, limits.max_speed, "m/s"),
        ("acceleration", acceleration, limits.max_acceleration, "m/s²"),
    ):
        if not (math.isfinite(value) and value > 0):
            raise UnsafeCommand(f"{name} must be a finite number > 0 {unit}, got {value!r}")
        if value > cap:
            raise UnsafeCommand(f"{name} {value:g} {unit} is over the cap of {cap:g} {unit}")


def check_path(
    poses: Sequence[Sequence[float]],
    limits: SafetyLimits,
    reachable: Callable[[np.ndarray], bool] | None = None,
) -> None:
    """Refuse a straight-line path through ``poses`` (e.g. a push's approach, start and end) unless every
    pose passes :func:`check_pose`; the box is convex, so every segment between them is inside it too."""
    if len(poses) < 1:
        raise UnsafeCommand("a path needs at least one pose")
    for i, pose in enumerate(poses):
        try:
            check_pose(pose, limits, reachable)
        except UnsafeCommand as error:
            raise UnsafeCommand(f"pose {i + 1} of {len(poses)} of the path: {error}") from error
