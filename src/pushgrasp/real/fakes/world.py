"""A simulated table behind the real devices' protocols: the fake ur-rtde drives the simulated UR5, the fake
URCap closes the simulated fingers and reports what they hold, the fake RealSense renders the scene with
a D435's intrinsics — so the whole real path (frames → calibrated heightmap → Q-maps → pixel → pose →
safety checks → ``moveL`` → gripper commands → grasp detected) runs without hardware, in CI.

The calibration is exact (the simulated camera's pose, depth scale 1) unless a run loads one that
``pushgrasp real calibrate`` fitted on this world: with ``board_offset`` the tool carries VPG's calibration
board (4 × 4 squares of 2 cm on a white margin, face up, its centre at the tool point plus the offset), glued
to it as a board is clamped to the real gripper. A grasped object dropped over the bin (off the table) is
taken out of the simulation, as a bin takes it out of the scene.
"""

from __future__ import annotations

import datetime as dt
import math
import os
from collections.abc import Sequence

import numpy as np

from pushgrasp.checks import one_of
from pushgrasp.real.calibration import Calibration, board_points
from pushgrasp.real.fakes.jaka import FakeJaka
from pushgrasp.real.fakes.realsense import FakeRealSense
from pushgrasp.real.fakes.robotiq import FakeRobotiq
from pushgrasp.real.fakes.rtde import FakeUR
from pushgrasp.sim.appearance import TABLES
from pushgrasp.sim.camera_render import render_rgbd
from pushgrasp.sim.scenes import drop_random, remove_objects
from pushgrasp.sim.workcell import WorkCell, WorkCellConfig

__all__ = ["BOARD_OFFSET", "BOARD_SQUARE", "FakeWorld"]

_GRIPPER_STEPS = 120
BOARD_SQUARE = 0.02
"""The fake board's square side, metres."""
BOARD_OFFSET = (-0.12, 0.0, 0.0)
"""The fake board's centre from the tool point (base frame, tool at yaw 0): on the side away from the arm, so
the camera above the table sees it past the gripper."""


LINK_FAULT_ENV = "PUSHGRASP_FAKE_GRIPPER_FAULT"
"""``garbage:N`` or ``drop:N``: the fake gripper's link spoilt at the N-th line (the real path's soak)."""


def _link_fault() -> tuple[str, int] | None:
    value = os.environ.get(LINK_FAULT_ENV)
    if not value:
        return None
    kind, _, n = value.partition(":")
    if not n.isdigit():
        raise ValueError(f"{LINK_FAULT_ENV}={value!r}: expected garbage:N or drop:N")
    return kind, int(n)


class FakeWorld:
    """``num_objects`` objects of ``object_set`` dropped on the table (scene ``seed``; 0: an empty table), a
    UR5 at ``home``, with ``board_offset`` the calibration board on its tool, on the ``table`` of
    :data:`pushgrasp.sim.appearance.TABLES` (a policy that learned the simulator's grey meets a wooden table
    here before a real one)."""

    def __init__(
        self,
        num_objects: int = 10,
        seed: int = 0,
        object_set: str = "blocks",
        home: tuple[float, float, float] = (-0.5, 0.35, 0.3),
        board_offset: Sequence[float] | None = None,
        table: str = "grey",
    ) -> None:
        one_of("table", table, tuple(TABLES))
        self.cell = WorkCell(WorkCellConfig(robot="ur5", object_set=object_set))
        self.num_objects = num_objects
        if num_objects:
            self.cell.reset_scene(np.random.default_rng(seed), "random", num_objects)
        self.cell.set_look(TABLES[table])  # the table only: the objects keep VPG's colours
        robot = self.cell.robot
        robot.open_gripper(_GRIPPER_STEPS)
        self.ur = FakeUR(robot, home=home)
        self.jaka = FakeJaka(robot)
        self.drivers = {"ur": self.ur.modules(), "jaka": self.jaka}
        """Each arm's fake SDK by the name in ``pushgrasp.real.arms.ARMS``, all driving the same simulated arm."""
        self.robotiq = FakeRobotiq(object_width=self._close, on_open=self._open, time_scale=50.0,
                                   activation_seconds=0.02, link_fault=_link_fault())  # fmt: skip
        camera = self.cell.camera
        k = camera.intrinsics
        self.board_offset = None if board_offset is None else np.asarray(board_offset, np.float64)
        self._board = None if board_offset is None else self._make_board()
        self.realsense = FakeRealSense(self._render, camera.width, camera.height, k)
        self.calibration = Calibration(
            camera_pose=tuple(tuple(float(v) for v in row) for row in camera.pose),
            depth_scale=1.0,
            rmse=0.0,
            points=0,
            intrinsics=tuple(tuple(float(v) for v in row) for row in k),
            robot_serial=self.ur.serial,
            camera_serial=self.realsense.serial,
            created=dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        )

    def _make_board(self) -> int:
        """A 4 × 4 board: 16 squares 1 mm thick (top face at the body's origin) on a white margin below them."""
        client, half = self.cell.client, BOARD_SQUARE / 2
        white, black = [0.95, 0.95, 0.95, 1.0], [0.05, 0.05, 0.05, 1.0]
        square = {
            c: client.createVisualShape(client.GEOM_BOX, halfExtents=[half, half, 0.0005], rgbaColor=rgba)
            for c, rgba in (("w", white), ("b", black))
        }  # fmt: skip
        margin = client.createVisualShape(client.GEOM_BOX, halfExtents=[2 * BOARD_SQUARE + 0.02] * 2 + [0.0005],
                                          rgbaColor=white, visualFramePosition=[0, 0, -0.0015])  # fmt: skip
        centres = [(BOARD_SQUARE * (i - 1.5), BOARD_SQUARE * (j - 1.5)) for i in range(4) for j in range(4)]
        return client.createMultiBody(
            baseMass=0, baseVisualShapeIndex=margin, basePosition=[0, 0, -1],
            linkMasses=[0] * 16, linkCollisionShapeIndices=[-1] * 16,
            linkVisualShapeIndices=[square["b" if (i + j) % 2 else "w"] for i in range(4) for j in range(4)],
            linkPositions=[[x, y, -0.0005] for x, y in centres], linkOrientations=[[0, 0, 0, 1]] * 16,
            linkInertialFramePositions=[[0, 0, 0]] * 16, linkInertialFrameOrientations=[[0, 0, 0, 1]] * 16,
            linkParentIndices=[0] * 16, linkJointTypes=[client.JOINT_FIXED] * 16, linkJointAxis=[[0, 0, 1]] * 16,
        )  # fmt: skip

    def board_centre(self) -> np.ndarray:
        """Where the board's centre corner is now (base frame): the tool point plus the turned offset."""
        robot = self.cell.robot
        return board_points(robot.tool_position()[None], np.array([robot.tool_yaw()]), self.board_offset)[0]

    def _render(self) -> tuple[np.ndarray, np.ndarray]:
        if self._board is not None:
            yaw = self.cell.robot.tool_yaw()
            quaternion = [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]
            self.cell.client.resetBasePositionAndOrientation(
                self._board, self.board_centre().tolist(), quaternion
            )
        return render_rgbd(self.cell.client, self.cell.camera)

    def realsense_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """What the fake RealSense sends now: RGB uint8 and depth in metres (0: no return)."""
        return self._render()

    def lay_table(self, seed: int) -> None:
        """What a person does between trials: clear what is left and put ``num_objects`` new objects down
        (dropped at random, scene ``seed``), the arm where it is (a scene reset would rebuild the robot)."""
        cell = self.cell
        remove_objects(cell.client, cell.objects)
        cell.objects = drop_random(cell.client, cell.workspace, cell.object_set, self.num_objects,
                                   np.random.default_rng(seed))  # fmt: skip
        cell.drop_objects_outside()

    @property
    def objects_left(self) -> int:
        return self.cell.objects_left

    def _close(self) -> float | None:
        """The simulated fingers close; the gap they stopped at if they hold an object."""
        robot = self.cell.robot
        width = robot.close_gripper(_GRIPPER_STEPS)
        return width if robot.held_bodies() & set(self.cell.object_ids()) else None

    def _open(self) -> None:
        self.cell.robot.open_gripper(_GRIPPER_STEPS)
        for _ in range(120):  # let what was dropped fall
            self.cell.client.stepSimulation()
        self.cell.drop_objects_outside()

    def close(self) -> None:
        self.robotiq.close()
        self.cell.close()
