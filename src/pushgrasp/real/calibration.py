"""Camera-to-robot calibration, as VPG's ``calibrate.py`` does it, in pure numpy: the arm holds a checkerboard
at a grid of known tool positions; the camera sees the board's centre corner at a pixel and a depth; the
camera pose is the rigid transform that best maps the deprojected corners onto the tool positions (Kabsch /
SVD), and the depth scale is the factor on the camera's depth that makes that fit best (a RealSense's
depth is a few per cent off; VPG optimises the same factor). Where the tool turned between poses,
:func:`fit_board_offset` also fits where the board sits on the tool in x and y (VPG takes it as measured: an
error in it moves the whole calibration by as much, unseen, since at one yaw it is a constant shift).

The result is one JSON file (:class:`Calibration`) that ``pushgrasp real run`` loads and checks: its age,
and that the robot and camera it was made with are the ones connected.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize, minimize_scalar

from pushgrasp.checks import is_number
from pushgrasp.io import atomic_write_json

__all__ = [
    "CALIBRATION_FORMAT",
    "Calibration",
    "CalibrationError",
    "board_points",
    "deproject",
    "fit_board_offset",
    "fit_calibration",
    "pose_error",
    "rigid_transform",
    "synthetic_observations",
]

CALIBRATION_FORMAT = "pushgrasp.calibration/1"
DEPTH_SCALE_RANGE = (0.8, 1.2)
"""The depth corrections searched: a depth stream off by more than 20 % is a wrong depth unit, not noise."""


class CalibrationError(ValueError):
    """Calibration data that cannot give a pose, or a calibration file that does not fit this cell."""


def rigid_transform(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The 4×4 rotation + translation ``T`` minimising ``Σ ‖R·sᵢ + t − tᵢ‖²`` over paired ``(N, 3)`` points
    (Kabsch: SVD of the centred cross-covariance, with the reflection removed)."""
    source, target = np.asarray(source, np.float64), np.asarray(target, np.float64)
    if source.shape != target.shape or source.ndim != 2 or source.shape[1] != 3:
        raise CalibrationError(f"need paired (N, 3) point sets, got {source.shape} and {target.shape}")
    if len(source) < 3 or not (np.isfinite(source).all() and np.isfinite(target).all()):
        raise CalibrationError(f"need at least 3 finite point pairs, got {len(source)}")
    cs, ct = source.mean(axis=0), target.mean(axis=0)
    u, sigma, vt = np.linalg.svd((source - cs).T @ (target - ct))
    if sigma[1] < 1e-9 * max(sigma[0], 1e-12):
        raise CalibrationError("the points lie on a line: move the board over a grid, not along one axis")
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rotation, ct - rotation @ cs
    return pose


def deproject(pixels: np.ndarray, depths: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    """Camera-frame points ``(N, 3)`` of ``(N, 2)`` pixels ``(col, row)`` at depths ``(N,)`` (metres along
    the optical axis, OpenCV frame) through the 3×3 ``intrinsics``."""
    pixels, depths = np.asarray(pixels, np.float64), np.asarray(depths, np.float64).reshape(-1)
    k = np.asarray(intrinsics, np.float64)
    if pixels.ndim != 2 or pixels.shape[1] != 2 or len(pixels) != len(depths) or k.shape != (3, 3):
        raise CalibrationError(
            f"need (N, 2) pixels, (N,) depths and 3×3 intrinsics, got {pixels.shape}, {depths.shape}, {k.shape}"
        )
    rays = np.linalg.solve(k, np.column_stack([pixels, np.ones(len(pixels))]).T).T
    return rays * depths[:, None]


@dataclass(frozen=True)
class Calibration:
    """The camera's pose in the robot's base frame and the depth correction, with where they came from."""

    camera_pose: tuple[tuple[float, ...], ...]
    """4×4 camera-to-robot-base transform (OpenCV camera frame)."""
    depth_scale: float
    """Multiply the camera's depth by this (on top of the device's own depth unit)."""
    rmse: float
    """Root-mean-square distance, metres, between the fitted corners and the tool positions."""
    points: int
    intrinsics: tuple[tuple[float, ...], ...]
    robot_serial: str = ""
    camera_serial: str = ""
    created: str = ""
    """UTC, ISO 8601."""
    board_offset: tuple[float, ...] = ()
    """The board's centre from the tool point (base axes at yaw 0) that the fit used, if it was fitted."""
    format: str = CALIBRATION_FORMAT

    @property
    def pose(self) -> np.ndarray:
        return np.asarray(self.camera_pose, np.float64)

    def save(self, path: str | os.PathLike[str]) -> Path:
        return atomic_write_json(path, asdict(self))

    @classmethod
    def load(cls, path: str | os.PathLike[str], now: dt.datetime | None = None) -> Calibration:
        """The calibration in ``path``, every field checked (:class:`CalibrationError` naming the file and the
        field) before a command touches a device."""
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            raise CalibrationError(f"cannot read calibration {str(path)!r}: {error}") from error
        if not isinstance(data, dict) or data.get("format") != CALIBRATION_FORMAT:
            got = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise CalibrationError(f"{str(path)!r} is not a {CALIBRATION_FORMAT} file (format {got!r})")
        return _checked(data, str(path), now or dt.datetime.now(dt.timezone.utc))

    def check(
        self,
        robot_serial: str,
        camera_serial: str,
        max_age_days: float = 30.0,
        now: dt.datetime | None = None,
    ) -> None:
        """Refuse a calibration made with another robot or camera, or older than ``max_age_days`` (a camera
        mount drifts; recalibrate)."""
        if self.robot_serial and robot_serial and self.robot_serial != robot_serial:
            raise CalibrationError(
                f"the calibration was made with robot {self.robot_serial!r}, this is {robot_serial!r}: "
                "run `pushgrasp real calibrate` on this cell"
            )
        if self.camera_serial and camera_serial and self.camera_serial != camera_serial:
            raise CalibrationError(
                f"the calibration was made with camera {self.camera_serial!r}, this is {camera_serial!r}: "
                "run `pushgrasp real calibrate` on this cell"
            )
        now = now or dt.datetime.now(dt.timezone.utc)
        age = (now - dt.datetime.fromisoformat(self.created)).total_seconds() / 86400
        if age > max_age_days:
            raise CalibrationError(
                f"the calibration is {age:.0f} days old (limit {max_age_days:g}): run `pushgrasp real calibrate`"
            )


def _matrix(data: dict[str, Any], key: str, shape: tuple[int, int], where: str) -> np.ndarray:
    try:
        value = np.asarray(data[key], dtype=np.float64)
    except KeyError:
        raise CalibrationError(f"{where}: {key!r} is missing") from None
    except (TypeError, ValueError):
        raise CalibrationError(
            f"{where}: {key!r} must be a {shape[0]}×{shape[1]} matrix of numbers"
        ) from None
    if value.shape != shape or not np.isfinite(value).all():
        raise CalibrationError(
            f"{where}: {key!r} must be a {shape[0]}×{shape[1]} matrix of finite numbers, got shape "
            f"{value.shape}{'' if np.isfinite(value).all() else ' with NaN or inf'}"
        )
    return value


def _number(data: dict[str, Any], key: str, where: str, low: float, high: float) -> float:
    value = data.get(key)
    if not is_number(value) or not low <= value <= high:
        raise CalibrationError(f"{where}: {key!r} must be a number in [{low:g}, {high:g}], got {value!r}")
    return float(value)


def _checked(data: dict[str, Any], where: str, now: dt.datetime) -> Calibration:
    """A :class:`Calibration` from a loaded file's dict, every field checked."""
    known = {f.name for f in fields(Calibration)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise CalibrationError(f"{where}: unknown keys {unknown}; a calibration has {sorted(known)}")
    pose = _matrix(data, "camera_pose", (4, 4), where)
    if not np.allclose(pose[3], (0, 0, 0, 1)) or not np.allclose(
        pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-4
    ):
        raise CalibrationError(f"{where}: 'camera_pose' is not a rigid transform (rotation and translation)")
    k = _matrix(data, "intrinsics", (3, 3), where)
    if not (k[0, 0] > 0 and k[1, 1] > 0):
        raise CalibrationError(
            f"{where}: 'intrinsics' must have positive focal lengths, got {k[0, 0]:g}, {k[1, 1]:g}"
        )
    scale = _number(data, "depth_scale", where, 0.5, 2.0)  # a D4xx's depth is off by a few % at most
    rmse = _number(data, "rmse", where, 0.0, 1.0)
    points = data.get("points")
    if isinstance(points, bool) or not isinstance(points, int) or points < 0:
        raise CalibrationError(f"{where}: 'points' must be a whole number >= 0, got {points!r}")
    for key in ("robot_serial", "camera_serial", "created"):
        if not isinstance(data.get(key, ""), str):
            raise CalibrationError(f"{where}: {key!r} must be a string, got {data[key]!r}")
    try:
        created = dt.datetime.fromisoformat(data.get("created", ""))
    except ValueError:
        raise CalibrationError(
            f"{where}: 'created' must be an ISO 8601 time (pushgrasp real calibrate writes one), "
            f"got {data.get('created')!r}"
        ) from None
    if created.tzinfo is None:
        created = created.replace(tzinfo=dt.timezone.utc)
    if created > now + dt.timedelta(days=1):
        raise CalibrationError(f"{where}: 'created' {data['created']!r} lies in the future; check the file")
    offset = data.get("board_offset", ())
    try:
        offset = tuple(float(v) for v in offset)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: 'board_offset' must be three numbers, got {offset!r}") from None
    if offset and (len(offset) != 3 or not all(math.isfinite(v) for v in offset)):
        raise CalibrationError(f"{where}: 'board_offset' must be three finite numbers, got {offset!r}")
    return Calibration(
        camera_pose=tuple(tuple(float(v) for v in row) for row in pose),
        depth_scale=scale,
        rmse=rmse,
        points=points,
        intrinsics=tuple(tuple(float(v) for v in row) for row in k),
        robot_serial=data.get("robot_serial", ""),
        camera_serial=data.get("camera_serial", ""),
        created=data.get("created", ""),
        board_offset=offset,
    )


def pose_error(pose: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """How far the 4×4 ``pose`` is from ``truth``: (translation, metres; rotation, degrees)."""
    pose, truth = np.asarray(pose, np.float64), np.asarray(truth, np.float64)
    cos = (np.trace(pose[:3, :3].T @ truth[:3, :3]) - 1) / 2
    return float(np.linalg.norm(pose[:3, 3] - truth[:3, 3])), math.degrees(
        math.acos(min(1.0, max(-1.0, cos)))
    )


def _fit(points_camera: np.ndarray, robot_points: np.ndarray, scale: float) -> tuple[np.ndarray, float]:
    pose = rigid_transform(points_camera * scale, robot_points)
    moved = (points_camera * scale) @ pose[:3, :3].T + pose[:3, 3]
    return pose, float(np.sqrt(np.mean(np.sum((moved - robot_points) ** 2, axis=1))))


def fit_calibration(
    pixels: np.ndarray,
    depths: np.ndarray,
    robot_points: np.ndarray,
    intrinsics: np.ndarray,
    robot_serial: str = "",
    camera_serial: str = "",
) -> Calibration:
    """The camera pose and depth scale from corners seen at ``pixels`` ``(N, 2)`` with ``depths`` ``(N,)``
    while the board's centre was at ``robot_points`` ``(N, 3)`` (base frame, metres). Pixels without a depth
    (0 or not finite) are dropped; fewer than 4 left, or a degenerate grid, is a :class:`CalibrationError`."""
    pixels, depths = np.asarray(pixels, np.float64), np.asarray(depths, np.float64).reshape(-1)
    robot_points = np.asarray(robot_points, np.float64)
    if len(pixels) != len(depths) or len(pixels) != len(robot_points):
        raise CalibrationError(
            f"need one pixel, depth and robot point per pose, got {len(pixels)}, {len(depths)}, {len(robot_points)}"
        )
    keep = np.isfinite(depths) & (depths > 0) & np.isfinite(pixels).all(axis=1)
    if keep.sum() < 4:
        raise CalibrationError(f"only {int(keep.sum())} poses saw the board with a depth; need at least 4")
    camera_points = deproject(pixels[keep], depths[keep], intrinsics)
    targets = robot_points[keep]
    best = minimize_scalar(
        lambda s: _fit(camera_points, targets, s)[1], bounds=DEPTH_SCALE_RANGE, method="bounded",
        options={"xatol": 1e-7},
    )  # fmt: skip
    scale = float(best.x)
    pose, rmse = _fit(camera_points, targets, scale)
    return Calibration(
        camera_pose=tuple(tuple(float(v) for v in row) for row in pose),
        depth_scale=scale,
        rmse=rmse,
        points=int(keep.sum()),
        intrinsics=tuple(tuple(float(v) for v in row) for row in np.asarray(intrinsics, np.float64)),
        robot_serial=robot_serial,
        camera_serial=camera_serial,
        created=dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
    )


def board_points(tool_positions: np.ndarray, yaws: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Where a board fixed at ``offset`` from the tool point (base axes at yaw 0) is, for the tool at
    ``tool_positions`` ``(N, 3)`` turned by ``yaws`` ``(N,)`` about the vertical."""
    c, s = np.cos(yaws), np.sin(yaws)
    dx, dy, dz = np.asarray(offset, np.float64)
    return np.asarray(tool_positions, np.float64) + np.column_stack([c * dx - s * dy, s * dx + c * dy,
                                                                      np.full(len(c), dz)])  # fmt: skip


def fit_board_offset(
    pixels: np.ndarray,
    depths: np.ndarray,
    tool_positions: np.ndarray,
    yaws: np.ndarray,
    intrinsics: np.ndarray,
    offset: np.ndarray,
    robot_serial: str = "",
    camera_serial: str = "",
) -> Calibration:
    """:func:`fit_calibration` with the board's x and y offset from the tool fitted too, starting from the
    measured ``offset`` (its height is kept: a turn about the vertical cannot reveal it). Needs poses at
    yaws at least 0.3 rad apart."""
    yaws = np.asarray(yaws, np.float64).reshape(-1)
    if np.ptp(yaws) < 0.3:
        raise CalibrationError(
            f"the tool turned by {np.degrees(np.ptp(yaws)):.1f}° over the poses; fitting the board's offset needs "
            "at least 17°"
        )
    offset = np.asarray(offset, np.float64)

    def fit(xy: np.ndarray) -> Calibration:
        points = board_points(tool_positions, yaws, (xy[0], xy[1], offset[2]))
        return fit_calibration(pixels, depths, points, intrinsics, robot_serial, camera_serial)

    start = offset[:2]
    best = minimize(
        lambda xy: fit(xy).rmse, start, method="Nelder-Mead",
        options={"initial_simplex": [start, np.add(start, (0.01, 0.0)), np.add(start, (0.0, 0.01))], "xatol": 1e-6,
                 "fatol": 1e-9, "maxiter": 400},
    )  # fmt: skip
    result = fit(best.x)
    fitted = (float(best.x[0]), float(best.x[1]), float(offset[2]))
    return replace(result, board_offset=fitted)


def synthetic_observations(
    camera_pose: np.ndarray,
    intrinsics: np.ndarray,
    rng: np.random.Generator,
    depth_error: float = 1.0,
    pixel_noise: float = 0.2,
    depth_noise: float = 0.0005,
    grid: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What :func:`fit_calibration` would see from a camera at ``camera_pose`` (camera → base) whose depth
    reads ``1 / depth_error`` of the truth: pixels with ``pixel_noise`` px and depths with ``depth_noise`` m of
    Gaussian noise of the board's centre at each point of ``grid`` (default: 4 × 4 × 3 over VPG's workspace,
    5–20 cm above the table). Returns ``(pixels, depths, robot_points)`` — for tests and the benchmark."""
    if grid is None:
        grid = (np.linspace(-0.65, -0.35, 4), np.linspace(-0.15, 0.15, 4), np.array([0.05, 0.12, 0.2]))
    xs, ys, zs = grid
    robot = np.array([(x, y, z) for x in xs for y in ys for z in zs], dtype=np.float64)
    inverse = np.linalg.inv(np.asarray(camera_pose, np.float64))
    camera = robot @ inverse[:3, :3].T + inverse[:3, 3]
    if (camera[:, 2] <= 0).any():
        raise CalibrationError("some grid points are behind the camera")
    pixels = (camera @ np.asarray(intrinsics, np.float64).T)[:, :2] / camera[:, 2:3]
    pixels = pixels + rng.normal(0.0, pixel_noise, pixels.shape)
    depths = camera[:, 2] / depth_error + rng.normal(0.0, depth_noise, len(camera))
    return pixels, depths, robot
