"""What the workcell needs from a robot, and the motion helpers the robots share.

Positions are of the tool point (the fingertips' bottom, midway between the pads, see ``gripper.py``); the
tool always points straight down and ``yaw`` θ turns it so the fingers open along (cos θ, sin θ). A
two-finger gripper is symmetric under a half turn, so robots may treat ``yaw`` modulo π.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np
from pybullet_utils.bullet_client import BulletClient

from pushgrasp.geometry.workspace import Workspace
from pushgrasp.sim.robots.gripper import GripperSpec, ParallelGripper


@runtime_checkable
class Robot(Protocol):
    """A gripper the workcell can place, move and close. Implementations: ``floating``, ``ur5``."""

    name: str
    body_id: int
    steps: int
    """Simulation steps this robot's motions have run since it was made (for step accounting)."""
    spec: GripperSpec
    """The mounted gripper's geometry and drive."""

    def load(self, client: BulletClient, workspace: Workspace) -> int:
        """Add the robot to ``client`` (parked) and return its body id."""
        ...

    def park(self) -> None:
        """Instantly move out of the camera's view (beside or above the workspace, never over it)."""
        ...

    def reachable(self, position: Sequence[float], yaw: float) -> bool:
        """Whether the tool can be placed at ``position`` with ``yaw``; moves nothing."""
        ...

    def teleport_tool(
        self, position: Sequence[float], yaw: float, gripper_width: float | None = None
    ) -> bool:
        """Place the tool instantly (free space only); optionally set the finger gap too. False if unreachable."""
        ...

    def move_tool(
        self,
        position: Sequence[float],
        yaw: float,
        speed: float,
        max_steps: int,
        stop_force: float | None = None,
    ) -> bool:
        """Move the tool along a straight line, simulated (it pushes what is in the way).

        False, with the robot stopped where it got to, if the target is unreachable (then nothing moves),
        the tool is blocked, ``max_steps`` run out before it is within tolerance, or — a force-limited
        approach — what the robot touches pushes back on it with ``stop_force`` newtons or more.
        """
        ...

    def open_gripper(self, max_steps: int) -> float:
        """Open the fingers (simulated); returns the final gap in metres."""
        ...

    def close_gripper(self, max_steps: int) -> float:
        """Close the fingers until they meet or squeeze something; returns the final gap in metres."""
        ...

    def gripper_width(self) -> float:
        """Current gap between the finger pads in metres."""
        ...

    def tool_position(self) -> np.ndarray:
        """Tool point in world coordinates, shape (3,)."""
        ...

    def tool_yaw(self) -> float:
        """Current yaw of the tool in radians."""
        ...

    def held_bodies(self) -> set[int]:
        """Ids of bodies touching both finger pads."""
        ...

    def finger_load(self) -> float:
        """Newtons with which what the finger pads touch pushes back on them."""
        ...

    def contact_load(self) -> float:
        """Newtons of the net force with which everything the robot touches (table included) pushes back on
        it: what a wrist force sensor or the arm's joint currents would read (a held object's squeeze cancels)."""
        ...


class GripperRobot:
    """What both robots share: load state, step count, the driven joints (teleports, checked moves) and the
    finger drive (one level, no hierarchy).

    A robot sets ``joints`` (the joints that place the tool) and their drive limits ``forces`` when it
    loads, and gives :meth:`_teleport_solution` and :meth:`_plan`.
    """

    name = ""
    joints: list[int]
    """The joints that place the tool, as PyBullet indices (set by ``load``)."""
    forces: list[float]
    """Their drives' limits, in N or N·m."""

    def __init__(self, spec: GripperSpec) -> None:
        self.spec = spec
        self.body_id = -1
        self.steps = 0
        self._client: BulletClient | None = None
        self._workspace: Workspace | None = None
        self._gripper: ParallelGripper | None = None

    def _attach(self, client: BulletClient, workspace: Workspace, body_id: int) -> None:
        self._client, self._workspace, self.body_id = client, workspace, body_id
        self._gripper = ParallelGripper(client, body_id, self.spec)

    def _loaded(self) -> tuple[BulletClient, Workspace, ParallelGripper]:
        if self._client is None or self._workspace is None or self._gripper is None:
            raise RuntimeError(f"robot {self.name!r} is not loaded: call load(client, workspace) first")
        return self._client, self._workspace, self._gripper

    @property
    def client(self) -> BulletClient:
        return self._loaded()[0]

    @property
    def workspace(self) -> Workspace:
        return self._loaded()[1]

    @property
    def gripper(self) -> ParallelGripper:
        return self._loaded()[2]

    # -- the driven joints -----------------------------------------------------------------------------
    def _joint_values(self) -> np.ndarray:
        return np.array([s[0] for s in self.client.getJointStates(self.body_id, self.joints)])

    def _set_joints(self, q: Sequence[float]) -> None:
        """Put the driven joints at ``q`` instantly, their drives holding them there."""
        for j, v in zip(self.joints, q):
            self.client.resetJointState(self.body_id, j, float(v), 0.0)
        gains = [0.3] * len(self.joints)
        hold_joints(self.client, self.body_id, self.joints, [float(v) for v in q], self.forces, gains)

    def _teleport_solution(self, position: Sequence[float], yaw: float) -> np.ndarray | None:
        """Driven joint values placing the tool at ``position`` with ``yaw``, or None if it cannot be."""
        raise NotImplementedError

    def _plan(self, end: np.ndarray, yaw: float, speed: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The straight move of the tool to the checked ``end``/``yaw`` at ``speed`` as (joint targets,
        tool point targets), a row per step for :func:`track_joint_path`; None if it is unreachable."""
        raise NotImplementedError

    def teleport_tool(
        self, position: Sequence[float], yaw: float, gripper_width: float | None = None
    ) -> bool:
        q = self._teleport_solution(position, yaw)
        if q is None:
            return False
        self._set_joints(q)
        if gripper_width is not None:
            self.gripper.reset(gripper_width)
        return True

    def move_tool(
        self,
        position: Sequence[float],
        yaw: float,
        speed: float,
        max_steps: int,
        stop_force: float | None = None,
    ) -> bool:
        check_motion(speed, max_steps)
        stop = self._force_guard(stop_force)
        plan = self._plan(check_pose(position, yaw), yaw, speed)
        if plan is None:
            return False
        path, targets = plan
        ok, steps = track_joint_path(
            self.client,
            self.body_id,
            self.joints,
            path,
            targets,
            self.forces,
            self.tool_position,
            max_steps,
            stop=stop,
        )
        self.steps += steps
        return ok

    # -- the fingers -----------------------------------------------------------------------------------
    def open_gripper(self, max_steps: int) -> float:
        width, steps = self.gripper.move(self.spec.stroke, max_steps)
        self.steps += steps
        return width

    def close_gripper(self, max_steps: int) -> float:
        width, steps = self.gripper.move(0.0, max_steps)
        self.steps += steps
        return width

    def gripper_width(self) -> float:
        return self.gripper.width()

    def held_bodies(self) -> set[int]:
        return self.gripper.held_bodies()

    def finger_load(self) -> float:
        return self.gripper.pad_load()

    def contact_load(self) -> float:
        client = self.client
        # The net force, as a wrist sensor reads it: the pads' squeeze on a held object cancels.
        total = np.zeros(3)
        for c in client.getContactPoints(bodyA=self.body_id):
            if c[2] != self.body_id:
                total += float(c[9]) * np.asarray(c[7])
        return float(np.linalg.norm(total))

    def _force_guard(self, stop_force: float | None) -> Callable[[], bool] | None:
        if stop_force is None:
            return None
        if not (math.isfinite(stop_force) and stop_force > 0):
            raise ValueError(f"stop_force must be a finite number > 0 N, got {stop_force!r}")
        return lambda: self.contact_load() >= stop_force


MOVE_TOLERANCE = 0.003
"""A move has arrived when the tool is this close (metres) to its target."""
BLOCKED_ERROR = 0.02
"""A move is blocked when the tool trails its commanded point by this much (metres)."""
DEFAULT_ACCELERATION = 6.0
"""Acceleration of the Cartesian speed profile in m/s² (8 shook a leaning VPG block loose; 6 never did)."""
YAW_RADIUS = 0.05
"""Metres of path per radian of yaw when timing a move that turns (the fingertips sit ~5 cm off the axis)."""


def move_length(distance: float, turn: float) -> float:
    """Length that times a move of ``distance`` metres turning ``turn`` radians."""
    return max(distance, abs(turn) * YAW_RADIUS)


def wrap_half_turn(angle: float) -> float:
    """``angle`` folded into [-π/2, π/2): the gripper looks the same after half a turn."""
    return (angle + math.pi / 2) % math.pi - math.pi / 2


def down_quaternion(client: BulletClient, yaw: float) -> tuple[float, float, float, float]:
    """Orientation of a tool pointing down (G's z = world −z) whose fingers open along (cos yaw, sin yaw)."""
    return tuple(client.getQuaternionFromEuler((math.pi, 0.0, yaw)))


def check_pose(position: Sequence[float], yaw: float) -> np.ndarray:
    """``position`` as a finite float array of shape (3,); ValueError otherwise."""
    p = np.asarray(position, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"position must be 3 finite numbers, got {position!r}")
    if not math.isfinite(yaw):
        raise ValueError(f"yaw must be finite, got {yaw!r}")
    return p


def check_motion(speed: float, max_steps: int) -> None:
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be a finite number > 0 m/s, got {speed!r}")
    if int(max_steps) != max_steps or max_steps < 1:
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")


def line_profile(distance: float, speed: float, dt: float, accel: float = DEFAULT_ACCELERATION) -> np.ndarray:
    """Path fractions s ∈ (0, 1] at each step of a trapezoidal speed profile over ``distance`` metres."""
    if distance <= 1e-9:
        return np.ones(1)
    # Triangular profile when the line is too short to reach top speed.
    v = min(speed, math.sqrt(distance * accel))
    t_acc = v / accel
    total = distance / v + t_acc
    n = max(1, math.ceil(total / dt))
    t = np.arange(1, n + 1) * (total / n)
    d_acc = 0.5 * accel * t_acc**2
    s = np.where(
        t < t_acc,
        0.5 * accel * t**2,
        np.where(
            t < total - t_acc,
            d_acc + v * (t - t_acc),
            distance - 0.5 * accel * np.maximum(total - t, 0.0) ** 2,
        ),
    )
    return np.clip(s / distance, 0.0, 1.0)


def track_joint_path(
    client: BulletClient,
    body: int,
    joints: Sequence[int],
    path: np.ndarray,
    targets: np.ndarray,
    forces: Sequence[float],
    tool_position: Callable[[], np.ndarray],
    max_steps: int,
    position_gain: float = 0.3,
    tolerance: float = MOVE_TOLERANCE,
    blocked_error: float = BLOCKED_ERROR,
    stop: Callable[[], bool] | None = None,
) -> tuple[bool, int]:
    """Drive ``joints`` through ``path`` (one row of joint targets per step), then hold the last row.

    ``targets[i]`` is where ``path[i]`` puts the tool point; ``tool_position()`` is where it is. Returns
    (arrived within ``tolerance``, steps used). Stops early, holding the current joint positions, when the
    tool trails the command by ``blocked_error`` (it is pushing against something it cannot move), stops
    moving short of the target, or ``stop()`` (checked after every step) says so.
    """
    dt = client.getPhysicsEngineParameters()["fixedTimeStep"]
    joints = list(joints)
    forces = list(forces)
    gains = [position_gain] * len(joints)
    # Feed the path's own velocity forward so the servo does not lag behind a moving target.
    velocities = np.diff(path, axis=0, prepend=path[:1]) / dt
    steps = 0

    def error(i: int) -> float:
        return float(np.linalg.norm(tool_position() - targets[i]))

    for i, (q, qd) in enumerate(zip(path, velocities)):
        if steps >= max_steps:
            break
        client.setJointMotorControlArray(
            body,
            joints,
            client.POSITION_CONTROL,
            targetPositions=q.tolist(),
            targetVelocities=qd.tolist(),
            forces=forces,
            positionGains=gains,
        )
        client.stepSimulation()
        steps += 1
        if (stop is not None and stop()) or (steps % 4 == 0 and error(i) > blocked_error):
            _hold_current(client, body, joints, forces, gains)
            return False, steps
    hold_joints(client, body, joints, path[-1].tolist(), forces, gains)
    err = error(-1)
    best, still = err, 0
    while err > tolerance and steps < max_steps:
        client.stepSimulation()
        steps += 1
        if stop is not None and stop():
            break
        err = error(-1)
        # Stalled short of the target (e.g. fingers resting on an object): give up rather than push on.
        still = still + 1 if err > best - 1e-4 else 0
        best = min(best, err)
        if still >= 10:
            break
    if err > tolerance:
        _hold_current(client, body, joints, forces, gains)
        return False, steps
    return True, steps


def hold_joints(
    client: BulletClient,
    body: int,
    joints: list[int],
    q: list[float],
    forces: list[float],
    gains: list[float],
) -> None:
    """Servo ``joints`` of ``body`` to stand still at ``q``."""
    client.setJointMotorControlArray(
        body,
        joints,
        client.POSITION_CONTROL,
        targetPositions=q,
        targetVelocities=[0.0] * len(joints),
        forces=forces,
        positionGains=gains,
    )


def _hold_current(
    client: BulletClient, body: int, joints: list[int], forces: list[float], gains: list[float]
) -> None:
    hold_joints(client, body, joints, [s[0] for s in client.getJointStates(body, joints)], forces, gains)
