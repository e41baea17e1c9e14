"""Robots: registry, gripper stroke, tool point, reach, moves, parking, error handling."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from pushgrasp.geometry.workspace import VPG_WORKSPACE
from pushgrasp.sim.client import create_client
from pushgrasp.sim.robots import ROBOTS, UR5, FloatingGripper, Robot, make_robot
from pushgrasp.sim.robots.base import wrap_half_turn
from pushgrasp.sim.robots.floating import floating_urdf_path
from pushgrasp.sim.robots.gripper import DEFAULT_GRIPPER, FINGER_LINKS, joint_and_link_indices
from pushgrasp.sim.robots.ur5 import HOME, _model
from pushgrasp.sim.table import create_table

WS = VPG_WORKSPACE
FREE = (-0.5, 0.0, 0.3)
"""A tool position in free space over the workspace centre."""


@pytest.fixture(params=sorted(ROBOTS))
def scene(request):
    client = create_client()
    table = create_table(client, WS)
    robot = make_robot(request.param)
    robot.load(client, WS)
    yield client, robot, table
    client.disconnect()


@pytest.fixture
def ur5_scene():
    client = create_client()
    create_table(client, WS)
    robot = make_robot("ur5")
    robot.load(client, WS)
    yield client, robot
    client.disconnect()


def test_registry_names_and_types():
    assert set(ROBOTS) == {"floating", "ur5"}
    assert isinstance(make_robot("floating"), FloatingGripper)
    assert isinstance(make_robot("ur5"), UR5)
    for name in ROBOTS:
        assert isinstance(make_robot(name), Robot)


def test_unknown_robot_lists_known_names():
    with pytest.raises(ValueError, match=r"'panda'.*floating, ur5"):
        make_robot("panda")


def test_unloaded_robot_says_so():
    with pytest.raises(RuntimeError, match="load"):
        make_robot("ur5").gripper_width()


def test_generated_urdfs_are_cached_and_self_contained():
    path = floating_urdf_path()
    assert Path(path).is_file() and floating_urdf_path() == path
    ur5_path, _ = _model(DEFAULT_GRIPPER)
    text = Path(ur5_path).read_text()
    assert "package://" not in text and ".dae" not in text
    meshes = re.findall(r'filename="([^"]+)"', text)
    assert len(meshes) >= 14  # visual + collision of 7 links
    assert all(Path(m).is_file() and m.endswith(".stl") for m in meshes)


def test_gripper_stroke(scene):
    _, robot, _ = scene
    assert robot.teleport_tool(FREE, 0.3)
    assert robot.close_gripper(100) == pytest.approx(0.0, abs=1e-3)
    assert robot.open_gripper(100) == pytest.approx(DEFAULT_GRIPPER.stroke, abs=1e-3)
    assert robot.gripper_width() == pytest.approx(0.085, abs=1e-3)
    assert robot.close_gripper(100) <= 1e-3
    # The fingers stayed where the tool is: the free-space gripper motion did not move the tool.
    np.testing.assert_allclose(robot.tool_position(), FREE, atol=2e-3)


def test_fingers_close_at_the_2f85s_speed(scene):
    """A full close takes the 2F-85's 85 mm / (2 × 0.15 m/s) = 0.28 s, not a faster simulation's."""
    client, robot, _ = scene
    assert robot.teleport_tool(FREE, 0.0, gripper_width=DEFAULT_GRIPPER.stroke)
    steps = robot.steps
    robot.close_gripper(200)
    seconds = (robot.steps - steps) * client.getPhysicsEngineParameters()["fixedTimeStep"]
    assert DEFAULT_GRIPPER.finger_speed == 0.15
    assert 0.28 <= seconds < 0.35


def test_pads_squeezing_nothing_any_more_close_no_faster_than_the_fingers_move(scene):
    """Squeezing a cube, then the cube gone (a corner slipping out): the hold closes the rest of the way at
    the finger speed, not in one snap that would throw whatever the pads meet."""
    client, robot, _ = scene
    shape = client.createCollisionShape(client.GEOM_BOX, halfExtents=[0.025] * 3)
    cube = client.createMultiBody(0.1, shape, -1, [FREE[0], FREE[1], FREE[2] + 0.02])
    client.changeDynamics(cube, -1, mass=0.0)  # fixed in place while squeezed
    assert robot.teleport_tool(FREE, 0.0, gripper_width=DEFAULT_GRIPPER.stroke)
    assert robot.close_gripper(200) == pytest.approx(0.05, abs=0.003)
    client.removeBody(cube)
    dt = client.getPhysicsEngineParameters()["fixedTimeStep"]
    widths = [robot.gripper_width()]
    for _ in range(20):
        client.stepSimulation()
        widths.append(robot.gripper_width())
    assert widths[-1] < widths[0] - 0.005  # it does go on closing ...
    assert max(-np.diff(widths)) <= 2 * DEFAULT_GRIPPER.finger_speed * dt * 1.1  # ... at two fingers' speed


@pytest.mark.parametrize("yaw", [0.0, 0.7, 2.0, -2.9])
def test_tool_point_is_between_fingertips(scene, yaw):
    client, robot, _ = scene
    target = np.array([-0.45, 0.1, 0.2])
    assert robot.teleport_tool(target, yaw, gripper_width=0.06)
    _, links = joint_and_link_indices(client, robot.body_id)
    boxes = [np.array(client.getAABB(robot.body_id, links[name])) for name in FINGER_LINKS]
    centres = [box.mean(axis=0) for box in boxes]
    np.testing.assert_allclose(robot.tool_position(), target, atol=1.5e-3)
    np.testing.assert_allclose(0.5 * (centres[0] + centres[1])[:2], target[:2], atol=1.5e-3)
    for box in boxes:
        assert box[0, 2] == pytest.approx(target[2], abs=1.5e-3)  # fingertip bottom at the tool point
    spread = centres[0][:2] - centres[1][:2]
    opening = math.atan2(spread[1], spread[0])
    assert abs(wrap_half_turn(opening - yaw)) < 0.01
    assert np.linalg.norm(spread) == pytest.approx(0.06 + DEFAULT_GRIPPER.finger_thickness, abs=2e-3)
    assert abs(wrap_half_turn(robot.tool_yaw() - yaw)) < 0.02


def test_move_tool_follows_a_straight_line(scene):
    client, robot, _ = scene
    a, b = np.array([-0.60, -0.10, 0.15]), np.array([-0.40, 0.12, 0.05])
    assert robot.teleport_tool(a, 0.2)
    seen = []
    step = client.stepSimulation

    def recording_step():
        step()
        seen.append(robot.tool_position())

    client.stepSimulation = recording_step
    try:
        steps0 = robot.steps
        assert robot.move_tool(b, 0.2 + math.pi / 8, speed=0.3, max_steps=400)
    finally:
        del client.stepSimulation
    seen = np.array(seen)
    assert robot.steps - steps0 == len(seen) and 50 < len(seen) < 400
    direction = (b - a) / np.linalg.norm(b - a)
    off_line = np.linalg.norm((seen - a) - np.outer((seen - a) @ direction, direction), axis=1)
    assert off_line.max() < 3e-3
    np.testing.assert_allclose(seen[-1], b, atol=3e-3)
    assert abs(wrap_half_turn(robot.tool_yaw() - (0.2 + math.pi / 8))) < 0.03


def test_move_tool_budget_runs_out(scene):
    _, robot, _ = scene
    assert robot.teleport_tool((-0.6, -0.1, 0.2), 0.0)
    assert not robot.move_tool((-0.4, 0.1, 0.2), 0.0, speed=0.3, max_steps=10)
    assert robot.steps >= 10


def test_move_into_table_is_blocked(scene):
    _, robot, _ = scene
    assert robot.teleport_tool((-0.5, 0.0, 0.04), 0.0, gripper_width=0.0)
    steps0 = robot.steps
    assert not robot.move_tool((-0.5, 0.0, -0.06), 0.0, speed=0.3, max_steps=500)
    assert robot.steps - steps0 < 200  # gave up early instead of pressing on for the whole budget
    assert robot.tool_position()[2] > -0.005


def test_unreachable_targets_return_false(scene):
    _, robot, _ = scene
    assert robot.teleport_tool(FREE, 0.0)
    before = robot.tool_position()
    steps0 = robot.steps
    far = (3.0, 0.0, 0.1)
    assert not robot.reachable(far, 0.0)
    assert not robot.teleport_tool(far, 0.0)
    assert not robot.move_tool(far, 0.0, speed=0.3, max_steps=100)
    np.testing.assert_allclose(robot.tool_position(), before, atol=1e-6)
    assert robot.steps == steps0


def test_ur5_beyond_reach(ur5_scene):
    _, robot = ur5_scene
    for target in [(-1.2, 0.0, 0.05), (-0.2, 0.95, 0.05), (-0.5, 0.0, 1.1)]:
        assert not robot.reachable(target, 0.0)
        assert not robot.teleport_tool(target, 0.0)


@pytest.mark.parametrize(
    "call",
    [
        lambda r: r.teleport_tool((math.nan, 0.0, 0.1), 0.0),
        lambda r: r.teleport_tool((-0.5, 0.0), 0.0),
        lambda r: r.teleport_tool((-0.5, 0.0, 0.1), math.inf),
        lambda r: r.move_tool((-0.5, 0.0, 0.1), 0.0, speed=0.0, max_steps=10),
        lambda r: r.move_tool((-0.5, 0.0, 0.1), 0.0, speed=math.nan, max_steps=10),
        lambda r: r.move_tool((-0.5, 0.0, 0.1), 0.0, speed=0.3, max_steps=0),
        lambda r: r.close_gripper(0),
    ],
)
def test_invalid_inputs_raise(scene, call):
    _, robot, _ = scene
    with pytest.raises(ValueError):
        call(robot)


def test_park_is_out_of_view(scene):
    client, robot, table = scene
    assert robot.teleport_tool((-0.5, 0.0, 0.05), 0.0)
    robot.park()
    grown = WS.shrunk(-0.02)
    for link in range(-1, client.getNumJoints(robot.body_id)):
        (x0, y0, z0), (x1, y1, _) = client.getAABB(robot.body_id, link)
        over_workspace = x1 > grown.x_min and x0 < grown.x_max and y1 > grown.y_min and y0 < grown.y_max
        assert not over_workspace or z0 > 0.75, f"link {link} hangs over the workspace"
    client.stepSimulation()
    assert not client.getContactPoints(robot.body_id, table)


def test_ur5_forward_kinematics_matches_pybullet(ur5_scene):
    client, robot = ur5_scene
    rng = np.random.default_rng(3)
    for q in [HOME, *rng.uniform(-2.5, 2.5, size=(5, 6))]:
        robot._set_joints(q)
        state = client.getLinkState(robot.body_id, robot.tool_link, computeForwardKinematics=True)
        pose = robot.kinematics.tool_pose(q)
        np.testing.assert_allclose(pose[:3, 3], state[4], atol=1e-6)
        np.testing.assert_allclose(pose[:3, :3].ravel(), client.getMatrixFromQuaternion(state[5]), atol=1e-6)


def test_ur5_reaches_workspace_at_all_rotations(ur5_scene):
    _, robot = ur5_scene
    yaws = [k * math.pi / 8 for k in range(16)]
    misses = []
    for x in np.linspace(WS.x_min, WS.x_max, 5):
        for y in np.linspace(WS.y_min, WS.y_max, 5):
            for z in (0.01, 0.05, 0.25):  # push, grasp and approach heights
                for yaw in yaws:
                    ok = robot.teleport_tool((x, y, z), yaw)
                    err = np.linalg.norm(robot.tool_position() - (x, y, z))
                    turn = abs(wrap_half_turn(robot.tool_yaw() - yaw))
                    if not (ok and err < 2e-3 and turn < 0.02):
                        misses.append((x, y, z, yaw))
    assert not misses, f"{len(misses)} unreachable poses, e.g. {misses[:3]}"


def test_ur5_moves_at_the_workspace_corners(ur5_scene):
    _, robot = ur5_scene
    corners = [(WS.x_min, WS.y_min), (WS.x_min, WS.y_max), (WS.x_max, WS.y_min), (WS.x_max, WS.y_max)]
    for x, y in corners:
        for k in range(0, 16, 3):
            yaw = k * math.pi / 8
            assert robot.teleport_tool((x, y, 0.1), yaw)
            # Down to push height while turning by one rotation step, as a physical move.
            assert robot.move_tool((x, y, 0.01), yaw + math.pi / 8, speed=0.3, max_steps=200), (x, y, k)
