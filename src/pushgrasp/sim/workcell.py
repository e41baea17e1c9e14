"""The simulated work cell: table, robot, camera and objects in one PyBullet client.

The client, camera, robot model and object set are made once; ``reset_scene`` empties the physics world
and rebuilds the table and robot in it (3 ms for the gripper, 10 ms for the UR5) before laying out the
objects. Removing and re-adding bodies in a live Bullet world leaves solver and broadphase state behind
(measured: 5 µm height differences between two resets with the same seed); a rebuilt world makes a
seeded reset bit-identical, in a fresh process or after any number of episodes. Every primitive
runs inside a health check: a snapshot is taken before it, and if it leaves the simulation broken —
an object off the table or through it, a NaN pose, the gripper outside the workspace — the snapshot
is restored and the fault is reported, so a policy can never crash the simulator.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pushgrasp.checks import one_of
from pushgrasp.geometry.workspace import Workspace
from pushgrasp.perception.camera import CameraConfig, dual_view_rig, realsense_d435i
from pushgrasp.perception.depth_artifacts import heightmap_artifacts
from pushgrasp.perception.depth_filter import DEPTH_FILTERS, NO_FILTER, filter_heightmap
from pushgrasp.perception.heightmap import fuse_heightmaps
from pushgrasp.sim import primitives, scenes
from pushgrasp.sim.appearance import Look, apply_look, pose_error_matrix
from pushgrasp.sim.arranged import ARRANGED, ARRANGED_SCENES, arranged_layout, place_layout
from pushgrasp.sim.camera_render import heightmap_from_camera, render_orthographic_heightmap
from pushgrasp.sim.client import SIM_TIMESTEP, create_client, reset_world
from pushgrasp.sim.objects import (
    ObjectSet,
    clear_shape_cache,
    get_object_set,
    object_set_from_mesh_dir,
)
from pushgrasp.sim.robots import DEFAULT_GRIPPER, GripperSpec, make_robot
from pushgrasp.sim.scenes import SceneObject, arrange, drop_random, drop_specs, remove_objects, settle
from pushgrasp.sim.table import create_table
from pushgrasp.sim.testcases import TestCaseObject, load_test_case

SIMULATOR_VERSION = 3
"""Raised whenever a change to the work cell changes what an episode plays, so that a result played before it is
not reused as one of the current simulator (``pushgrasp compare`` keys its results by it): 2 since a block a
primitive leaves outside the workspace is taken away as pushed out; 3 since contact is the real cell's (a grasp
closes no lower than where its open pads would land, a descent stops on contact at 20 N, what a grasp holds
is carried away and anything else set down, 2F-85 finger speed, 0.1 mm mesh collision margins)."""
DROP_SCENES = ("random", "same", "different")
"""Scenes dropped at random: ``random``/``different`` mixed shapes, ``same`` one shape."""
SCENES = (*DROP_SCENES, "case", *ARRANGED_SCENES)
"""Scene kinds: the drops, ``case`` a test-case file, ``arranged`` / ``arranged-<kind>`` a generated
arrangement (:data:`pushgrasp.sim.arranged.ARRANGEMENTS`)."""
HEIGHTMAP_SOURCES = ("ortho", "camera", "rig")


@dataclass(frozen=True)
class WorkCellConfig:
    """How the work cell is built. Everything here is fixed for the cell's lifetime."""

    robot: str = "floating"
    """Robot by name from ``pushgrasp.sim.robots.ROBOTS``: ``floating`` (gripper only) or ``ur5``."""
    gripper: GripperSpec = DEFAULT_GRIPPER
    """The two-finger gripper either robot carries (the 2F-85's stroke, pads, force and speed)."""
    object_set: str = "blocks"
    """Object set by name from ``pushgrasp.sim.objects`` (``blocks``, ``unknown-train``, ...)."""
    mesh_dir: str | None = None
    """A directory of the user's meshes; overrides ``object_set`` and resolves test-case mesh names."""
    resolution: float = 0.002
    """Heightmap cell in metres: 0.002 → 224×224, 0.004 → 112×112."""
    heightmap_source: str = "ortho"
    """``ortho``: one orthographic render from above (fast); ``camera``: the RGB-D camera, back-projected;
    ``rig``: every camera of ``rig`` back-projected and fused (max height, mean colour)."""
    camera: CameraConfig | None = None
    """The RGB-D camera for ``heightmap_source="camera"``; ``None`` gives the RealSense D435i default."""
    rig: tuple[CameraConfig, ...] | None = None
    """The cameras for ``heightmap_source="rig"``; ``None`` gives two D435i on opposite sides."""
    depth_filter: str = NO_FILTER
    """What :meth:`WorkCell.observe` does to the heightmap before anyone reads it, by name from
    :data:`pushgrasp.perception.depth_filter.DEPTH_FILTERS` (``none``: the camera's as it is)."""
    gui: bool = False
    settle_steps: int = 240
    """Physics steps allowed for the scene to come to rest after a primitive."""
    off_table_margin: float = 0.05
    """Metres beyond the workspace edge at which an object counts as off the table (a fault, undone); one
    that settles outside the workspace but within the margin is pushed out: taken away, not grasped."""
    gripper_margin: float = 0.15
    """Metres beyond the workspace at which the tool counts as outside the work cell (a fault)."""

    def __post_init__(self) -> None:
        one_of("heightmap_source", self.heightmap_source, HEIGHTMAP_SOURCES)
        one_of("depth_filter", self.depth_filter, DEPTH_FILTERS)
        if self.settle_steps < 0:
            raise ValueError(f"settle_steps must be ≥ 0, got {self.settle_steps}")


def action_target(
    workspace: Workspace, primitive: int, rotation: int, row: int, col: int, num_rotations: int = 16
) -> tuple[float, float, float]:
    """World ``(x, y)`` of heightmap cell (row, col) and the angle k·2π/R of rotation k: where a primitive
    acts, on the simulated cell and the real one alike; ``ValueError`` for an action outside the action
    space."""
    height, width = workspace.shape
    if primitive not in (0, 1):
        raise ValueError(f"primitive must be 0 (push) or 1 (grasp), got {primitive!r}")
    if not 0 <= rotation < num_rotations:
        raise ValueError(f"rotation must be in [0, {num_rotations}), got {rotation!r}")
    if not (0 <= row < height and 0 <= col < width):
        raise ValueError(f"pixel (row={row}, col={col}) outside the {height}×{width} heightmap")
    x, y = workspace.pixel_to_world(row, col)
    return x, y, rotation * 2 * math.pi / num_rotations


@dataclass
class PrimitiveOutcome:
    """What one executed primitive did."""

    primitive: int
    executed: bool
    grasp_success: bool = False
    grasped_body: int | None = None
    reason: str = ""
    sim_fault: str | None = None
    steps: int = 0
    pushed_out: int = 0
    """Objects the primitive left with their base centre outside the workspace (off the heightmap, or
    nearly), not grasped: taken away."""
    grasped_bodies: tuple[int, ...] = ()
    """Every object the grasp carried away (``grasped_body`` among them): two pinched together go together."""

    @property
    def sim_seconds(self) -> float:
        return self.steps * SIM_TIMESTEP


@dataclass
class WorkCell:
    """One simulator: build it once, ``reset_scene`` per episode, ``observe`` and ``execute`` per step."""

    config: WorkCellConfig = field(default_factory=WorkCellConfig)

    def __post_init__(self) -> None:
        cfg = self.config
        self.workspace = Workspace(resolution=cfg.resolution)
        self.camera = cfg.camera or realsense_d435i(self.workspace)
        self.rig = tuple(cfg.rig) if cfg.rig else dual_view_rig(self.workspace)
        self.object_set: ObjectSet = (
            object_set_from_mesh_dir(cfg.mesh_dir) if cfg.mesh_dir else get_object_set(cfg.object_set)
        )
        self.client = create_client(gui=cfg.gui)
        self.objects: list[SceneObject] = []
        self.scene_name = ""
        """The scene last laid out, an arrangement by its kind (``arranged-pack``), else as asked."""
        self.look: Look | None = None
        """The scene's randomised appearance and physics (:meth:`set_look`); ``None``: the simulator's own."""
        self._texture_dir: str | None = None
        self._build_world()

    def _build_world(self) -> None:
        """Empty the physics world and add the table and the robot, parked out of view."""
        reset_world(self.client)
        clear_shape_cache(self.client)
        self.objects = []
        self.table_id = create_table(self.client, self.workspace)
        self.robot = make_robot(self.config.robot, spec=self.config.gripper)
        self.robot.load(self.client, self.workspace)
        self.robot.park()

    # -- scenes -----------------------------------------------------------------------------------
    def reset_scene(
        self,
        rng: np.random.Generator,
        scene: str = "random",
        num_objects: int = 10,
        case_file: str | Path | None = None,
        object_names: Sequence[str] | None = None,
        case_objects: Sequence[TestCaseObject] | None = None,
    ) -> None:
        """Clear the table and lay out a new scene.

        ``object_names`` (names in the object set, repeats allowed) drops exactly those objects at
        random, as a random scene drops its own picks; it replaces ``scene`` and ``num_objects``.
        An arranged scene places up to ``num_objects`` (fewer only where its groups do not fit).
        Scene ``case`` reads ``case_file``, or places ``case_objects`` as they are.
        """
        one_of("scene", scene, SCENES)
        if scene == "case" and (case_file is None) == (case_objects is None):
            raise ValueError("scene 'case' needs a case_file or case_objects (one of them)")
        specs = None
        if object_names is not None:
            if isinstance(object_names, str) or not 1 <= len(object_names) <= scenes.MAX_OBJECTS:
                raise ValueError(
                    f"object_names must be a list of 1..{scenes.MAX_OBJECTS} names, got {object_names!r}"
                )
            specs = [self.object_set.get(name) for name in object_names]  # unknown names fail here
        case = layout = None
        name = "objects" if specs is not None else scene
        if scene == "case" and specs is None:
            case = (
                list(case_objects)
                if case_objects is not None
                else load_test_case(case_file, mesh_names=set(self.object_set.names))
            )
        elif scene in ARRANGED_SCENES and specs is None:
            kind, layout = arranged_layout(
                ARRANGED_SCENES[scene], self.object_set, num_objects, self.workspace, rng
            )
            name = f"{ARRANGED}-{kind}"
        self._build_world()
        self.look = None  # a new world has the simulator's own look until set_look gives it another
        self.scene_name = name
        if specs is not None:
            self.objects = drop_specs(self.client, self.workspace, specs, rng)
        elif case is not None:
            self.objects = arrange(self.client, self.workspace, case, self.object_set)
        elif layout is not None:
            self.objects = place_layout(self.client, self.workspace, layout, self.object_set)
        else:
            structure = "same" if scene == "same" else "different"
            self.objects = drop_random(
                self.client, self.workspace, self.object_set, num_objects, rng, structure
            )
        self.drop_objects_outside()

    def set_look(self, look: Look | None) -> None:
        """Give the scene laid out ``look``'s table, object colours and physics, and its light, camera error and
        depth artefacts to every observation until the next reset (``None``: nothing changes)."""
        if look is None:
            return
        if self._texture_dir is None:
            self._texture_dir = tempfile.mkdtemp(prefix="pushgrasp-textures-")
        self.table_id = apply_look(
            self.client, self.table_id, self.objects, look, self._texture_dir, self.workspace
        )
        self.look = look

    @property
    def camera_range(self) -> float:
        """Metres from the RGB-D camera down to the table (what a depth camera's artefacts scale with)."""
        return float(self.camera.position[2] - self.workspace.z_min)

    def object_ids(self) -> list[int]:
        return [o.body_id for o in self.objects]

    def object_centers(self) -> np.ndarray:
        """(N, 3) base positions of the objects on the table."""
        if not self.objects:
            return np.zeros((0, 3))
        return np.array([self.client.getBasePositionAndOrientation(i)[0] for i in self.object_ids()])

    @property
    def objects_left(self) -> int:
        return len(self.objects)

    # -- perception -------------------------------------------------------------------------------
    def observe(self, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Colour (uint8 H×W×3) and depth (float32 H×W, metres above the table) heightmaps.

        The robot is parked out of view first. ``rng`` draws the camera's depth noise, if it has any, and the
        depth artefacts of a :attr:`look`; its light and camera error apply to every render (the heightmap
        is computed from the nominal pose, as on a real cell), then the config's ``depth_filter``.
        """
        color, height = self._render(rng)
        if self.config.depth_filter != NO_FILTER:
            height = filter_heightmap(self.config.depth_filter, color, height)
        return color, height

    def _render(self, rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
        self.robot.park()
        look = self.look
        light = look.light.kwargs() if look is not None and look.light is not None else None
        error = None
        if look is not None and not look.camera_is_nominal:
            cx, cy = self.workspace.center
            error = pose_error_matrix(look.camera_error, (cx, cy, self.workspace.z_min))
        artifacts = look.depth if look is not None and rng is not None else None
        if self.config.heightmap_source == "ortho":
            color, height = render_orthographic_heightmap(
                self.client, self.workspace, light=light, pose_error=error
            )
            if artifacts is not None:  # as if the camera's depth made the map
                pixel = self.camera_range / self.camera.fx  # metres of table one camera pixel spans
                color, height = heightmap_artifacts(
                    color, height, artifacts, rng, self.camera_range, pixel / self.workspace.resolution
                )
            return color, height
        if self.config.heightmap_source == "rig":
            views = [
                heightmap_from_camera(
                    self.client,
                    camera,
                    self.workspace,
                    rng=rng,
                    light=light,
                    pose_error=error,
                    depth_artifacts=artifacts,
                )
                for camera in self.rig
            ]
            return fuse_heightmaps(views)
        return heightmap_from_camera(
            self.client,
            self.camera,
            self.workspace,
            rng=rng,
            light=light,
            pose_error=error,
            depth_artifacts=artifacts,
        )

    # -- acting -----------------------------------------------------------------------------------
    def execute(
        self, primitive: int, rotation: int, row: int, col: int, depth: np.ndarray, num_rotations: int = 16
    ) -> PrimitiveOutcome:
        """Run one primitive at heightmap cell (row, col), rotation k (angle k·2π/R).

        A successful grasp takes the object out of the scene, and so does a primitive that leaves an object
        with its base centre outside the workspace (``pushed_out``). Faults restore the scene as it was.
        """
        x, y, angle = action_target(self.workspace, primitive, rotation, row, col, num_rotations)
        ids = self.object_ids()
        snapshot = self.client.saveState()
        try:
            if primitive == 1:
                grasp = primitives.grasp(self.client, self.robot, self.workspace, depth, (x, y), angle, ids)
                outcome = PrimitiveOutcome(
                    1,
                    True,
                    grasp_success=grasp.success,
                    grasped_body=grasp.body_id if grasp.success else None,
                    reason=grasp.reason,
                    steps=grasp.steps,
                    grasped_bodies=grasp.body_ids if grasp.success else (),
                )
            else:
                push = primitives.push(self.client, self.robot, self.workspace, depth, (x, y), angle)
                outcome = PrimitiveOutcome(0, bool(push.executed), reason=push.reason, steps=push.steps)
            # Settle while the gripper still holds what it grasped, so the snapshot stays restorable
            # until the scene is known to be sound.
            outcome.steps += settle(self.client, ids, max_steps=self.config.settle_steps)
            fault = self.check_health(gripper_in_cell=True)
        except Exception as error:  # a simulator error must never end an episode
            outcome = PrimitiveOutcome(primitive, False, reason="exception")
            fault = f"exception: {type(error).__name__}: {error}"
        if fault is not None:
            self.client.restoreState(stateId=snapshot)
            outcome.sim_fault, outcome.grasp_success, outcome.grasped_body = fault, False, None
            outcome.grasped_bodies = ()
        else:
            for body in outcome.grasped_bodies:  # the cell carries away everything the grasp holds
                self._remove_body(body)
            # Outside the workspace an object is off the heightmap, invisible to the policy yet still
            # "left": taken away, as at reset, so an episode cannot stall on objects it cannot see.
            outcome.pushed_out = self.drop_objects_outside()
        self.client.removeState(snapshot)
        self.robot.park()
        return outcome

    def check_health(self, gripper_in_cell: bool = False) -> str | None:
        """A description of what is wrong with the simulation, or ``None`` when it is sound.

        ``gripper_in_cell`` also requires the tool to be over the work cell: true right after a
        primitive, false once the robot is parked out of the camera's view.
        """
        ws = self.workspace
        for obj in self.objects:
            position, orientation = self.client.getBasePositionAndOrientation(obj.body_id)
            if not all(math.isfinite(v) for v in (*position, *orientation)):
                return f"object {obj.body_id} has a NaN pose"
            if not ws.contains(position[0], position[1], margin=self.config.off_table_margin):
                return f"object {obj.body_id} left the table at ({position[0]:.3f}, {position[1]:.3f})"
            if position[2] < ws.z_min - 0.02:
                return f"object {obj.body_id} fell through the table (z = {position[2]:.3f} m)"
        tool = np.asarray(self.robot.tool_position(), dtype=float)
        if not np.all(np.isfinite(tool)):
            return "gripper pose is NaN"
        if gripper_in_cell and not ws.contains(tool[0], tool[1], margin=self.config.gripper_margin):
            return f"gripper left the work cell at ({tool[0]:.3f}, {tool[1]:.3f})"
        return None

    def _remove_body(self, body_id: int) -> None:
        kept = [o for o in self.objects if o.body_id != body_id]
        removed = [o for o in self.objects if o.body_id == body_id]
        remove_objects(self.client, removed)
        self.objects = kept

    def drop_objects_outside(self) -> int:
        """Objects that settled outside the workspace are not part of the task: take them away; how many."""
        outside = [
            o
            for o in self.objects
            if not self.workspace.contains(*self.client.getBasePositionAndOrientation(o.body_id)[0][:2])
        ]
        if outside:
            remove_objects(self.client, outside)
            self.objects = [o for o in self.objects if o not in outside]
        return len(outside)

    def close(self) -> None:
        if getattr(self, "client", None) is not None:
            self.client.disconnect()
            self.client = None
        if getattr(self, "_texture_dir", None) is not None:
            shutil.rmtree(self._texture_dir, ignore_errors=True)
            self._texture_dir = None
