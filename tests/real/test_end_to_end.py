"""The real path end to end against fakes that speak the devices' protocols, on a simulated table of 10
blocks: RealSense frames → calibrated heightmap → the policy's action → pixel → UR pose → safety checks →
``moveL`` over RTDE → URCap gripper commands over TCP → the grasp detected by the gripper → the object in
the bin. (The learned policy's Q-maps join this path with ``pushgrasp real run``.)"""

import numpy as np
import pytest

from pushgrasp.agents import make_policy
from pushgrasp.geometry.workspace import Workspace
from pushgrasp.real.arm import ArmStopped, URArm
from pushgrasp.real.camera import RealSenseCamera
from pushgrasp.real.cell import RealCellConfig, RealWorkCell
from pushgrasp.real.fakes.world import FakeWorld
from pushgrasp.real.robotiq import RobotiqGripper
from pushgrasp.real.safety import SafetyLimits

pytestmark = pytest.mark.slow  # a simulated UR5 moving through every waypoint

LIMITS = SafetyLimits()  # the table, and home and the bin beside it


@pytest.fixture
def world():
    world = FakeWorld(num_objects=10, seed=3)
    yield world
    world.close()


def _cell(world):
    arm = URArm(
        "127.0.0.1", LIMITS, rtde=world.ur.modules(), speed=0.25, acceleration=1.0, report=lambda _: None
    )
    gripper = RobotiqGripper("127.0.0.1", world.robotiq.port, poll_seconds=0.002)
    gripper.activate()
    assert gripper.calibrate() == (0, 228)  # the fingers' real range, measured
    camera = RealSenseCamera(rs=world.realsense)
    world.calibration.check(arm.serial, camera.serial)
    return RealWorkCell(
        arm, gripper, camera, world.calibration, RealCellConfig(workspace=Workspace(resolution=0.002))
    )


def test_the_real_path_clears_a_simulated_table_of_10_blocks(world):
    cell = _cell(world)
    policy = make_policy("heuristic")
    rng = np.random.default_rng(0)
    grasps = successes = 0
    for _ in range(20):
        color, depth = cell.observe()
        assert color.shape == (224, 224, 3) and depth.max() > 0.02  # the blocks, seen through the camera
        action = policy.act({"color": color, "depth": depth}, rng)
        before = world.objects_left
        outcome = cell.execute(action.primitive, action.rotation, action.row, action.col, depth)
        grasps += action.primitive == 1
        successes += outcome.grasp_success
        # a detected grasp took an object to the bin (a second one pinched with it, or knocked off, goes too)
        assert world.objects_left <= before - outcome.grasp_success
        if world.objects_left == 0:
            break
    assert world.objects_left == 0 and successes >= 8 and grasps <= 15, (successes, grasps)
    moves = [c for c in world.ur.calls if c[0] == "moveL"]
    assert all(LIMITS.table_z + LIMITS.table_margin <= pose[2] for pose, _, _ in (m[1] for m in moves))
    assert "SET POS 228 SPE 255 FOR 150" in world.robotiq.lines  # the gripper closed over the URCap socket


def test_a_protective_stop_mid_grasp_stops_the_run_with_the_pendants_message(world):
    cell = _cell(world)
    color, depth = cell.observe()
    action = make_policy("heuristic").act({"color": color, "depth": depth}, np.random.default_rng(0))
    world.ur.protective_stop_in(2)  # over the spot, above it, then the descent onto the object
    with pytest.raises(ArmStopped, match="protective stop"):
        cell.execute(action.primitive, action.rotation, action.row, action.col, depth)
    sent = len(world.ur.calls)
    with pytest.raises(ArmStopped):  # nothing moves until a person clears it
        cell.observe()
    assert len(world.ur.calls) == sent
