"""The calibration procedure of ``pushgrasp real calibrate``, as VPG's ``calibrate.py``: the arm carries a
checkerboard (4 × 4 squares, face up, clamped to the gripper at a measured offset from the tool point)
through a grid of positions over the table; at each the camera finds the board's centre corner
(:class:`~pushgrasp.perception.checkerboard.CheckerboardDetector`) and reads its depth; the camera pose and
the depth correction are then fitted (:func:`~pushgrasp.real.calibration.fit_calibration`). Unlike VPG,
the tool turns between positions (by ``yaws``), so the board's offset on the tool is fitted in x and y as
well (:func:`~pushgrasp.real.calibration.fit_board_offset`): a mis-measured offset would otherwise shift the
whole calibration by as much, with a residual of zero.

Every pose of the grid passes the safety checks before the first motion; a pose where the board is not
found is skipped and said, and a fit from too few poses or with a large residual is refused rather than
written over a calibration that works.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from pushgrasp.geometry.workspace import VPG_WORKSPACE, Workspace
from pushgrasp.perception.checkerboard import BoardNotFound, CheckerboardDetector
from pushgrasp.real.arm import Arm
from pushgrasp.real.calibration import (
    Calibration,
    CalibrationError,
    board_points,
    fit_board_offset,
    fit_calibration,
)
from pushgrasp.real.camera import RealSenseCamera
from pushgrasp.real.poses import position_yaw, top_down_pose
from pushgrasp.real.safety import check_path

__all__ = ["CalibrationPlan", "board_positions", "calibrate", "corner_depth"]


@dataclass(frozen=True)
class CalibrationPlan:
    """Where the board goes and how it is carried."""

    board_offset: tuple[float, float, float]
    """The board's centre corner from the tool point, metres, base-frame axes with the tool at yaw 0."""
    grid: tuple[int, int, int] = (4, 4, 3)
    """Positions along x, y and z (VPG's workspace gives 4 × 4 × 3 = 48)."""
    heights: tuple[float, float] = (0.05, 0.2)
    """The board's lowest and highest height above the table, metres."""
    fraction: float = 0.5
    """How much of the workspace's x and y extent the grid spans, about its centre (the board stays in view)."""
    yaws: tuple[float, ...] = (-math.pi / 4, 0.0, math.pi / 4, 0.0)
    """The tool's turn at successive positions, cycled (radians, within ±π/2): 45° steps, so that no move turns
    by the half-turn that a symmetric gripper could take either way."""
    fit_offset: bool = True
    """Fit the board's x and y offset (needs ``yaws`` 0.3 rad apart); ``False`` takes it as measured."""
    speed: float = 0.1
    """Tool speed between positions, m/s."""
    max_rmse: float = 0.005
    """A fit worse than this (metres) is refused: a wrong offset, a board that slipped, a moved camera."""

    def __post_init__(self) -> None:
        offset = np.asarray(self.board_offset, float)
        if offset.shape != (3,) or not np.isfinite(offset).all():
            raise ValueError(f"board_offset must be 3 finite numbers (metres), got {self.board_offset}")
        if len(self.grid) != 3 or min(self.grid) < 1 or sorted(self.grid)[1] < 2:
            raise ValueError(
                f"grid must be 3 counts >= 1 with at least two of them >= 2 (a plane of poses), got {self.grid}"
            )
        low, high = self.heights
        if not 0 <= low <= high:
            raise ValueError(f"heights must be 0 <= low <= high metres above the table, got {self.heights}")
        if not 0 < self.fraction <= 1:
            raise ValueError(f"fraction must be in (0, 1], got {self.fraction}")
        if not self.yaws or not all(math.isfinite(y) and abs(y) <= math.pi / 2 for y in self.yaws):
            raise ValueError(f"yaws must be finite turns within ±π/2 radians, got {self.yaws}")
        if self.fit_offset and max(self.yaws) - min(self.yaws) < 0.3:
            raise ValueError(f"fitting the board offset needs yaws at least 0.3 rad apart, got {self.yaws}")
        if not self.max_rmse > 0:
            raise ValueError(f"max_rmse must be > 0 metres, got {self.max_rmse}")


def board_positions(
    plan: CalibrationPlan, workspace: Workspace = VPG_WORKSPACE, table_z: float = 0.0
) -> np.ndarray:
    """The board centre's ``(N, 3)`` positions, in a serpentine order so that each move is one grid step."""
    nx, ny, nz = plan.grid
    (cx, cy), (sx, sy) = workspace.center, workspace.size
    hx, hy = plan.fraction * sx / 2, plan.fraction * sy / 2
    xs, ys = np.linspace(cx - hx, cx + hx, nx), np.linspace(cy - hy, cy + hy, ny)
    zs = table_z + np.linspace(plan.heights[0], plan.heights[1], nz)
    points, flip = [], False
    for z in zs:
        for x in xs:
            points += [(x, y, z) for y in (ys[::-1] if flip else ys)]
            flip = not flip
        xs = xs[::-1]
    return np.asarray(points, np.float64)


def corner_depth(depth: np.ndarray, pixel: Sequence[float], radius: int = 2) -> float:
    """The median of the valid depths (> 0) within ``radius`` pixels of ``pixel`` ``(col, row)``; 0 if none."""
    col, row = (round(float(v)) for v in pixel)
    h, w = depth.shape
    window = depth[
        max(row - radius, 0) : min(row + radius + 1, h), max(col - radius, 0) : min(col + radius + 1, w)
    ]
    valid = window[np.isfinite(window) & (window > 0)]
    return float(np.median(valid)) if valid.size else 0.0


def calibrate(
    arm: Arm,
    camera: RealSenseCamera,
    plan: CalibrationPlan,
    workspace: Workspace = VPG_WORKSPACE,
    detector: CheckerboardDetector | None = None,
    report: Callable[[str], None] = print,
) -> Calibration | None:
    """Carry the board through the plan's grid and fit; ``None`` on a dry run (every command printed, nothing
    moved). Raises :class:`CalibrationError` when the fit is refused, and the arm's and camera's errors."""
    detector = detector or CheckerboardDetector()
    offset = np.asarray(plan.board_offset, np.float64)
    targets = board_positions(plan, workspace, arm.limits.table_z)
    yaws = np.resize(np.asarray(plan.yaws, np.float64), len(targets))
    tools = targets - board_points(np.zeros_like(targets), yaws, offset)  # the tool points that put it there
    poses = [top_down_pose(p, yaw) for p, yaw in zip(tools, yaws)]
    check_path(poses, arm.limits, arm.reachable)  # the whole grid before the first motion
    pixels, depths, positions, turns = [], [], [], []
    for index, pose in enumerate(poses):
        arm.move_l(pose, plan.speed)
        if arm.dry_run:
            continue
        rgb, depth = camera.capture()
        try:
            corner = detector.centre(rgb)
        except BoardNotFound as error:
            report(f"pose {index + 1}/{len(poses)}: skipped: {error}")
            continue
        z = corner_depth(depth, corner)
        if z <= 0:
            report(
                f"pose {index + 1}/{len(poses)}: skipped: no depth at the corner {np.round(corner, 1).tolist()}"
            )
            continue
        position, yaw, _ = position_yaw(arm.tool_pose())  # where the arm is, not where it was sent
        pixels.append(corner)
        depths.append(z)
        positions.append(position)
        turns.append(yaw)
    if arm.dry_run:
        report(f"dry run: {len(poses)} poses checked, nothing moved, no calibration fitted")
        return None
    if len(positions) < 4:
        raise CalibrationError(
            f"the board was found at {len(positions)} of {len(poses)} poses; need at least 4 — see the lines above"
        )
    seen = (np.asarray(pixels), np.asarray(depths))
    serials = (arm.serial, camera.serial)
    if plan.fit_offset:
        result = fit_board_offset(
            *seen, np.asarray(positions), np.asarray(turns), camera.intrinsics, offset, *serials
        )
    else:
        points = board_points(np.asarray(positions), np.asarray(turns), offset)
        result = replace(
            fit_calibration(*seen, points, camera.intrinsics, *serials), board_offset=tuple(offset)
        )
    if result.rmse > plan.max_rmse:
        raise CalibrationError(
            f"the fit's residual is {1000 * result.rmse:.3g} mm over {result.points} poses (limit "
            f"{1000 * plan.max_rmse:.3g} mm): check that the board is flat and firm and that the camera did not "
            "move; nothing was written"
        )
    return result
