"""A fake ``jkrc`` (JAKA's SDK): the subset :class:`~pushgrasp.real.jaka.JakaArm` uses, answering as the SDK
does — a tuple led by an error code of ``jkerr.h`` — in its units (millimetres, RPY radians), backed by the
simulated UR5 standing in for a Zu 5 (a similar reach), so moves follow real kinematics.

Pass an instance where the module would go: ``JakaArm(ip, limits, jkrc=FakeJaka(robot))``. ``estop``,
``collision_in(moves)`` and ``unreachable`` play the failures the adapter must report.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from pushgrasp.real.fakes.rtde import sim_move, sim_solution

__all__ = ["FakeJaka"]

_DOWN = np.diag([1.0, -1.0, -1.0])


def _ur_pose(pose: Any) -> np.ndarray:
    """The fake's own decoding of a ``jkrc`` pose (mm, RPY about fixed x, y, z) into the simulator's terms."""
    p = np.asarray(pose, dtype=float).reshape(-1)
    if p.shape != (6,) or not np.isfinite(p).all():
        raise ValueError(p)
    return np.concatenate([p[:3] / 1000.0, Rotation.from_euler("xyz", p[3:]).as_rotvec()])


class FakeJaka:
    """One simulated JAKA controller; ``RC(ip)`` connects to it."""

    def __init__(self, robot: Any, estop: bool = False, unreachable: bool = False) -> None:
        self.robot, self.estop, self.unreachable = robot, estop, unreachable
        self.powered = self.enabled = self.collision = False
        self.collide_after: int | None = None
        self.calls: list[tuple[str, tuple]] = []

    def collision_in(self, moves: int) -> None:
        """A collision stop during the move after this many more ``linear_move`` calls."""
        self.collide_after = moves

    def RC(self, ip: str) -> _RC:  # the SDK's name
        return _RC(self)


class _RC:
    def __init__(self, fake: FakeJaka) -> None:
        self.fake, self.logged_in = fake, False

    def login(self) -> tuple:
        if self.fake.unreachable:
            return (-3,)
        self.logged_in = True
        return (0,)

    def logout(self) -> tuple:
        self.logged_in = False
        return (0,)

    def power_on(self) -> tuple:
        if not self.logged_in:
            return (-1,)
        if self.fake.estop:
            return (-5,)
        self.fake.powered = True
        return (0,)

    def enable_robot(self) -> tuple:
        if not self.fake.powered:
            return (-6,)
        self.fake.enabled = True
        return (0,)

    def get_tcp_position(self) -> tuple:
        robot = self.fake.robot
        rotation = Rotation.from_euler("z", robot.tool_yaw()).as_matrix() @ _DOWN
        rpy = Rotation.from_matrix(rotation).as_euler("xyz")
        return (0, [*(1000.0 * robot.tool_position()).tolist(), *rpy.tolist()])

    def get_joint_position(self) -> tuple:
        return (0, [0.0] * 6)

    def kine_inverse(self, reference: Any, pose: Any) -> tuple:
        try:
            solution = sim_solution(self.fake.robot, _ur_pose(pose))
        except ValueError:
            return (-2,)
        return (-4,) if solution is None else (0, [0.0] * 6)

    def linear_move_extend(
        self, pose: Any, mode: int, block: bool, speed: float, acceleration: float, tolerance: float
    ) -> tuple:
        fake = self.fake
        fake.calls.append(("linear_move_extend", (tuple(pose), mode, block, speed, acceleration)))
        if not self.logged_in:
            return (-1,)
        if fake.estop:
            return (-5,)
        if not fake.enabled:
            return (-7,)
        if fake.collision:
            return (-12,)
        if mode != 0 or not block or not speed > 0:
            return (-2,)
        try:
            solution = sim_solution(fake.robot, _ur_pose(pose))
        except ValueError:
            return (-2,)
        if solution is None:
            return (-4,)
        fraction = 1.0
        if fake.collide_after is not None:
            if fake.collide_after == 0:
                fake.collide_after, fraction = None, 0.5
            else:
                fake.collide_after -= 1
        if not sim_move(fake.robot, *solution, speed / 1000.0, fraction=fraction) or fraction < 1.0:
            fake.collision = True
            return (-12,)
        return (0,)

    def is_in_estop(self) -> tuple:
        return (0, self.fake.estop)

    def is_in_collision(self) -> tuple:
        return (0, self.fake.collision)

    def is_on_limit(self) -> tuple:
        return (0, False)

    def collision_recover(self) -> tuple:
        self.fake.collision = False
        return (0,)

    def motion_abort(self) -> tuple:
        self.fake.calls.append(("motion_abort", ()))
        return (0,)
