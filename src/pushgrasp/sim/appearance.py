"""What a real work cell varies from day to day and cell to cell, drawn per episode: the table's colour and
texture, the objects' colours, the light, the camera's pose against its calibration, the depth camera's
artefacts, and the objects' mass and friction.

A :class:`Randomization` holds the ranges; :meth:`Randomization.draw` turns an episode's seeded rng into
one :class:`Look`, which the work cell applies to its world (:func:`apply_look`) and its renders (lighting,
the camera's pose error, :mod:`~pushgrasp.perception.depth_artifacts`). :data:`APPEARANCES` names them:
``none`` (the simulator as VPG's: nothing drawn, nothing changed), ``randomized`` (what training draws),
and held-out settings training never draws (``wood``, ``dark``, ``bright-specular``, ``noisy-depth``,
``camera-off``), each outside the training ranges in the way its name says.

Where the training ranges come from:

* **Table.** Lab benches, painted tables, laminates and metal plates: any hue, saturation ≤ 0.6, value
  0.15–0.85, plain or a fine speckle (laminate, MDF). A wooden grain is held out (``wood``: a brown
  table, RGB (150, 110, 70), on which the model shipped before this cleared nothing).
* **Light.** Overhead lab light (EN 12464-1 asks 500 lx of a laboratory; daylight and lamps vary it by a
  third), after the camera's auto exposure: 0.7–1.3 × the simulator's brightness, from 50–90° elevation, a warm/cool tint of ± 10 %;
  specular 0–0.3 (matte painted blocks). ``dark`` is 0.35 ×, ``bright-specular`` 1.6 × with specular 0.9.
* **Camera.** A hand–eye calibration's residual: ≤ 2 mm and ≤ 0.5°. ``pushgrasp real calibrate`` refuses a
  fit whose residual is over 5 mm (``--max-rmse``); on the fake cell it fits the pose to 0.2 mm and 0.03°; a
  real cell, with the D435's depth noise and the UR5's ± 0.1 mm repeatability (its data sheet), lies between.
  The heightmap is always computed from the *nominal* pose, as on the real cell. ``camera-off`` is 5 mm, 1°.
* **Depth.** The D435's own figures (:mod:`~pushgrasp.perception.depth_artifacts`): noise 0.6–1.25 × its
  RMS formula (sub-pixel 0.05–0.1), bias ± 3 mm, up to half the pixels of an occlusion band, of a dark
  surface and a third of saturated ones missing. ``noisy-depth`` is 3 ×, ± 5 mm, 90 % of those holes.
* **Physics.** Wooden and plastic toy blocks of VPG's sizes, 40–150 g for a 5 cm cube (0.7–1.5 × the
  simulator's 100 g), friction 0.5–1.0 on a table of 0.5–1.0 (wood on wood 0.25–0.5 dry, rubberised
  laminate up to 1; Engineering ToolBox's friction table).
"""

from __future__ import annotations

import colorsys
import itertools
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image
from pybullet_utils.bullet_client import BulletClient

from pushgrasp.checks import one_of
from pushgrasp.geometry.workspace import Workspace
from pushgrasp.perception.camera import D435_COLOR_FOCAL
from pushgrasp.perception.depth_artifacts import DepthArtifacts, edge_band_per_metre
from pushgrasp.sim.scenes import SceneObject
from pushgrasp.sim.table import TABLE_COLOR, create_table

__all__ = [
    "APPEARANCES",
    "HELD_OUT",
    "NOMINAL",
    "TABLES",
    "TEXTURES",
    "WOOD_TABLE",
    "Light",
    "Look",
    "Randomization",
    "apply_look",
    "get_appearance",
    "pose_error_matrix",
    "table_texture",
]

NOMINAL = "none"
"""The appearance that draws nothing and changes nothing."""
TEXTURES = ("plain", "speckle", "grain")
"""Table textures: one colour, a fine laminate speckle, a wooden grain (held out of training)."""
_TEXTURE_SIZE = 512
"""Texels across the table's 0.75 m: 1.5 mm each, finer than a 2 mm heightmap cell."""

Range = tuple[float, float]
_TEXTURE_NAMES = itertools.count()


@dataclass(frozen=True)
class Light:
    """The renderer's light (PyBullet's ``getCameraImage`` lighting arguments)."""

    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient: float = 0.6
    diffuse: float = 0.35
    specular: float = 0.05

    def kwargs(self) -> dict[str, Any]:
        return {
            "lightDirection": list(self.direction),
            "lightColor": list(self.color),
            "lightAmbientCoeff": self.ambient,
            "lightDiffuseCoeff": self.diffuse,
            "lightSpecularCoeff": self.specular,
        }


@dataclass(frozen=True)
class Look:
    """One episode's appearance and physics (what :meth:`Randomization.draw` returns)."""

    table_rgb: tuple[float, float, float] = TABLE_COLOR[:3]
    table_texture: str = "plain"
    texture_seed: int = 0
    texture_contrast: float = 0.0
    object_rgbs: tuple[tuple[float, float, float], ...] | None = None
    """One colour per object in scene order (cycled); ``None``: the scene's own colours."""
    light: Light | None = None
    """``None``: the renderer's default light."""
    camera_error: tuple[float, ...] = (0.0,) * 6
    """The camera's true pose against its calibration: (dx, dy, dz) metres, (roll, pitch, yaw) radians,
    about the table's centre."""
    depth: DepthArtifacts | None = None
    mass_scale: float = 1.0
    object_friction: float | None = None
    table_friction: float | None = None

    @property
    def camera_is_nominal(self) -> bool:
        return not any(self.camera_error)


def pose_error_matrix(error: tuple[float, ...], pivot: tuple[float, float, float]) -> np.ndarray:
    """4×4 world transform that takes a camera at its calibrated pose to its true one: a rotation of
    (roll, pitch, yaw) about ``pivot``, then the shift (dx, dy, dz)."""
    dx, dy, dz, roll, pitch, yaw = (float(v) for v in error)
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    rot = np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
    p = np.asarray(pivot, dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = p - rot @ p + np.array([dx, dy, dz])
    return out


def _uniform(rng: np.random.Generator, r: Range) -> float:
    lo, hi = r
    return float(lo if lo == hi else rng.uniform(lo, hi))


def _check_range(name: str, r: Range, low: float | None = None, high: float | None = None) -> None:
    ok = len(r) == 2 and all(isinstance(v, int | float) and math.isfinite(v) for v in r) and r[0] <= r[1]
    ok = ok and (low is None or r[0] >= low) and (high is None or r[1] <= high)
    if not ok:
        bounds = f" within [{low}, {high}]" if low is not None or high is not None else ""
        raise ValueError(f"appearance {name} must be a (low, high) pair, low <= high{bounds}; got {r!r}")


@dataclass(frozen=True)
class Randomization:
    """The ranges one episode's :class:`Look` is drawn from (uniform in each)."""

    table_hue: Range = (0.0, 1.0)
    table_saturation: Range = (0.0, 0.6)
    table_value: Range = (0.15, 0.85)
    table_textures: tuple[str, ...] = ("plain", "speckle")
    texture_contrast: Range = (0.05, 0.25)
    object_saturation: Range = (0.3, 1.0)
    """Objects' colours: any hue at this saturation and ``object_value``."""
    object_value: Range = (0.3, 1.0)
    random_object_colors: bool = True
    """``False``: the objects keep the scene's own colours (VPG's palette)."""
    light_intensity: Range = (0.7, 1.3)
    light_elevation_deg: Range = (50.0, 90.0)
    light_tint: Range = (-0.1, 0.1)
    specular: Range = (0.0, 0.3)
    camera_shift: Range = (0.0, 0.002)
    """Metres the camera's true position is off its calibration (a random direction)."""
    camera_turn_deg: Range = (0.0, 0.5)
    """Degrees its true orientation is off (about a random axis)."""
    depth_noise: Range = (0.6, 1.25)
    depth_bias: Range = (-0.003, 0.003)
    edge_hole_rate: Range = (0.0, 0.5)
    dark_hole_rate: Range = (0.0, 0.5)
    dark_below: float = 40.0
    bright_hole_rate: Range = (0.0, 0.3)
    bright_above: float = 250.0
    mass_scale: Range = (0.7, 1.5)
    object_friction: Range | None = (0.5, 1.0)
    table_friction: Range | None = (0.5, 1.0)
    fixed_table_rgb: tuple[float, float, float] | None = None
    """A held-out table colour (overrides the hue/saturation/value ranges)."""
    same_as_table: float = 0.0
    """Chance that an object takes the table's colour, so only depth shows it: a grey part on a grey bench,
    an unpainted wooden block on a wooden table (and the pretrained tests' depth-only block). Drawn after
    everything else, and only when above 0, so the other looks' draws are unchanged."""

    def __post_init__(self) -> None:
        for name in (
            "table_hue",
            "table_saturation",
            "table_value",
            "texture_contrast",
            "object_saturation",
            "object_value",
        ):
            _check_range(name, getattr(self, name), 0.0, 1.0)
        if not self.table_textures or set(self.table_textures) - set(TEXTURES):
            raise ValueError(
                f"appearance table_textures must be a non-empty subset of {TEXTURES}, got {self.table_textures!r}"
            )
        _check_range("light_intensity", self.light_intensity, 0.0)
        _check_range("light_elevation_deg", self.light_elevation_deg, 0.0, 90.0)
        _check_range("light_tint", self.light_tint, -0.5, 0.5)
        _check_range("specular", self.specular, 0.0, 1.0)
        _check_range("camera_shift", self.camera_shift, 0.0, 0.05)
        _check_range("camera_turn_deg", self.camera_turn_deg, 0.0, 10.0)
        _check_range("depth_noise", self.depth_noise, 0.0)
        _check_range("depth_bias", self.depth_bias, -0.05, 0.05)
        for name in ("edge_hole_rate", "dark_hole_rate", "bright_hole_rate"):
            _check_range(name, getattr(self, name), 0.0, 1.0)
        _check_range("mass_scale", self.mass_scale, 0.01)
        for name in ("object_friction", "table_friction"):
            if getattr(self, name) is not None:
                _check_range(name, getattr(self, name), 0.0, 5.0)
        if not 0.0 <= self.same_as_table <= 1.0:
            raise ValueError(f"appearance same_as_table must lie in [0, 1], got {self.same_as_table!r}")
        if self.same_as_table > 0 and not self.random_object_colors:
            raise ValueError(
                "appearance same_as_table needs random_object_colors (the palette is the scene's)"
            )

    def draw(
        self,
        rng: np.random.Generator,
        num_objects: int,
        camera_range: float = 0.7,
        focal_px: float = D435_COLOR_FOCAL,
    ) -> Look:
        """One episode's look, a function of ``rng``'s state (a range whose ends are equal draws nothing).
        ``camera_range`` (metres to the table) and ``focal_px`` (the camera's): the occlusion band's width."""
        if self.fixed_table_rgb is not None:
            table = tuple(float(c) for c in self.fixed_table_rgb)
            rng.random(3)  # three draws, as the colour ranges of the training draw take
        else:
            hsv = (
                _uniform(rng, self.table_hue),
                _uniform(rng, self.table_saturation),
                _uniform(rng, self.table_value),
            )
            table = tuple(float(c) for c in colorsys.hsv_to_rgb(*hsv))
        texture = self.table_textures[int(rng.integers(len(self.table_textures)))]
        texture_seed = int(rng.integers(2**31))
        contrast = _uniform(rng, self.texture_contrast)
        objects = None
        n = max(int(num_objects), 1)
        hues, sats, vals = rng.random(n), rng.random(n), rng.random(n)
        if self.random_object_colors:
            lo_s, hi_s = self.object_saturation
            lo_v, hi_v = self.object_value
            objects = tuple(
                tuple(
                    float(c)
                    for c in colorsys.hsv_to_rgb(h, lo_s + s * (hi_s - lo_s), lo_v + v * (hi_v - lo_v))
                )
                for h, s, v in zip(hues, sats, vals, strict=True)
            )
        intensity = _uniform(rng, self.light_intensity)
        elevation = math.radians(_uniform(rng, self.light_elevation_deg))
        azimuth = float(rng.uniform(0.0, 2.0 * math.pi))
        tint = _uniform(rng, self.light_tint)
        light = Light(
            direction=(
                math.cos(elevation) * math.cos(azimuth),
                math.cos(elevation) * math.sin(azimuth),
                math.sin(elevation),
            ),
            color=(min(1.0 + tint, 1.0), 1.0, min(1.0 - tint, 1.0)),
            ambient=0.6 * intensity,
            diffuse=0.35 * intensity,
            specular=_uniform(rng, self.specular),
        )
        shift, turn = _uniform(rng, self.camera_shift), math.radians(_uniform(rng, self.camera_turn_deg))
        shift_dir = rng.standard_normal(3)
        turn_axis = rng.standard_normal(3)
        shift_v = shift * shift_dir / max(float(np.linalg.norm(shift_dir)), 1e-12)
        turn_v = turn * turn_axis / max(float(np.linalg.norm(turn_axis)), 1e-12)
        band = edge_band_per_metre(focal_px, camera_range)
        depth = DepthArtifacts(
            noise_scale=_uniform(rng, self.depth_noise),
            bias=_uniform(rng, self.depth_bias),
            edge_band=band,
            edge_hole_rate=_uniform(rng, self.edge_hole_rate),
            dark_below=self.dark_below,
            dark_hole_rate=_uniform(rng, self.dark_hole_rate),
            bright_above=self.bright_above,
            bright_hole_rate=_uniform(rng, self.bright_hole_rate),
        )
        mass = _uniform(rng, self.mass_scale)
        friction = _uniform(rng, self.object_friction) if self.object_friction is not None else None
        table_friction = _uniform(rng, self.table_friction) if self.table_friction is not None else None
        if self.same_as_table > 0 and objects is not None:
            same = rng.random(len(objects)) < self.same_as_table
            objects = tuple(table if s else rgb for s, rgb in zip(same, objects, strict=True))
        return Look(
            table_rgb=table,  # type: ignore[arg-type]
            table_texture=texture,
            texture_seed=texture_seed,
            texture_contrast=contrast,
            object_rgbs=objects,
            light=light,
            camera_error=(*shift_v.tolist(), *turn_v.tolist()),
            depth=depth,
            mass_scale=mass,
            object_friction=friction,
            table_friction=table_friction,
        )


RANDOMIZED = Randomization()
_WOOD = (150 / 255, 110 / 255, 70 / 255)
# A cell drifted since its calibration (the ranges widened where a lab's light, a varnished surface, a
# bumped camera mount and a D4xx's plain-scene noise take them): light 0.6-1.45 x, specular to 0.6 with up
# to 60 % of saturated pixels' depth missing, the camera <= 3.5 mm and 0.8 deg off, depth noise 0.5-2.2 x
# its RMS formula (sub-pixel 0.04-0.18: the tuning white paper's 0.05-0.1 on textured scenes, worse on
# plain ones), bias +- 4 mm, up to 70 % of edge and dark pixels missing. Every held-out setting still
# lies outside it (its test).
DRIFTED = replace(
    RANDOMIZED,
    light_intensity=(0.6, 1.45),
    specular=(0.0, 0.6),
    bright_hole_rate=(0.0, 0.6),
    camera_shift=(0.0, 0.0035),
    camera_turn_deg=(0.0, 0.8),
    depth_noise=(0.5, 2.2),
    depth_bias=(-0.004, 0.004),
    edge_hole_rate=(0.0, 0.7),
    dark_hole_rate=(0.0, 0.7),
)
APPEARANCES: dict[str, Randomization | None] = {
    NOMINAL: None,
    "randomized": RANDOMIZED,
    "drifted": DRIFTED,
    # The drifted cell where one object in five has the table's colour (see same_as_table).
    "camouflage": replace(DRIFTED, same_as_table=0.2),
    # Held out: each leaves the training ranges where its name says and draws the rest as training does.
    "wood": replace(
        RANDOMIZED, fixed_table_rgb=_WOOD, table_textures=("grain",), texture_contrast=(0.25, 0.35)
    ),
    "dark": replace(RANDOMIZED, light_intensity=(0.35, 0.35)),
    "bright-specular": replace(
        RANDOMIZED,
        light_intensity=(1.6, 1.6),
        specular=(0.9, 0.9),
        bright_hole_rate=(0.9, 0.9),
        bright_above=230.0,
    ),
    "noisy-depth": replace(
        RANDOMIZED,
        depth_noise=(3.0, 3.0),
        depth_bias=(0.005, 0.005),
        edge_hole_rate=(0.9, 0.9),
        dark_hole_rate=(0.9, 0.9),
        dark_below=60.0,
    ),
    "camera-off": replace(RANDOMIZED, camera_shift=(0.005, 0.005), camera_turn_deg=(1.0, 1.0)),
}
"""Appearances by name (``env.appearance``, ``pushgrasp evaluate --appearance``)."""
TRAINING = ("randomized", "drifted", "camouflage")
"""The appearances a training run draws from: today's ranges, a drifted cell's wider ones, and those with
objects the table's colour."""
HELD_OUT = tuple(name for name in APPEARANCES if name not in (NOMINAL, *TRAINING))
"""The appearances training never draws (the transfer benchmark's rows)."""


WOOD_TABLE = Look(table_rgb=_WOOD, table_texture="grain", texture_seed=31, texture_contrast=0.3)
"""A wooden table (the held-out brown with a grain) and nothing else changed."""
TABLES: dict[str, Look | None] = {"grey": None, "wood": WOOD_TABLE}
"""Fixed tables by name (the fake real cell's ``--fake-table``): the simulator's grey, or wood."""


def get_appearance(name: str) -> Randomization | None:
    """The ranges of appearance ``name`` (``None`` for ``none``); ``ValueError`` naming the known ones."""
    one_of("appearance", name, tuple(APPEARANCES))
    return APPEARANCES[name]


def table_texture(
    kind: str, rgb: tuple[float, float, float], contrast: float, seed: int, size: int = _TEXTURE_SIZE
) -> np.ndarray:
    """A ``[size, size, 3]`` uint8 texture of ``kind`` around colour ``rgb``: a speckle of texel-sized grains
    (a laminate), or a wooden grain — rings that wander (a sine of a smoothed noise field) along one axis."""
    one_of("table texture", kind, TEXTURES)
    rng = np.random.default_rng(seed)
    base = np.asarray(rgb, dtype=np.float64)[None, None, :]
    if kind == "plain":
        field_ = np.zeros((size, size))
    elif kind == "speckle":
        field_ = rng.standard_normal((size, size))
    else:
        coarse = rng.standard_normal((6, 3)).astype(np.float32)  # slow along the grain, slower across it
        wobble = np.asarray(Image.fromarray(coarse).resize((size, size), Image.BICUBIC))
        y = np.arange(size)[:, None] / size
        x = np.arange(size)[None, :] / size
        rings = np.sin(2 * math.pi * (24.0 * x + 0.8 * wobble + 0.3 * y))
        field_ = 0.7 * np.sign(rings) * np.abs(rings) ** 0.5 + 0.3 * rng.standard_normal((size, size))
    field_ = np.clip(field_, -2.5, 2.5) / 2.5
    image = base * (1.0 + contrast * field_[..., None] * 2.0)
    return np.clip(np.rint(image * 255.0), 0, 255).astype(np.uint8)


def apply_look(
    client: BulletClient,
    table_id: int,
    objects: list[SceneObject],
    look: Look,
    texture_dir: str | Path,
    workspace: Workspace,
) -> int:
    """Give the world ``look``'s table (colour, texture written as a PNG under ``texture_dir``), object
    colours and physics, and return the table's body id (a textured table is a new body, its top's texture
    coordinates spanning it); the light, the camera error and the depth artefacts apply to renders."""
    folder = Path(texture_dir)
    folder.mkdir(parents=True, exist_ok=True)
    if look.table_texture == "plain":
        client.changeVisualShape(table_id, -1, rgbaColor=[*look.table_rgb, 1.0])
    else:  # no step runs between the removal and the new table, so what rests on it stays as it was
        friction = client.getDynamicsInfo(table_id, -1)[1]
        client.removeBody(table_id)
        table_id = create_table(client, workspace, top_uvs=True)
        client.changeDynamics(table_id, -1, lateralFriction=friction)
        image = table_texture(look.table_texture, look.table_rgb, look.texture_contrast, look.texture_seed)
        # PyBullet keeps a texture by its file name for the client's life: a new name each time, removed once read.
        path = folder / f"table-{look.table_texture}-{look.texture_seed}-{next(_TEXTURE_NAMES)}.png"
        Image.fromarray(image).save(path)
        texture = client.loadTexture(str(path))
        path.unlink(missing_ok=True)
        client.changeVisualShape(table_id, -1, textureUniqueId=texture, rgbaColor=[1.0, 1.0, 1.0, 1.0])
    if look.table_friction is not None:
        client.changeDynamics(table_id, -1, lateralFriction=look.table_friction)
    for i, obj in enumerate(objects):
        if look.object_rgbs:
            client.changeVisualShape(
                obj.body_id, -1, rgbaColor=[*look.object_rgbs[i % len(look.object_rgbs)], 1.0]
            )
        dynamics: dict[str, float] = {}
        if look.mass_scale != 1.0:
            dynamics["mass"] = obj.spec.mass * look.mass_scale
        if look.object_friction is not None:
            dynamics["lateralFriction"] = look.object_friction
        if dynamics:
            client.changeDynamics(obj.body_id, -1, **dynamics)
    return table_id
