"""The real work cell: what :class:`pushgrasp.sim.workcell.WorkCell` is to the simulator — ``observe`` gives
the colour and height maps, ``execute`` runs one primitive at a heightmap cell — on a UR arm, a Robotiq
2F-85 and a RealSense, so the policy and the evaluation code drive either without knowing which.

Both cells follow the same plans (:func:`~pushgrasp.sim.primitives.plan_grasp`,
:func:`~pushgrasp.sim.primitives.plan_push`, from the heightmap alone) and the same heightmap maths
(``rgbd_to_heightmap``, with the calibrated camera pose and depth scale). What differs is physical: the arm
moves to the plan's waypoints instead of teleporting over them; a grasp holds when the gripper reports an
object between its pads after the lift (the simulator asks PyBullet who touches both pads); a held object
is dropped in a bin beside the table instead of being deleted; between actions the arm waits at ``home``,
out of the camera's view, and it travels to and from a spot at home's height, descending only over it; a
grasp's descent stops, on both cells, where the open gripper would land on something the heightmap shows
(``grasp_floor``, part of the plan). On both, a descent (the grasp's, and the push's to its start) also stops
on contact with what the heightmap missed, at ``PrimitiveConfig.contact_force``, backs off
``contact_clearance`` and closes (or pushes) from there: the real arm by a move that stops on contact
(:meth:`~pushgrasp.real.arm.Arm.move_l_until_contact`, where its driver reads the tool's force — the UR; an
arm whose driver does not, the JAKA here, descends to the plan and relies on its own collision protection).
Every waypoint of an action is checked before the first motion of it; after a stop on contact the lift,
higher by as much, is checked again before it runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pushgrasp.checks import one_of
from pushgrasp.geometry.workspace import VPG_WORKSPACE, Workspace
from pushgrasp.perception.depth_filter import DEPTH_FILTERS, NO_FILTER, filter_heightmap
from pushgrasp.perception.heightmap import rgbd_to_heightmap
from pushgrasp.real.arm import Arm
from pushgrasp.real.calibration import Calibration
from pushgrasp.real.camera import RealSenseCamera
from pushgrasp.real.poses import top_down_pose
from pushgrasp.real.robotiq import ObjectStatus, RobotiqGripper
from pushgrasp.real.safety import check_path
from pushgrasp.sim.primitives import DEFAULT_PRIMITIVES, PrimitiveConfig, plan_grasp, plan_push
from pushgrasp.sim.robots.base import wrap_half_turn
from pushgrasp.sim.robots.gripper import GripperSpec
from pushgrasp.sim.workcell import PrimitiveOutcome, action_target

__all__ = ["RealCellConfig", "RealWorkCell"]


@dataclass(frozen=True)
class RealCellConfig:
    """Where things are and how fast the arm moves (robot base frame, metres, m/s)."""

    workspace: Workspace = VPG_WORKSPACE
    """The table area the heightmaps cover (its resolution is the policy's)."""
    home: tuple[float, float, float] = (-0.5, 0.35, 0.3)
    """Where the tool waits between actions: out of the camera's view, inside the safety box."""
    bin: tuple[float, float, float] = (-0.3, 0.35, 0.25)
    """Over the bin that grasped objects are dropped into."""
    speed: float = 0.2
    """Free-space moves."""
    descend_speed: float = 0.05
    push_speed: float = 0.05
    lift_speed: float = 0.1
    primitives: PrimitiveConfig = field(default_factory=lambda: DEFAULT_PRIMITIVES)
    """The plans' heights (the simulator's, so a plan means the same on both)."""
    gripper: GripperSpec = field(default_factory=GripperSpec)
    """Its footprint keeps the approach clear of what is around the spot."""
    depth_filter: str = NO_FILTER
    """What the heightmap goes through before the policy and the plans read it, as in the simulator
    (:data:`pushgrasp.perception.depth_filter.DEPTH_FILTERS`; ``pushgrasp real run`` takes the model's, the
    filter its training run's simulator applied)."""

    def __post_init__(self) -> None:
        one_of("depth_filter", self.depth_filter, DEPTH_FILTERS)


class RealWorkCell:
    """``observe()`` and ``execute(...)`` as :class:`~pushgrasp.sim.workcell.WorkCell`'s, on hardware."""

    def __init__(
        self,
        arm: Arm,
        gripper: RobotiqGripper,
        camera: RealSenseCamera,
        calibration: Calibration,
        config: RealCellConfig | None = None,
    ) -> None:
        self.arm, self.gripper, self.camera, self.calibration = arm, gripper, camera, calibration
        self.config = config or RealCellConfig()
        self.workspace = self.config.workspace
        self.camera_config = camera.config(calibration.pose)
        check_path([self._pose(self.config.home), self._pose(self.config.bin)], arm.limits, arm.reachable)

    @staticmethod
    def _pose(position: tuple[float, float, float], yaw: float = 0.0) -> np.ndarray:
        return top_down_pose(position, wrap_half_turn(yaw))  # the gripper is symmetric: never wind the wrist

    def go_home(self) -> None:
        self.arm.move_l(self._pose(self.config.home), self.config.speed)

    def observe(self, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Colour (uint8 H×W×3) and depth (float32 H×W, metres above the table) heightmaps; the arm goes home
        first. (``rng`` is the simulator's depth noise; a real camera brings its own.)"""
        self.go_home()
        rgb, depth = self.camera.capture()
        depth = depth * np.float32(self.calibration.depth_scale)
        color, heights = rgbd_to_heightmap(rgb, depth, self.camera_config, self.workspace)
        return color, filter_heightmap(self.config.depth_filter, color, heights)

    def execute(
        self, primitive: int, rotation: int, row: int, col: int, depth: np.ndarray, num_rotations: int = 16
    ) -> PrimitiveOutcome:
        """Run one primitive at heightmap cell (row, col), rotation k (angle k·2π/R), as the simulator's cell
        does; the arm ends at home. A refused waypoint (:class:`~pushgrasp.real.safety.UnsafeCommand`) or a
        stop (:class:`~pushgrasp.real.arm.ArmStopped`) propagates: the run stops, it does not guess."""
        x, y, angle = action_target(self.workspace, primitive, rotation, row, col, num_rotations)
        if primitive == 1:
            outcome = self._grasp(depth, x, y, angle)
        else:
            outcome = self._push(depth, x, y, angle)
        self.go_home()
        return outcome

    def _over(self, x: float, y: float, z: float, angle: float) -> np.ndarray:
        """Over (x, y) at the home height (or ``z`` if higher): the arm travels up there, never diagonally low
        across the table (the simulator places the tool over the spot instead)."""
        return self._pose((x, y, max(self.config.home[2], z)), angle)

    def _descend(self, above: np.ndarray, target: np.ndarray) -> float:
        """Down over the spot to ``above`` (at ``speed``) and on to ``target`` (at ``descend_speed``); where the arm
        can stop on contact (``Arm.contact_stop``) either stops at ``contact_force`` and backs off
        ``contact_clearance``, as the simulated descent does. The tool's height where it ended."""
        cfg, primitives = self.config, self.config.primitives
        for pose, speed in ((above, cfg.speed), (target, cfg.descend_speed)):
            if not self.arm.contact_stop:
                self.arm.move_l(pose, speed)
            elif self.arm.move_l_until_contact(pose, primitives.contact_force, speed):
                back = np.array(pose, dtype=float)
                back[2] = float(self.arm.tool_pose()[2]) + primitives.contact_clearance
                self.arm.move_l(back, cfg.descend_speed)
                return float(back[2])
        return float(target[2])

    def _grasp(self, depth: np.ndarray, x: float, y: float, angle: float) -> PrimitiveOutcome:
        cfg = self.config
        plan = plan_grasp(self.workspace, depth, (x, y), angle, cfg.gripper, cfg.primitives)
        z_above, z_grasp = (
            plan.above[2],
            plan.target[2],
        )  # no lower than grasp_floor: the pads touch nothing seen

        def lift_poses(z_close: float) -> list[np.ndarray]:
            z_lift = z_close + cfg.primitives.lift_height
            return [
                self._pose((x, y, z_lift), angle),
                self._over(x, y, max(z_lift, cfg.bin[2]), angle),
                self._pose(cfg.bin),
            ]

        over = self._over(x, y, z_above, angle)
        above, target = (self._pose((x, y, z), angle) for z in (z_above, z_grasp))
        check_path([over, above, target, *lift_poses(z_grasp)], self.arm.limits, self.arm.reachable)
        self.gripper.open()
        self.arm.move_l(over, cfg.speed)
        z_close = self._descend(above, target)
        lift, rise, bin_pose = lift_poses(z_close)
        if z_close != z_grasp:  # stopped on contact: the lift starts higher
            check_path([lift, rise, bin_pose], self.arm.limits, self.arm.reachable)
        closed = self.gripper.close()
        self.arm.move_l(lift, cfg.lift_speed)
        # still holding after the lift: the pads stopped on something and it did not slip out
        held = closed.holding and self.gripper.get("OBJ") == ObjectStatus.STOPPED_CLOSING
        if held:
            self.arm.move_l(rise, cfg.lift_speed)
            self.arm.move_l(bin_pose, cfg.speed)
        self.gripper.open()
        return PrimitiveOutcome(
            1, True, held, None, "ok" if held else ("dropped" if closed.holding else "empty")
        )

    def _push(self, depth: np.ndarray, x: float, y: float, angle: float) -> PrimitiveOutcome:
        cfg = self.config
        plan = plan_push(self.workspace, depth, (x, y), angle, cfg.gripper, config=cfg.primitives)
        above, start, end, lift = (self._pose(p, angle) for p in plan.poses)
        over = self._over(x, y, plan.above[2], angle)
        leave = self._over(*plan.lift, angle)
        check_path([over, above, start, end, lift, leave], self.arm.limits, self.arm.reachable)
        self.gripper.close()  # push with closed fingers
        self.arm.move_l(over, cfg.speed)
        z_push = self._descend(above, start)
        if z_push != plan.start[2]:  # the closed fingers met something on the way down: push from above it
            end = self._pose((plan.end[0], plan.end[1], z_push), angle)
            lift = self._pose((plan.end[0], plan.end[1], z_push + cfg.primitives.push_lift), angle)
            check_path([end, lift], self.arm.limits, self.arm.reachable)
        self.arm.move_l(end, cfg.push_speed)
        self.arm.move_l(lift, cfg.lift_speed)
        self.arm.move_l(leave, cfg.lift_speed)
        return PrimitiveOutcome(0, True, reason="ok")
