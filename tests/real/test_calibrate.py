"""``pushgrasp real calibrate``'s procedure: the grid, the checks before the first motion, and the whole loop on
the fake cell — the simulated UR5 carries a rendered checkerboard past the simulated D435 — recovering the
camera's true pose; then ``real run`` on that fitted calibration."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cli_helpers import pushgrasp
from pushgrasp.real.arm import URArm
from pushgrasp.real.calibrate import CalibrationPlan, board_positions, calibrate, corner_depth
from pushgrasp.real.calibration import Calibration, CalibrationError
from pushgrasp.real.camera import RealSenseCamera
from pushgrasp.real.fakes.world import BOARD_OFFSET, FakeWorld
from pushgrasp.real.safety import SafetyLimits, UnsafeCommand


def test_the_grid_is_a_serpentine_of_single_steps():
    plan = CalibrationPlan(BOARD_OFFSET, grid=(3, 4, 2))
    points = board_positions(plan)
    assert points.shape == (24, 3)
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    assert steps.max() <= max(np.ptp(points[:, 0]) / 2, np.ptp(points[:, 1]) / 3, np.ptp(points[:, 2])) + 1e-9
    assert len({tuple(p) for p in np.round(points, 6)}) == 24  # every position once
    assert np.allclose(sorted(set(np.round(points[:, 2], 6))), [0.05, 0.2])


@pytest.mark.parametrize(
    "bad, match",
    [
        ({"board_offset": (0.0, np.nan, 0.0)}, "board_offset"),
        ({"grid": (1, 1, 5)}, "grid"),
        ({"heights": (0.2, 0.1)}, "heights"),
        ({"fraction": 0.0}, "fraction"),
        ({"max_rmse": -1.0}, "max_rmse"),
        ({"yaws": (0.0, 2.0)}, "yaws"),
        ({"yaws": (0.0, 0.1)}, "0.3 rad apart"),
    ],
)
def test_bad_plans_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        CalibrationPlan(**{"board_offset": BOARD_OFFSET, **bad})


def test_corner_depth_ignores_holes():
    depth = np.zeros((10, 10), np.float32)
    depth[4:7, 4:7] = 0.6
    depth[5, 5] = 0.0  # no return at the corner itself
    assert corner_depth(depth, (5.2, 4.9)) == pytest.approx(0.6)
    assert corner_depth(np.zeros((10, 10)), (5, 5)) == 0.0


@pytest.fixture(scope="module")
def board_world():
    world = FakeWorld(num_objects=0, board_offset=BOARD_OFFSET)
    yield world
    world.close()


def _devices(world):
    arm = URArm("127.0.0.1", SafetyLimits(), rtde=world.ur.modules(), report=lambda _: None)
    return arm, RealSenseCamera(rs=world.realsense)


@pytest.mark.slow  # the simulated UR5 moves through 18 poses
def test_calibration_on_the_fake_cell_recovers_the_cameras_pose(board_world):
    arm, camera = _devices(board_world)
    skipped = []
    result = calibrate(arm, camera, CalibrationPlan(BOARD_OFFSET, grid=(3, 3, 2)), report=skipped.append)
    truth = board_world.calibration.pose  # the simulated camera's exact pose
    assert result.points == 18 and not skipped
    assert np.linalg.norm(result.pose[:3, 3] - truth[:3, 3]) < 0.002
    angle = np.degrees(Rotation.from_matrix(result.pose[:3, :3] @ truth[:3, :3].T).magnitude())
    assert angle < 0.2 and abs(result.depth_scale - 1.0) < 0.005 and result.rmse < 0.001
    assert result.robot_serial == arm.serial and result.camera_serial == camera.serial


def test_an_unreachable_grid_is_refused_before_the_first_motion(board_world):
    arm, camera = _devices(board_world)
    small_box = SafetyLimits(
        box_min=(-0.75, -0.25, 0.0), box_max=(-0.25, 0.4, 0.1)
    )  # the top layer is above it
    arm.limits = small_box
    calls = len(board_world.ur.calls)
    with pytest.raises(UnsafeCommand, match="outside the workspace box"):
        calibrate(arm, camera, CalibrationPlan(BOARD_OFFSET, grid=(2, 2, 2)))
    assert len(board_world.ur.calls) == calls  # nothing was sent


def test_a_dry_run_prints_every_move_and_fits_nothing(board_world):
    lines = []
    arm = URArm("127.0.0.1", SafetyLimits(), rtde=board_world.ur.modules(), dry_run=True, report=lines.append)
    camera = RealSenseCamera(rs=board_world.realsense)
    assert calibrate(arm, camera, CalibrationPlan(BOARD_OFFSET, grid=(2, 2, 2)), report=lines.append) is None
    assert sum(line.startswith("dry run: moveL(") for line in lines) == 8 and "nothing moved" in lines[-1]


@pytest.mark.slow  # the simulated UR5 moves through 18 poses
def test_a_mis_measured_board_offset_is_fitted(board_world):
    """The board is 1 cm from where the user says: the turns of the tool reveal it, and the pose is still right
    (taken as measured, the whole calibration would be 1 cm off with a residual of zero)."""
    arm, camera = _devices(board_world)
    true = (BOARD_OFFSET[0] + 0.006, BOARD_OFFSET[1] - 0.008, BOARD_OFFSET[2])
    board_world.board_offset = np.asarray(true)  # the board really is there; the plan believes BOARD_OFFSET
    try:
        result = calibrate(arm, camera, CalibrationPlan(BOARD_OFFSET, grid=(3, 3, 2)))
    finally:
        board_world.board_offset = np.asarray(BOARD_OFFSET)
    assert np.linalg.norm(np.subtract(result.board_offset, true)) < 0.001
    assert np.linalg.norm(result.pose[:3, 3] - board_world.calibration.pose[:3, 3]) < 0.002


def test_a_poor_fit_is_refused(board_world):
    arm, camera = _devices(board_world)
    with pytest.raises(CalibrationError, match=r"residual .* \(limit 0\.0001 mm\).* nothing was written"):
        calibrate(arm, camera, CalibrationPlan(BOARD_OFFSET, grid=(2, 2, 2), max_rmse=1e-7))


@pytest.mark.slow  # two subprocesses driving the simulated UR5, one with the shipped model deciding
def test_the_shipped_model_clears_the_fake_table_through_a_fitted_calibration(tmp_path):
    """The issue's end to end: frames → heightmap (through the calibration `real calibrate` fitted) → Q-maps →
    pixel → UR pose → safety checks → moveL over RTDE → URCap gripper commands → grasp detected, 10 blocks."""
    path = tmp_path / "calibration.json"
    result = pushgrasp("real", "calibrate", "--fake-hardware", "--out", path, "--grid", 3, 3, 2, "--yes")
    assert "calibration: 18 poses" in result.stdout
    assert Calibration.load(path).rmse < 0.001
    out = tmp_path / "run"
    pushgrasp("real", "run", "--fake-hardware", "--calibration", path, "--checkpoint", "default", "--objects", 10,
              "--out", out, "--yes", timeout=900)  # fmt: skip
    (trial,) = json.loads((out / "result.json").read_text())["trials"]
    assert trial["cleared"] and trial["grasp_successes"] == 10, trial
    assert (out / "trial-000-qmaps").is_dir()  # the Q-maps of every decision, as evaluate writes them


def test_calibrate_needs_the_board_offset_on_hardware(tmp_path):
    result = pushgrasp(
        "real", "calibrate", "--robot-ip", "10.0.0.2", "--out", tmp_path / "c.json", check=False
    )
    assert result.returncode == 2 and "--board-offset DX DY DZ is required" in result.stderr
