"""Calibration maths on synthetic data: a known camera pose and depth error, a grid of board positions, pixel
and depth noise — the pose comes back within 1 mm and 0.1°, and the file round-trips and is checked."""

import datetime as dt
import json
import math

import numpy as np
import pytest

from pushgrasp.real.calibration import (
    Calibration,
    CalibrationError,
    board_points,
    deproject,
    fit_board_offset,
    fit_calibration,
    rigid_transform,
    synthetic_observations,
)

K = np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])  # a D435's colour stream, 640×480


def _rotation(axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    a = math.radians(degrees)
    x = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(a) * x + (1 - math.cos(a)) * x @ x


def _camera_pose():
    """Camera 0.55 m above VPG's workspace centre, looking down with a 12° tilt: camera → base."""
    pose = np.eye(4)
    down = np.diag([1.0, -1.0, -1.0])  # optical axis −z of the base
    pose[:3, :3] = _rotation([1, 0.3, 0], 12) @ down
    pose[:3, 3] = [-0.5, 0.05, 0.55]
    return pose


def _observations(pose, depth_error, rng):
    return synthetic_observations(pose, K, rng, depth_error)


def _angle_degrees(a, b):
    cos = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
    return math.degrees(math.acos(min(1.0, max(-1.0, cos))))


def test_a_known_pose_and_depth_scale_are_recovered_within_1_mm_and_0_1_degree():
    rng = np.random.default_rng(0)
    truth = _camera_pose()
    pixels, depths, robot = _observations(truth, 1.03, rng)
    depths[5] = 0.0  # a pose where the board's corner had no depth: dropped
    calibration = fit_calibration(pixels, depths, robot, K, robot_serial="20235500001", camera_serial="0421")
    assert calibration.points == len(robot) - 1
    assert np.linalg.norm(calibration.pose[:3, 3] - truth[:3, 3]) < 0.001
    assert _angle_degrees(calibration.pose, truth) < 0.1
    assert calibration.depth_scale == pytest.approx(1.03, rel=0.002)
    assert calibration.rmse < 0.001


def test_rigid_transform_is_exact_on_noise_free_points_and_never_a_reflection():
    rng = np.random.default_rng(1)
    source = rng.uniform(-1, 1, (10, 3))
    truth = _camera_pose()
    target = source @ truth[:3, :3].T + truth[:3, 3]
    np.testing.assert_allclose(rigid_transform(source, target), truth, atol=1e-12)
    mirrored = source * [1, 1, -1]  # the best proper rotation, not the reflection that fits exactly
    assert np.linalg.det(rigid_transform(source, mirrored)[:3, :3]) == pytest.approx(1.0)
    with pytest.raises(CalibrationError, match="on a line"):
        line = np.outer(np.arange(5.0), [1, 2, 3])
        rigid_transform(line, line)


def test_deproject_inverts_the_projection():
    points = np.array([[0.1, -0.05, 0.5], [-0.2, 0.1, 0.8]])
    pixels = (points @ K.T)[:, :2] / points[:, 2:3]
    np.testing.assert_allclose(deproject(pixels, points[:, 2], K), points, atol=1e-12)


def test_too_little_data_is_refused_naming_what_is_missing():
    rng = np.random.default_rng(2)
    pixels, depths, robot = _observations(_camera_pose(), 1.0, rng)
    with pytest.raises(CalibrationError, match="only 3 poses saw the board"):
        fit_calibration(pixels[:3], depths[:3], robot[:3], K)
    with pytest.raises(CalibrationError, match="one pixel, depth and robot point per pose"):
        fit_calibration(pixels, depths[:-1], robot, K)


def test_the_file_round_trips_and_is_checked_against_the_cell(tmp_path):
    rng = np.random.default_rng(3)
    calibration = fit_calibration(*_observations(_camera_pose(), 1.0, rng), K, "ROBOT-A", "CAM-A")
    path = calibration.save(tmp_path / "calibration.json")
    loaded = Calibration.load(path)
    assert loaded == calibration and oct(path.stat().st_mode & 0o777) == "0o644"
    loaded.check("ROBOT-A", "CAM-A")
    with pytest.raises(CalibrationError, match="robot 'ROBOT-A', this is 'ROBOT-B'"):
        loaded.check("ROBOT-B", "CAM-A")
    with pytest.raises(CalibrationError, match="camera 'CAM-A', this is 'CAM-B'"):
        loaded.check("ROBOT-A", "CAM-B")
    later = dt.datetime.fromisoformat(loaded.created) + dt.timedelta(days=45)
    with pytest.raises(CalibrationError, match="45 days old"):
        loaded.check("ROBOT-A", "CAM-A", now=later)
    (tmp_path / "other.json").write_text('{"format": "something/1"}')
    with pytest.raises(CalibrationError, match=r"not a pushgrasp\.calibration/1 file"):
        Calibration.load(tmp_path / "other.json")


def test_a_mis_measured_board_offset_is_fitted_when_the_tool_turns():
    """The board sits at (−0.12, 0.01, 0) from the tool; the user measured (−0.11, 0, 0). Taken as measured, the
    calibration is off by the error (a residual of zero hides it at one yaw); fitted, it is right again."""
    rng = np.random.default_rng(5)
    truth, true_offset, measured = _camera_pose(), np.array([-0.12, 0.01, 0.0]), np.array([-0.11, 0.0, 0.0])
    pixels, depths, boards = _observations(truth, 1.0, rng)
    yaws = np.resize([-math.pi / 4, 0.0, math.pi / 4, 0.0], len(boards))
    tools = boards - board_points(np.zeros_like(boards), yaws, true_offset)
    fitted = fit_board_offset(pixels, depths, tools, yaws, K, measured)
    assert np.linalg.norm(np.subtract(fitted.board_offset, true_offset)) < 0.0005
    assert (
        np.linalg.norm(fitted.pose[:3, 3] - truth[:3, 3]) < 0.001 and _angle_degrees(fitted.pose, truth) < 0.1
    )
    as_measured = fit_calibration(pixels, depths, board_points(tools, yaws, measured), K)
    assert as_measured.rmse > 5 * fitted.rmse  # with the turns, a wrong offset shows in the residual
    with pytest.raises(CalibrationError, match=r"turned by 0\.0°"):
        fit_board_offset(pixels, depths, tools, np.zeros(len(tools)), K, measured)


def _saved(tmp_path):
    """A fitted calibration saved to ``tmp_path/c.json``: its path and its JSON."""
    rng = np.random.default_rng(3)
    path = fit_calibration(*_observations(_camera_pose(), 1.0, rng), K).save(tmp_path / "c.json")
    return path, json.loads(path.read_text())


def test_a_file_without_a_board_offset_still_loads(tmp_path):
    """Files written before the offset was recorded (the same format) load with an empty one."""
    path, data = _saved(tmp_path)
    del data["board_offset"]
    path.write_text(json.dumps(data))
    assert Calibration.load(path).board_offset == ()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"camera_pose": [[float("nan")] * 4] * 4}, "'camera_pose' must be a 4×4 matrix of finite numbers"),
        ({"camera_pose": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}, r"got shape \(3, 3\)"),
        ({"camera_pose": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "not a rigid transform"),
        ({"intrinsics": None}, "'intrinsics' must be a 3×3 matrix"),
        ({"depth_scale": "x"}, r"'depth_scale' must be a number in \[0.5, 2\], got 'x'"),
        ({"created": "garbage"}, "'created' must be an ISO 8601 time"),
        ({"created": "2099-01-01T00:00:00+00:00"}, "lies in the future"),
        ({"points": -1}, "'points' must be a whole number"),
        ({"board_offset": [1, 2]}, "'board_offset' must be three finite numbers"),
        ({"extra": 1}, r"unknown keys \['extra'\]"),
    ],
)
def test_every_field_of_a_calibration_file_is_checked_on_loading(tmp_path, change, message):
    path, data = _saved(tmp_path)
    path.write_text(json.dumps({**data, **change}))
    with pytest.raises(CalibrationError, match=message) as error:
        Calibration.load(path)
    assert str(path) in str(error.value)


def test_a_missing_field_and_bytes_that_are_not_text_are_named(tmp_path):
    path, data = _saved(tmp_path)
    del data["intrinsics"]
    path.write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match="'intrinsics' is missing"):
        Calibration.load(path)
    path.write_bytes(b"\xff\xfe{")
    with pytest.raises(CalibrationError, match="cannot read calibration"):
        Calibration.load(path)
