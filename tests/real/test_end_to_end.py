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


def test_a_descent_onto_what_the_heightmap_missed_stops_on_contact_and_closes_above_it():
    world = FakeWorld(num_objects=0)
    try:
        cell = _cell(world)
        client = world.cell.client
        shape = client.createCollisionShape(client.GEOM_BOX, halfExtents=[0.025] * 3)
        block = client.createMultiBody(0.1, shape, basePosition=[-0.5, 0.05, 0.025])  # its top at 5 cm
        # The tool 45 mm beside the block along the closing axis (rotation 0: x), so one open pad comes down
        # on its top — on a heightmap that shows nothing there, the plan goes to the lowest height.
        row, col = (round(float(v)) for v in cell.workspace.world_to_pixel(-0.5 + 0.045, 0.05))
        outcome = cell.execute(1, 0, row, col, np.zeros(cell.workspace.shape, np.float32))
        calls = [c for c in world.ur.calls if c[0] in ("moveL", "stopL")]
        stop = next(i for i, c in enumerate(calls) if c[0] == "stopL")
        down, back = calls[stop - 1][1][0], calls[stop + 1][1][0]
        assert down[2] < 0.05 < back[2] < 0.056  # planned into it; stopped on its top, backed off 3 mm
        assert not outcome.grasp_success and outcome.reason == "empty"  # closed above it, holding nothing
        moved, _ = client.getBasePositionAndOrientation(block)
        assert np.linalg.norm(np.subtract(moved, (-0.5, 0.05, 0.025))) < 0.003  # pressed at 20 N, not shoved
    finally:
        world.close()


def test_the_fake_cell_can_stand_on_a_wooden_table_seen_only_in_colour():
    grey, wood = FakeWorld(num_objects=3, seed=2), FakeWorld(num_objects=3, seed=2, table="wood")
    try:
        (rgb_g, depth_g), (rgb_w, depth_w) = grey.realsense_frames(), wood.realsense_frames()
        # the same scene, the same depth (the new table body settles the blocks a few µm differently: an edge
        # pixel may flip between a block and the table)
        assert np.mean(np.abs(depth_w - depth_g) < 1e-3) > 0.99
        table = depth_g > np.percentile(depth_g, 60)  # the farthest pixels: the table
        r, g, b = (np.median(rgb_w[table][:, c]) for c in range(3))
        assert r > g + 15 > b + 30  # brown
        assert abs(int(np.median(rgb_g[table][:, 0])) - int(np.median(rgb_g[table][:, 2]))) < 10  # grey
    finally:
        grey.close()
        wood.close()
    with pytest.raises(ValueError, match="table must be one of"):
        FakeWorld(num_objects=0, table="marble")


def test_the_real_cell_filters_its_heightmap_as_the_simulator_does(world):
    from dataclasses import replace

    from pushgrasp.perception.depth_filter import filter_heightmap

    cell = _cell(world)
    color, raw = cell.observe()
    cell.config = replace(cell.config, depth_filter="median-level")
    again, filtered = cell.observe()  # nothing moved: the same frame, through the filter
    np.testing.assert_array_equal(again, color)
    np.testing.assert_allclose(filtered, filter_heightmap("median-level", color, raw), atol=1e-6)
    with pytest.raises(ValueError, match="depth_filter must be one of"):
        RealCellConfig(depth_filter="blur")
