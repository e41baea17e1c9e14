"""A UR5 arm (``example-robot-data``'s URDF) with the 2F-85-like gripper rigidly on its ``tool0`` flange.

The base sits at the world origin as in VPG, so the arm reaches towards −x over the workspace. The combined
URDF is written once per content hash into the temp folder, with the package's ``package://`` mesh paths made
absolute and its STL collision meshes used for the visuals too: PyBullet loads the Collada visuals 40× slower
(0.27 s vs 7 ms) and they carry ~30× the triangles the camera would have to rasterise.

Inverse kinematics is PyBullet's ``calculateInverseKinematics`` seeded from a fixed elbow-up, wrist-down
pose (teleports) or from the previous waypoint (moves), each answer checked with a forward-kinematics chain
read from the same URDF; a pose the check rejects is unreachable. Straight moves place IK waypoints every
centimetre and interpolate joints in between, within the joints' speed limits, under position control.
"""

from __future__ import annotations

import importlib.metadata
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from functools import cache
from pathlib import Path

import numpy as np
from pybullet_utils.bullet_client import BulletClient

from pushgrasp.geometry.workspace import Workspace
from pushgrasp.sim.robots.base import (
    GripperRobot,
    check_pose,
    down_quaternion,
    line_profile,
    move_length,
    wrap_half_turn,
)
from pushgrasp.sim.robots.gripper import (
    DEFAULT_GRIPPER,
    GripperSpec,
    gripper_urdf,
    joint_and_link_indices,
    write_cached_urdf,
)

PACKAGE = "example-robot-data"
UR5_URDF = "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
ARM_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
KEEP_LINKS = (
    "world",
    "base_link",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
    "tool0",
)
HOME = (math.pi, -1.9, 1.9, -1.57, -1.5708, 0.0)
"""Seed of every teleport IK: shoulder towards −x, elbow up, tool pointing down over the workspace."""
PARK = (0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0)
"""The arm upright over its base, facing away from the workspace: out of a top-down camera's view."""
WAYPOINT_SPACING = 0.01
"""Metres between IK waypoints of a straight move (joint interpolation between them strays < 0.1 mm)."""
YAW_SPACING = 0.1
"""Radians of tool yaw between IK waypoints."""
POSITION_TOLERANCE = 0.002
ORIENTATION_TOLERANCE = 0.02
"""An IK answer counts when forward kinematics puts the tool within these (metres, radians) of the target."""
MAX_WAYPOINT_JUMP = 0.5
"""Radians any joint may turn between neighbouring waypoints; more means IK jumped to another branch."""


def ur5_urdf_source() -> Path:
    """Path of ``ur5_robot.urdf`` inside the installed ``example-robot-data`` package."""
    try:
        dist = importlib.metadata.distribution(PACKAGE)
    except importlib.metadata.PackageNotFoundError:
        raise FileNotFoundError(
            f"the UR5 model needs the {PACKAGE!r} package: pip install {PACKAGE}"
        ) from None
    path = Path(str(dist.locate_file(UR5_URDF)))
    if not path.is_file():
        raise FileNotFoundError(f"{PACKAGE} {dist.version} has no UR5 URDF at {path}")
    return path


def _origin(element: ET.Element | None) -> np.ndarray:
    """Homogeneous transform of a URDF ``<origin>`` (absent: identity)."""
    xyz = [0.0, 0.0, 0.0]
    rpy = [0.0, 0.0, 0.0]
    if element is not None:
        xyz = [float(v) for v in element.get("xyz", "0 0 0").split()]
        rpy = [float(v) for v in element.get("rpy", "0 0 0").split()]
    t = np.eye(4)
    t[:3, :3] = _rpy_matrix(*rpy)
    t[:3, 3] = xyz
    return t


def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + s * k + (1 - c) * (k @ k)


class UR5Kinematics:
    """Forward kinematics of the arm's joint chain from the URDF, world → tool point."""

    def __init__(self, root: ET.Element, tool_offset: float) -> None:
        joints = {j.get("name"): j for j in root.findall("joint")}
        by_child = {j.find("child").get("link"): j for j in joints.values()}
        chain = []
        link = "tool0"
        while link in by_child:
            joint = by_child[link]
            chain.append(joint)
            link = joint.find("parent").get("link")
        chain.reverse()
        self.fixed: list[np.ndarray] = []
        """Transform before each arm joint (fixed joints folded in); the last entry ends at the tool point."""
        self.axes: list[np.ndarray] = []
        pending = np.eye(4)
        for joint in chain:
            pending = pending @ _origin(joint.find("origin"))
            if joint.get("type") == "fixed":
                continue
            self.fixed.append(pending)
            self.axes.append(np.array([float(v) for v in joint.find("axis").get("xyz").split()]))
            pending = np.eye(4)
        tool = np.eye(4)
        tool[2, 3] = tool_offset
        self.fixed.append(pending @ tool)
        self.limits = np.array(
            [
                [float(joints[name].find("limit").get(k)) for k in ("lower", "upper", "velocity", "effort")]
                for name in ARM_JOINTS
            ]
        )

    def tool_pose(self, q: Sequence[float]) -> np.ndarray:
        """4×4 pose of the tool point for arm joints ``q``."""
        t = np.eye(4)
        for fixed, axis, angle in zip(self.fixed, self.axes, q):
            t = t @ fixed
            t[:3, :3] = t[:3, :3] @ _axis_angle(axis, float(angle))
        return t @ self.fixed[-1]


@cache
def _model(spec: GripperSpec) -> tuple[str, UR5Kinematics]:
    """(path of the combined URDF, its kinematics), built once per gripper spec and process."""
    source = ur5_urdf_source()
    package_root = source.parents[3]  # .../share/example-robot-data
    root = ET.fromstring(source.read_text())
    for child in list(root):
        keep = (child.tag == "link" and child.get("name") in KEEP_LINKS) or (
            child.tag == "joint" and child.find("child").get("link") in KEEP_LINKS
        )
        if not keep:
            root.remove(child)
    for mesh in root.iter("mesh"):
        name = mesh.get("filename", "")
        if name.startswith(f"package://{PACKAGE}/"):
            name = str(package_root / name.removeprefix(f"package://{PACKAGE}/"))
        mesh.set("filename", name.replace("/visual/", "/collision/").replace(".dae", ".stl"))
    root.set("name", "ur5_2f85")
    body = "".join(ET.tostring(child, encoding="unicode") for child in root)
    text = (
        f'<?xml version="1.0"?>\n<robot name="ur5_2f85">\n{body}\n'
        f"{gripper_urdf('tool0', spec=spec)}</robot>\n"
    )
    return str(write_cached_urdf(text, "ur5_2f85")), UR5Kinematics(root, spec.tool_offset)


class UR5(GripperRobot):
    """UR5 with the gripper. ``load`` it into a client before use."""

    name = "ur5"

    def __init__(self, spec: GripperSpec = DEFAULT_GRIPPER, ik_iterations: int = 20) -> None:
        if ik_iterations < 1:
            raise ValueError(f"ik_iterations must be >= 1, got {ik_iterations!r}")
        super().__init__(spec)
        self.ik_iterations = ik_iterations

    def load(self, client: BulletClient, workspace: Workspace) -> int:
        """Add the arm at the world origin, parked, and return its body id."""
        path, self.kinematics = _model(self.spec)
        body = client.loadURDF(path, useFixedBase=True)
        joints, _ = joint_and_link_indices(client, body)
        self.joints = [joints[name] for name in ARM_JOINTS]
        self._attach(client, workspace, body)
        self.tool_link = self.gripper.tool_link
        limits = self.kinematics.limits
        self.max_speed = limits[:, 2]
        self.forces = limits[:, 3].tolist()
        # PyBullet's IK takes and returns every movable joint: the arm's, then the fingers'.
        movable = [
            i
            for i in range(client.getNumJoints(body))
            if client.getJointInfo(body, i)[2] != client.JOINT_FIXED
        ]
        self._arm_dofs = [movable.index(j) for j in self.joints]
        self._damping = [1e-3] * len(movable)
        self.park()
        return body

    # -- kinematics ------------------------------------------------------------------------------------
    def _ik(self, position: np.ndarray, yaw: float, seed: Sequence[float]) -> np.ndarray | None:
        """Arm joints putting the tool at ``position``/``yaw`` (modulo a half turn), or None.

        Plain damped least squares from ``seed``: with a full 6-D target a 6-joint arm has no null space
        for rest poses to steer, so the seed alone picks the branch (elbow up from ``HOME``). PyBullet's
        default joint damping (0.1) makes each iteration crawl; 1e-3 converges in a few.
        """
        current = [0.0] * len(self._damping)
        for dof, value in zip(self._arm_dofs, seed):
            current[dof] = float(value)
        q = self.client.calculateInverseKinematics(
            self.body_id,
            self.tool_link,
            position.tolist(),
            down_quaternion(self.client, yaw),
            currentPositions=current,
            jointDamping=self._damping,
            maxNumIterations=self.ik_iterations,
            residualThreshold=1e-6,
        )
        arm = np.array([q[d] for d in self._arm_dofs])
        if not self._pose_ok(arm, position, yaw):
            return None
        return arm

    def _pose_ok(self, q: np.ndarray, position: np.ndarray, yaw: float) -> bool:
        lo, hi = self.kinematics.limits[:, 0], self.kinematics.limits[:, 1]
        if np.any(q < lo) or np.any(q > hi):
            return False
        pose = self.kinematics.tool_pose(q)
        if np.linalg.norm(pose[:3, 3] - position) > POSITION_TOLERANCE:
            return False
        # Pointing down, and the finger axis along ±(cos yaw, sin yaw) (the gripper is symmetric).
        approach_error = math.acos(float(np.clip(-pose[2, 2], -1.0, 1.0)))
        finger_yaw = math.atan2(pose[1, 0], pose[0, 0])
        return (
            approach_error < ORIENTATION_TOLERANCE
            and abs(wrap_half_turn(finger_yaw - yaw)) < ORIENTATION_TOLERANCE
        )

    def _teleport_solution(self, position: Sequence[float], yaw: float) -> np.ndarray | None:
        p = check_pose(position, yaw)
        yaw = wrap_half_turn(yaw)
        q = self._ik(p, yaw, HOME)
        if q is not None:
            # Half a turn of the last joint gives the same (symmetric) gripper: keep it within ±π/2 so
            # later moves, which turn at most π/2, never wind it towards its ±2π limits.
            q[5] = wrap_half_turn(q[5])
        return q

    def park(self) -> None:
        self._set_joints(PARK)

    def reachable(self, position: Sequence[float], yaw: float) -> bool:
        return self._teleport_solution(position, yaw) is not None

    def _plan(self, end: np.ndarray, yaw: float, speed: float) -> tuple[np.ndarray, np.ndarray] | None:
        client = self.client
        start = self.tool_position()
        q = self._joint_values()
        start_yaw = self.tool_yaw()
        turn = wrap_half_turn(yaw - start_yaw)
        delta = end - start
        distance = float(np.linalg.norm(delta))
        n = max(1, math.ceil(distance / WAYPOINT_SPACING), math.ceil(abs(turn) / YAW_SPACING))
        fractions = np.linspace(0.0, 1.0, n + 1)
        waypoints = [q]
        for f in fractions[1:]:
            nxt = self._ik(start + f * delta, start_yaw + f * turn, waypoints[-1])
            if nxt is None or np.max(np.abs(nxt - waypoints[-1])) > MAX_WAYPOINT_JUMP:
                return None
            waypoints.append(nxt)
        joints = np.array(waypoints)
        dt = client.getPhysicsEngineParameters()["fixedTimeStep"]
        length = move_length(distance, turn)
        s = line_profile(length, speed, dt)
        path = self._joint_path(s, fractions, joints)
        # Joint speeds scale with the line's speed: one slow-down keeps them under 90 % of their limits.
        ratio = float(np.max(self._peak_joint_speed(path, joints[0], dt) / (0.9 * self.max_speed)))
        if ratio > 1.0:
            s = line_profile(length, speed / (1.05 * ratio), dt)
            path = self._joint_path(s, fractions, joints)
        return path, start + s[:, None] * delta

    @staticmethod
    def _joint_path(s: np.ndarray, fractions: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
        """Joint targets at path fractions ``s``, linear between the IK waypoints at ``fractions``."""
        return np.stack([np.interp(s, fractions, waypoints[:, k]) for k in range(waypoints.shape[1])], axis=1)

    @staticmethod
    def _peak_joint_speed(path: np.ndarray, start: np.ndarray, dt: float) -> np.ndarray:
        return np.max(np.abs(np.diff(path, axis=0, prepend=start[None])), axis=0) / dt

    def tool_position(self) -> np.ndarray:
        return np.array(
            self.client.getLinkState(self.body_id, self.tool_link, computeForwardKinematics=True)[4]
        )

    def tool_yaw(self) -> float:
        orn = self.client.getLinkState(self.body_id, self.tool_link, computeForwardKinematics=True)[5]
        m = np.array(self.client.getMatrixFromQuaternion(orn)).reshape(3, 3)
        return float(math.atan2(m[1, 0], m[0, 0]))
