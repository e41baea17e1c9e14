"""Objects the robot pushes and grasps: what each one is, named sets of them, and spawning.

An :class:`ObjectSpec` says how to build one rigid object (a mesh file, a URDF file, or a box or
cylinder primitive), its shape class and its contact parameters. Specs are grouped into named
:class:`ObjectSet` s (``get_object_set("blocks")``): VPG's 8 toy blocks, shipped as package data,
and an "unknown" set of 64 procedurally sized cuboids and cylinders plus blocky composites from
``pybullet_data/random_urdfs``, with a fixed train/test split; ``mixed-train`` is the blocks and the
unknown set's training split together. :func:`spawn_object` adds one to a
PyBullet client and caches its collision and visual shapes so scene resets do not rebuild hulls.

The body frame of every object sits at the centre of its bounding box (VPG's meshes already are
centred at their origin, in metres), so a pose always means "where the middle of the object is".
For VPG's blocks the body axes are V-REP's shape axes, so VPG's test-case poses apply as written.
"""

from __future__ import annotations

import hashlib
import logging
import weakref
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from pushgrasp.checks import one_of
from pushgrasp.geometry.workspace import VPG_WORKSPACE
from pushgrasp.sim.meshes import matrix_to_quaternion, read_obj_vertices, rotation_matrix

logger = logging.getLogger(__name__)

SHAPE_CLASSES = ("cube", "cylinder", "other")
"""Coarse shape classes; ``"cube"`` covers every cuboid."""
KINDS = ("mesh", "urdf", "box", "cylinder")
"""How an object is built."""

BLOCKS_DIR = Path(__file__).resolve().parent / "assets" / "blocks"
"""VPG's 8 toy-block meshes (metres, centred at the origin), BSD-2, see ``LICENSE-VPG`` there."""

DEFAULT_MASS = 0.1
DEFAULT_LATERAL_FRICTION = 0.8
# Rolling/spinning friction are torque lever arms in metres (Bullet multiplies them by the normal
# force). ~1 mm stops a lying cylinder within a few centimetres yet barely resists a push.
DEFAULT_ROLLING_FRICTION = 0.001
DEFAULT_SPINNING_FRICTION = 0.001
DEFAULT_RGBA = (0.6, 0.6, 0.6, 1.0)
MESH_COLLISION_MARGIN = 0.0001
"""Metres by which Bullet inflates a mesh's convex hull for its contact tests. Its default (≈ 0.9 mm here) made
a block rest 0.9 mm above the table and "flush" blocks sit 1.7 mm apart, its collision top a millimetre over
what the camera sees — enough for a pad closing over the seen top to catch it. At 0.1 mm a block rests within
0.06 mm of its true height (``tests/sim/test_objects.py``); at 0 Bullet's ray tests miss hulls."""

# Size limits for generated objects, so all fit an 85 mm parallel-jaw gripper with margin.
MAX_EXTENT = 0.08
"""Longest bounding-box edge of a rescaled random_urdfs shape, metres."""
MAX_MIDDLE_EXTENT = 0.055
"""Second-longest bounding-box edge of a rescaled random_urdfs shape, metres (its graspable width)."""

# VPG's blocks, from their geometry (hull/box volume ratios, cross-sections): 0 triangular prism
# 9.3x5x4.9 cm, 1 arch 10x5x5, 2 cuboid 5x5x2.5 (stored turned 15.39 deg about x), 3 cuboid
# 10x5x2.5, 4 cube 5, 6 cuboid 5x5x10, 7 half-cylinder r 2.5 x 5, 8 cylinder d 4.5 x 5.
# Only the arch is concave (mesh volume 198 cm³, hull 248 cm³); its tunnel holds a cylinder in
# some test cases, so it collides as the convex pieces in assets/blocks/collision/1.obj.
_VPG_BLOCK_CLASSES = {
    "0.obj": "other",
    "1.obj": "other",
    "2.obj": "cube",
    "3.obj": "cube",
    "4.obj": "cube",
    "6.obj": "cube",
    "7.obj": "other",
    "8.obj": "cylinder",
}
# VPG's test-case poses are those of V-REP's shape frames, which V-REP put at each mesh's
# bounding-box centre but aligned with the mesh's minimal box in its own axis order, not with the
# mesh axes. These rotations (body frame <- mesh coordinates) were fitted to the 11 published test
# cases: with them the 52 objects overlap by 1.2 mm in total (3.2 m without) and all rest 0.4-1 mm
# above the table. 3.obj appears in no case and 4.obj is a cube: identity for both.
_RY90 = ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0))
_CYCLE = ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
_C2, _S2 = float(np.cos(np.radians(-15.39))), float(np.sin(np.radians(-15.39)))
_VPG_BLOCK_FRAMES: dict[str, tuple[tuple[float, float, float], ...]] = {
    "0.obj": _RY90,
    "1.obj": _RY90,
    "2.obj": ((1.0, 0.0, 0.0), (0.0, _C2, -_S2), (0.0, _S2, _C2)),
    "7.obj": _CYCLE,
    "8.obj": _CYCLE,
}

# Fixed, hand-picked dimensions: the unknown set must be identical on every run and machine.
_UNKNOWN_CUBOIDS: tuple[tuple[float, float, float], ...] = (
    (0.030, 0.030, 0.030), (0.040, 0.040, 0.040), (0.050, 0.050, 0.050), (0.045, 0.045, 0.030),
    (0.060, 0.040, 0.030), (0.070, 0.035, 0.025), (0.080, 0.040, 0.020), (0.050, 0.030, 0.030),
    (0.060, 0.030, 0.050), (0.040, 0.025, 0.060), (0.090, 0.045, 0.030), (0.055, 0.055, 0.025),
    (0.065, 0.045, 0.045), (0.035, 0.035, 0.070), (0.075, 0.050, 0.025), (0.045, 0.030, 0.020),
)  # fmt: skip
"""Full edge lengths (x, y, z) in metres."""
_UNKNOWN_CYLINDERS: tuple[tuple[float, float], ...] = (
    (0.015, 0.030), (0.015, 0.060), (0.020, 0.020), (0.020, 0.040), (0.020, 0.070), (0.025, 0.025),
    (0.025, 0.050), (0.025, 0.080), (0.0175, 0.045), (0.0225, 0.030), (0.0275, 0.040), (0.0275, 0.020),
    (0.018, 0.080), (0.022, 0.060), (0.030, 0.030), (0.012, 0.050),
)  # fmt: skip
"""(radius, height) in metres."""
_NUM_RANDOM_URDFS = 32
"""How many random_urdfs composites join the unknown set (the first that qualify, by index)."""
_RANDOM_URDF_MAX_VERTICES = 600
_RANDOM_URDF_MIN_ASPECT = 0.2
"""Shortest/longest edge below this is a sliver: skipped (hard to see in a heightmap)."""
_TEST_EVERY = 4
"""Every 4th object of each class (in set order) is held out for testing: a 75/25 split."""


@dataclass(frozen=True)
class ObjectSpec:
    """How to build one rigid object. Hashable: it keys the per-client shape cache."""

    name: str
    """Unique within its set; for file-based objects the file name (VPG test cases use "0.obj")."""
    shape_class: str
    """One of :data:`SHAPE_CLASSES`."""
    kind: str
    """One of :data:`KINDS`."""
    path: str | None = None
    """Mesh (.obj) or URDF file, absolute; ``None`` for primitives."""
    collision_path: str | None = None
    """Optional .obj used for collisions instead of ``path``, e.g. a convex decomposition (each
    ``o`` group becomes one convex piece); a plain mesh collides as its convex hull."""
    size: tuple[float, ...] = ()
    """Box: full edge lengths (x, y, z); cylinder: (radius, height); metres. Empty for files."""
    scale: float = 1.0
    """Uniform scale applied to a mesh (metres per mesh unit) or URDF (``globalScaling``)."""
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Point of the unscaled mesh placed at the body origin (its bounding-box centre)."""
    frame_orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    """Quaternion [x, y, z, w] turning mesh axes into body axes: a body-frame point is
    ``R(frame_orientation) @ ((v - center) * scale)`` for a mesh vertex ``v``."""
    mass: float = DEFAULT_MASS
    lateral_friction: float = DEFAULT_LATERAL_FRICTION
    rolling_friction: float = DEFAULT_ROLLING_FRICTION
    spinning_friction: float = DEFAULT_SPINNING_FRICTION

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"ObjectSpec {self.name!r}: kind must be one of {KINDS}, got {self.kind!r}")
        if self.shape_class not in SHAPE_CLASSES:
            raise ValueError(
                f"ObjectSpec {self.name!r}: shape_class must be one of {SHAPE_CLASSES}, got {self.shape_class!r}"
            )
        if self.kind in ("mesh", "urdf") and not self.path:
            raise ValueError(f"ObjectSpec {self.name!r}: kind {self.kind!r} needs a file path")
        if self.collision_path is not None and self.kind != "mesh":
            raise ValueError(f"ObjectSpec {self.name!r}: collision_path only applies to kind 'mesh'")
        expected = {"box": 3, "cylinder": 2}.get(self.kind, 0)
        if len(self.size) != expected or any(not s > 0 for s in self.size):
            raise ValueError(
                f"ObjectSpec {self.name!r}: kind {self.kind!r} needs {expected} positive sizes, got {self.size!r}"
            )
        if len(self.frame_orientation) != 4 or not np.isclose(np.linalg.norm(self.frame_orientation), 1.0):
            raise ValueError(
                f"ObjectSpec {self.name!r}: frame_orientation must be a unit quaternion [x,y,z,w]"
            )
        if self.kind != "mesh" and tuple(self.frame_orientation) != (0.0, 0.0, 0.0, 1.0):
            raise ValueError(f"ObjectSpec {self.name!r}: frame_orientation only applies to kind 'mesh'")
        if not self.scale > 0 or not self.mass > 0:
            raise ValueError(
                f"ObjectSpec {self.name!r}: scale and mass must be > 0, got {self.scale}, {self.mass}"
            )
        if min(self.lateral_friction, self.rolling_friction, self.spinning_friction) < 0:
            raise ValueError(f"ObjectSpec {self.name!r}: friction coefficients must be >= 0")


@dataclass(frozen=True)
class ObjectSet:
    """A named, ordered collection of specs with unique names."""

    name: str
    specs: tuple[ObjectSpec, ...]
    _by_name: Mapping[str, ObjectSpec] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.specs:
            raise ValueError(f"object set {self.name!r} is empty")
        by_name = {s.name: s for s in self.specs}
        if len(by_name) != len(self.specs):
            raise ValueError(f"object set {self.name!r} has duplicate object names")
        object.__setattr__(self, "_by_name", MappingProxyType(by_name))

    def __len__(self) -> int:
        return len(self.specs)

    def __iter__(self) -> Iterator[ObjectSpec]:
        return iter(self.specs)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.specs)

    def get(self, name: str) -> ObjectSpec:
        """The spec called ``name``; ``KeyError`` listing the known names otherwise."""
        try:
            return self._by_name[name]
        except KeyError:
            raise UnknownNameError(
                f"object {name!r} is not in set {self.name!r}; known: {list(self.names)}"
            ) from None

    def of_class(self, shape_class: str) -> tuple[ObjectSpec, ...]:
        one_of("shape_class", shape_class, SHAPE_CLASSES)
        return tuple(s for s in self.specs if s.shape_class == shape_class)


class UnknownNameError(KeyError, ValueError):
    """A name that is not registered; catchable as ``KeyError`` or ``ValueError``."""

    def __str__(self) -> str:  # KeyError would show the message inside quotes
        return str(self.args[0]) if self.args else ""


# --------------------------------------------------------------------------- mesh helpers


@lru_cache(maxsize=4096)
def _local_points_cached(spec: ObjectSpec) -> np.ndarray | None:
    if spec.kind == "mesh":
        assert spec.path is not None
        points = (read_obj_vertices(spec.path) - np.asarray(spec.center)) * spec.scale
        points = points @ rotation_matrix(spec.frame_orientation).T
    elif spec.kind == "box":
        half = np.asarray(spec.size) / 2
        corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
        points = corners * half
    elif spec.kind == "cylinder":
        radius, height = spec.size
        angles = np.linspace(0.0, 2 * np.pi, 32, endpoint=False)
        ring = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1)
        points = np.concatenate(
            [
                np.column_stack([ring, np.full(32, -height / 2)]),
                np.column_stack([ring, np.full(32, height / 2)]),
            ]
        )
    else:  # URDFs may hold anything; callers fall back to the simulator's AABB
        return None
    points.setflags(write=False)
    return points


def local_points(spec: ObjectSpec) -> np.ndarray | None:
    """Points whose convex hull is the object, in its body frame (metres); ``None`` for URDFs."""
    return _local_points_cached(spec)


def extents(spec: ObjectSpec) -> np.ndarray | None:
    """Bounding-box edge lengths (x, y, z) in the body frame, metres; ``None`` for URDFs."""
    points = local_points(spec)
    return None if points is None else points.max(axis=0) - points.min(axis=0)


# --------------------------------------------------------------------------- object sets


def _blocks() -> ObjectSet:
    specs = []
    for fname, shape_class in _VPG_BLOCK_CLASSES.items():
        path = BLOCKS_DIR / fname
        if not path.is_file():
            raise FileNotFoundError(f"VPG block mesh missing from the package: {path}")
        collision = BLOCKS_DIR / "collision" / fname
        frame = _VPG_BLOCK_FRAMES.get(fname)
        specs.append(
            ObjectSpec(
                name=fname,
                shape_class=shape_class,
                kind="mesh",
                path=str(path),
                collision_path=str(collision) if collision.is_file() else None,
                frame_orientation=(0.0, 0.0, 0.0, 1.0) if frame is None else matrix_to_quaternion(frame),
            )
        )
    return ObjectSet("blocks", tuple(specs))


def _random_urdf_specs(count: int) -> list[ObjectSpec]:
    """The first ``count`` usable random_urdfs meshes by index, rescaled to gripper size."""
    import pybullet_data

    root = Path(pybullet_data.getDataPath()) / "random_urdfs"
    specs: list[ObjectSpec] = []
    for index in range(1000):  # bounded: the directory holds 000..999
        if len(specs) == count:
            break
        path = root / f"{index:03d}" / f"{index:03d}.obj"
        if not path.is_file():
            continue
        vertices = read_obj_vertices(path)
        if not 4 <= len(vertices) <= _RANDOM_URDF_MAX_VERTICES or not np.isfinite(vertices).all():
            continue  # e.g. 168.obj is all NaN
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        edges = np.sort(hi - lo)[::-1]
        if edges[2] <= 0 or edges[2] / edges[0] < _RANDOM_URDF_MIN_ASPECT:
            continue
        # The URDFs' own scale 0.015 gives 9-15 cm objects; shrink so the longest edge and the
        # graspable (second-longest) edge fit the gripper.
        scale = float(min(MAX_EXTENT / edges[0], MAX_MIDDLE_EXTENT / edges[1]))
        specs.append(
            ObjectSpec(
                name=f"random_urdf_{index:03d}",
                shape_class="other",
                kind="mesh",
                path=str(path),
                scale=round(scale, 6),
                center=tuple(float(c) for c in (lo + hi) / 2),
            )
        )
    if len(specs) < count:
        raise RuntimeError(f"only {len(specs)} usable meshes in {root}, expected {count}")
    return specs


@lru_cache(maxsize=1)
def _unknown_split() -> tuple[ObjectSet, ObjectSet, ObjectSet]:
    cuboids = [
        ObjectSpec(
            name=f"box_{round(sx * 1000)}x{round(sy * 1000)}x{round(sz * 1000)}",
            shape_class="cube",
            kind="box",
            size=(sx, sy, sz),
        )
        for sx, sy, sz in _UNKNOWN_CUBOIDS
    ]
    cylinders = [
        ObjectSpec(
            name=f"cylinder_r{r * 1000:g}_h{round(h * 1000)}",
            shape_class="cylinder",
            kind="cylinder",
            size=(r, h),
        )
        for r, h in _UNKNOWN_CYLINDERS
    ]
    others = _random_urdf_specs(_NUM_RANDOM_URDFS)
    train: list[ObjectSpec] = []
    test: list[ObjectSpec] = []
    for group in (cuboids, cylinders, others):
        for i, spec in enumerate(group):
            (test if i % _TEST_EVERY == _TEST_EVERY - 1 else train).append(spec)
    return (
        ObjectSet("unknown", tuple(cuboids + cylinders + others)),
        ObjectSet("unknown-train", tuple(train)),
        ObjectSet("unknown-test", tuple(test)),
    )


def _mixed_train() -> ObjectSet:
    # Every object a run may train on and none that evaluation tests on (unknown-test stays held out).
    return ObjectSet("mixed-train", _blocks().specs + _unknown_split()[1].specs)


OBJECT_SETS: Mapping[str, Callable[[], ObjectSet]] = MappingProxyType(
    {
        "blocks": _blocks,
        "unknown": lambda: _unknown_split()[0],
        "unknown-train": lambda: _unknown_split()[1],
        "unknown-test": lambda: _unknown_split()[2],
        "mixed-train": _mixed_train,
    }
)
"""Registered object sets: name -> builder. Use :func:`get_object_set`."""


@lru_cache(maxsize=16)
def get_object_set(name: str) -> ObjectSet:
    """The registered object set ``name`` (built once per process)."""
    if name not in OBJECT_SETS:
        raise UnknownNameError(
            f"unknown object set {name!r}; known: {sorted(OBJECT_SETS)} "
            "(for a directory of meshes use object_set_from_mesh_dir)"
        )
    return OBJECT_SETS[name]()


def _check_size(path: Path, extent: np.ndarray, scale: float) -> None:
    """A mesh larger than the table area the heightmaps cover could be neither seen whole nor grasped (the
    gripper opens 85 mm): refused, naming its size — a mesh in millimetres loaded at ``scale`` 1 is 1,000×."""
    side = min(VPG_WORKSPACE.x_max - VPG_WORKSPACE.x_min, VPG_WORKSPACE.y_max - VPG_WORKSPACE.y_min)
    if float(extent.max()) > side:
        raise ValueError(
            f"mesh {str(path)!r} is {' × '.join(f'{v:.3g}' for v in extent)} m at scale {scale:g}: larger than "
            f"the {side:.3f} m workspace; give its units with the mesh directory's scale (metres per unit)"
        )


def object_set_from_mesh_dir(
    path: str | Path,
    scale: float = 1.0,
    shape_classes: Mapping[str, str] | None = None,
    name: str | None = None,
) -> ObjectSet:
    """Every ``.obj`` and ``.urdf`` file directly in ``path``, sorted by file name.

    Meshes keep their own origin as the body frame (as VPG's test cases assume) and are scaled by
    ``scale`` (metres per mesh unit). ``shape_classes`` maps file names to a class; default "other".
    A mesh collides as its convex hull unless ``path/collision/<same name>`` exists: then that
    file's ``o`` groups are its convex pieces (needed for concave shapes such as VPG's arch).
    A file byte-identical to one of VPG's blocks takes that block's frame, collision pieces and
    class, so VPG's test cases arrange correctly from a copy of VPG's ``objects/blocks``.
    """
    directory = Path(path)
    if not directory.is_dir():
        raise FileNotFoundError(f"object mesh directory does not exist: {directory}")
    files = sorted(p for p in directory.iterdir() if p.is_file() and p.suffix.lower() in (".obj", ".urdf"))
    if not files:
        raise ValueError(f"no .obj or .urdf files in {directory}")
    classes = dict(shape_classes or {})
    unknown = set(classes) - {p.name for p in files}
    if unknown:
        raise ValueError(f"shape_classes names files not in {directory}: {sorted(unknown)}")
    known = _vpg_blocks_by_digest()
    specs = []
    for p in files:
        is_mesh = p.suffix.lower() == ".obj"
        block = known.get(_digest(p)) if is_mesh else None
        own_collision = directory / "collision" / p.name
        collision: str | None = None
        if is_mesh:  # an unusable mesh is refused here, not built into an invisible or unclearable object
            _check_size(p, np.ptp(read_obj_vertices(p, check=True), axis=0) * scale, scale)
        if is_mesh and own_collision.is_file():
            read_obj_vertices(own_collision, check=True)
            collision = str(own_collision.resolve())
        elif block is not None:
            collision = block.collision_path
        specs.append(
            ObjectSpec(
                name=p.name,
                shape_class=classes.get(p.name, block.shape_class if block else "other"),
                kind="mesh" if is_mesh else "urdf",
                path=str(p.resolve()),
                collision_path=collision,
                scale=scale,
                frame_orientation=block.frame_orientation if block else (0.0, 0.0, 0.0, 1.0),
            )
        )
    return ObjectSet(name or directory.name, tuple(specs))


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@lru_cache(maxsize=1)
def _vpg_blocks_by_digest() -> dict[str, ObjectSpec]:
    return {_digest(Path(spec.path)): spec for spec in get_object_set("blocks")}


# --------------------------------------------------------------------------- spawning

_ShapeEntry = tuple[int, int, tuple]
"""(collision shape id, visual shape id, collision signature used to detect a stale cache)."""
_SHAPE_CACHE: weakref.WeakKeyDictionary[BulletClient, dict[ObjectSpec, _ShapeEntry]] = (
    weakref.WeakKeyDictionary()
)


def clear_shape_cache(client: BulletClient) -> None:
    """Forget ``client``'s cached shapes; call after ``client.resetSimulation()``."""
    _SHAPE_CACHE.pop(client, None)


def _create_shapes(client: BulletClient, spec: ObjectSpec) -> tuple[int, int]:
    if spec.kind == "mesh":
        scale = [spec.scale] * 3
        rotation = list(spec.frame_orientation)
        offset = (-rotation_matrix(rotation) @ (np.asarray(spec.center) * spec.scale)).tolist()
        col = client.createCollisionShape(
            client.GEOM_MESH,
            fileName=spec.collision_path or spec.path,
            meshScale=scale,
            collisionFramePosition=offset,
            collisionFrameOrientation=rotation,
        )
        vis = client.createVisualShape(
            client.GEOM_MESH,
            fileName=spec.path,
            meshScale=scale,
            visualFramePosition=offset,
            visualFrameOrientation=rotation,
        )
    elif spec.kind == "box":
        half = [s / 2 for s in spec.size]
        col = client.createCollisionShape(client.GEOM_BOX, halfExtents=half)
        vis = client.createVisualShape(client.GEOM_BOX, halfExtents=half)
    else:
        radius, height = spec.size
        col = client.createCollisionShape(client.GEOM_CYLINDER, radius=radius, height=height)
        vis = client.createVisualShape(client.GEOM_CYLINDER, radius=radius, length=height)
    if col < 0 or vis < 0:
        raise RuntimeError(f"PyBullet could not build shapes for {spec.name!r} ({spec.path})")
    return col, vis


def _signature(client: BulletClient, body: int) -> tuple:
    # Geometry type, dimensions and child frames: enough to notice that a cached id now names a
    # different shape (ids restart from 0 after resetSimulation). Child ids are garbage in
    # PyBullet's answer for compounds, so they are left out.
    return tuple(
        (d[2], tuple(np.round(d[3], 6)), tuple(np.round(d[5], 6)))
        for d in client.getCollisionShapeData(body, -1)
    )


def spawn_object(
    client: BulletClient,
    spec: ObjectSpec,
    position: Sequence[float],
    orientation_quat: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
    rgba: Sequence[float] = DEFAULT_RGBA,
) -> int:
    """Add one object with its body frame at ``position`` / ``orientation_quat`` ([x, y, z, w]).

    Collision and visual shapes are built once per (client, spec) and reused.
    """
    if len(position) != 3 or len(orientation_quat) != 4 or len(rgba) != 4:
        raise ValueError(
            f"position needs 3, orientation_quat 4 ([x,y,z,w]) and rgba 4 values, got "
            f"{list(position)}, {list(orientation_quat)}, {list(rgba)}"
        )
    if spec.kind == "urdf":
        # URDFs are loaded whole each time; PyBullet's file cache still spares re-reading meshes.
        body = client.loadURDF(
            spec.path, basePosition=position, baseOrientation=orientation_quat, globalScaling=spec.scale
        )
    else:
        cache = _SHAPE_CACHE.setdefault(client, {})
        entry = cache.get(spec)
        if entry is None:
            col, vis = _create_shapes(client, spec)
        else:
            col, vis, _ = entry
        try:
            body = client.createMultiBody(
                baseMass=spec.mass,
                baseCollisionShapeIndex=col,
                baseVisualShapeIndex=vis,
                basePosition=position,
                baseOrientation=orientation_quat,
            )
        except pybullet.error:
            if entry is None:
                raise
            body = -1  # a cached id that no longer exists
        if entry is None:
            cache[spec] = (col, vis, _signature(client, body))
        elif body < 0 or _signature(client, body) != entry[2]:
            logger.warning("shape cache of this client is stale (resetSimulation?); rebuilding")
            if body >= 0:
                client.removeBody(body)
            clear_shape_cache(client)
            return spawn_object(client, spec, position, orientation_quat, rgba)
    client.changeDynamics(
        body,
        -1,
        mass=spec.mass,
        lateralFriction=spec.lateral_friction,
        rollingFriction=spec.rolling_friction,
        spinningFriction=spec.spinning_friction,
    )
    if spec.kind == "mesh":
        client.changeDynamics(body, -1, collisionMargin=MESH_COLLISION_MARGIN)
    client.changeVisualShape(body, -1, rgbaColor=list(rgba))
    return body
