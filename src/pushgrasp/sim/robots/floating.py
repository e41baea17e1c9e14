"""The gripper without an arm, for fast training.

A URDF with a fixed world base and four virtual joints — prismatic x, y, z and a continuous yaw — whose
values *are* the tool point and yaw, then the gripper. Position-controlled joints were chosen over a
constraint-driven free body because they are stiff and exactly reproducible, give the tool pose by reading
four joint states, reuse the finger drive and motion code of the UR5 unchanged, and push objects with a
bounded, known force (a ``JOINT_FIXED`` constraint drags its body with a spring that lags and bounces).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import cache

import numpy as np
from pybullet_utils.bullet_client import BulletClient

from pushgrasp.geometry.workspace import Workspace
from pushgrasp.sim.robots.base import GripperRobot, check_pose, line_profile, move_length, wrap_half_turn
from pushgrasp.sim.robots.gripper import (
    DEFAULT_GRIPPER,
    GripperSpec,
    gripper_urdf,
    joint_and_link_indices,
    massless_link,
    write_cached_urdf,
)

AXES = ("x", "y", "z", "yaw")
REACH = 2.0
"""Half-range of the virtual x/y joints and upper end of z, in metres around the origin."""


@cache
def floating_urdf_path(spec: GripperSpec = DEFAULT_GRIPPER) -> str:
    """Path of the floating gripper's URDF, written once per gripper spec."""
    parts = ['<?xml version="1.0"?>\n<robot name="floating_gripper">\n', '  <link name="world"/>\n']
    parent = "world"
    for axis, xyz in zip(AXES[:3], ("1 0 0", "0 1 0", "0 0 1")):
        lower = -0.5 if axis == "z" else -REACH
        parts.append(massless_link(f"{axis}_link"))
        parts.append(
            f'  <joint name="{axis}" type="prismatic"><parent link="{parent}"/><child link="{axis}_link"/>'
            f'<axis xyz="{xyz}"/><limit lower="{lower}" upper="{REACH}" effort="1000" velocity="10"/></joint>\n'
        )
        parent = f"{axis}_link"
    parts.append(massless_link("yaw_link"))
    parts.append(
        '  <joint name="yaw" type="continuous"><parent link="z_link"/><child link="yaw_link"/>'
        '<axis xyz="0 0 1"/><limit effort="100" velocity="10"/></joint>\n'
    )
    # Flip G's approach axis downwards and raise the flange so the joint values are the tool point.
    parts.append(
        gripper_urdf("yaw_link", xyz=(0.0, 0.0, spec.tool_offset), rpy=(math.pi, 0.0, 0.0), spec=spec)
    )
    parts.append("</robot>\n")
    return str(write_cached_urdf("".join(parts), "floating_gripper"))


class FloatingGripper(GripperRobot):
    """The gripper on virtual x, y, z, yaw joints. ``load`` it into a client before use."""

    name = "floating"

    def __init__(
        self, spec: GripperSpec = DEFAULT_GRIPPER, force: float = 150.0, torque: float = 10.0
    ) -> None:
        """``force``/``torque``: limits of the virtual drives in N and N·m (a UR5 pushes with ~150 N)."""
        if not (force > 0 and torque > 0):
            raise ValueError(f"force and torque must be > 0, got {force!r}, {torque!r}")
        super().__init__(spec)
        self.forces = [force, force, force, torque]

    def load(self, client: BulletClient, workspace: Workspace) -> int:
        """Add the gripper to ``client``, parked, and return its body id."""
        body = client.loadURDF(floating_urdf_path(self.spec), useFixedBase=True)
        joints, _ = joint_and_link_indices(client, body)
        self.joints = [joints[a] for a in AXES]
        self._attach(client, workspace, body)
        self.park()
        return body

    # -- poses -----------------------------------------------------------------------------------------
    def park(self) -> None:
        """Beside the workspace on the robot-base side (+x), half a metre up."""
        ws = self.workspace
        spot = (ws.x_max + 0.35, 0.5 * (ws.y_min + ws.y_max), ws.z_min + 0.5)
        if not self.teleport_tool(spot, 0.0):
            raise RuntimeError(f"parking spot {spot} lies beyond the virtual joints' ±{REACH} m")

    def reachable(self, position: Sequence[float], yaw: float) -> bool:
        p = check_pose(position, yaw)
        return bool(np.all(np.abs(p[:2]) <= REACH) and -0.5 <= p[2] <= REACH)

    def _teleport_solution(self, position: Sequence[float], yaw: float) -> np.ndarray | None:
        if not self.reachable(position, yaw):
            return None
        return np.array([*np.asarray(position, dtype=float), wrap_half_turn(yaw)])

    def _plan(self, end: np.ndarray, yaw: float, speed: float) -> tuple[np.ndarray, np.ndarray] | None:
        if not self.reachable(end, yaw):
            return None
        start = self._joint_values()
        # Turn the short way to the nearest equivalent yaw (the gripper is symmetric under a half turn).
        delta = np.array([*end, start[3] + wrap_half_turn(yaw - start[3])]) - start
        dt = self.client.getPhysicsEngineParameters()["fixedTimeStep"]
        s = line_profile(move_length(float(np.linalg.norm(delta[:3])), float(delta[3])), speed, dt)
        path = start + s[:, None] * delta
        return path, path[:, :3]

    def tool_position(self) -> np.ndarray:
        return self._joint_values()[:3]

    def tool_yaw(self) -> float:
        return float(self._joint_values()[3])
