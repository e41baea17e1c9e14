"""A simulated table behind the real devices' protocols: the fake ur-rtde drives the simulated UR5, the fake
URCap closes the simulated fingers and reports what they hold, the fake RealSense renders the scene with
a D435's intrinsics — so the whole real path (frames → calibrated heightmap → Q-maps → pixel → pose →
safety checks → ``moveL`` → gripper commands → grasp detected) runs without hardware, in CI.

The calibration is exact (the simulated camera's pose, depth scale 1): the path is tested, not the fit
(``tests/real/test_calibration.py`` tests that). A grasped object dropped over the bin (off the table) is
taken out of the simulation, as a bin takes it out of the scene.
"""

from __future__ import annotations

import datetime as dt

import numpy as np

from pushgrasp.real.calibration import Calibration
from pushgrasp.real.fakes.realsense import FakeRealSense
from pushgrasp.real.fakes.robotiq import FakeRobotiq
from pushgrasp.real.fakes.rtde import FakeUR
from pushgrasp.sim.camera_render import render_rgbd
from pushgrasp.sim.workcell import WorkCell, WorkCellConfig

__all__ = ["FakeWorld"]

_GRIPPER_STEPS = 120


class FakeWorld:
    """``num_objects`` objects of ``object_set`` dropped on the table (scene ``seed``), a UR5 at ``home``."""

    def __init__(
        self,
        num_objects: int = 10,
        seed: int = 0,
        object_set: str = "blocks",
        home: tuple[float, float, float] = (-0.5, 0.35, 0.3),
    ) -> None:
        self.cell = WorkCell(WorkCellConfig(robot="ur5", object_set=object_set))
        self.cell.reset_scene(np.random.default_rng(seed), "random", num_objects)
        robot = self.cell.robot
        robot.open_gripper(_GRIPPER_STEPS)
        self.ur = FakeUR(robot, home=home)
        self.robotiq = FakeRobotiq(object_width=self._close, on_open=self._open, time_scale=50.0,
                                   activation_seconds=0.02)  # fmt: skip
        camera = self.cell.camera
        k = camera.intrinsics
        self.realsense = FakeRealSense(
            lambda: render_rgbd(self.cell.client, camera), camera.width, camera.height, k
        )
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
