"""Procedurally arranged scenes: objects set down touching each other, the scenes pushing is meant for.

VPG's random drops rarely leave two objects flush; its 11 hand-made test cases are mostly that. This
module generates such arrangements from a seed. Kinds (:data:`ARRANGEMENTS`):

* ``pack`` — one tight cluster, objects end to end in rows, each row flush against the next;
* ``grid`` — the tightest pack: one object kind in a complete grid, touching on every side;
* ``edge-row`` — rows of touching objects pressed against the workspace edges;
* ``side-by-side`` — pairs and triples flush along their narrow side, the groups apart;
* ``mixed`` — singles, pairs, triples and 2×2 blocks of mixed shapes;
* ``tight`` — packs that a push opens, or a grasp aimed across an outer corner: one object kind in a complete
  grid wider than the gripper's stroke both ways (bars side by side, cubes 2×2), so every other grasp has a
  pad on a neighbour of the same height; half the packs against a workspace edge.

Each object rests on its broadest flat face (:mod:`pushgrasp.sim.resting`, from its hull points, so any mesh,
box or cylinder works; URDF objects have no known geometry and are left out), turned a quarter-turn multiple
inside its group; a group is turned and moved as a whole. The layout is numpy only — :func:`arranged_layout` returns
:class:`Placement` s and checks their footprints lie inside the workspace and do not overlap — and
:func:`place_layout` puts them in a simulator through :func:`pushgrasp.sim.scenes.arrange`, as a test case.
Every random choice comes from the ``np.random.Generator`` passed in.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np
from pybullet_utils.bullet_client import BulletClient
from scipy.spatial.transform import Rotation

from pushgrasp.geometry.workspace import Workspace
from pushgrasp.sim.objects import ObjectSet, ObjectSpec
from pushgrasp.sim.resting import arrangeable_specs, resting_pose
from pushgrasp.sim.robots.gripper import DEFAULT_GRIPPER
from pushgrasp.sim.scenes import MAX_OBJECTS, REST_GAP, VPG_COLORS, SceneObject, arrange
from pushgrasp.sim.testcases import TestCaseObject, quaternion_to_euler_xyz

TOUCH_GAP = (0.0005, 0.002)
"""Metres between touching neighbours, drawn per joint: no fingertip enters it, and it keeps the hulls'
collision margins from pushing the neighbours apart when the scene settles."""
GROUP_CLEARANCE = (0.03, 0.06)
"""Metres between separate groups (``side-by-side``): room for a fingertip, not for a whole grasp."""
MIXED_CLEARANCE = (0.012, 0.04)
EDGE_INSET = (0.001, 0.005)
"""How far inside the workspace edge an ``edge-row`` row's outer faces lie."""
MARGIN = 0.005
"""Footprints of free-standing groups stay this far inside the workspace."""
PLACE_TRIES = 40
"""Random poses tried for a group before it loses an object (bounded rejection sampling)."""
TIGHT_SPAN = DEFAULT_GRIPPER.stroke + 0.005
"""A ``tight`` pack is at least this wide both ways (the 2F-85's 85 mm stroke and 5 mm): no grasp spans a
whole row of it, so a grasp needs a pad between two objects."""
TIGHT_EDGE = 0.5
"""The share of ``tight`` packs set against a workspace edge, where the beyond is not part of the task."""
TIGHT = "tight"
"""The kind of packs that a push, or a pinch across an outer corner, opens (:func:`_tight`)."""
KIND_WEIGHTS: dict[str, float] = {TIGHT: 4.0}
"""How often ``arranged`` draws a kind, relative to 1 for each kind not named: ``tight`` in 4 of 9 scenes,
so that a learner meets packs a push opens often enough to find the push (the ``fast`` preset's 30 %
arrangements make that 13 % of its training scenes)."""


@dataclass(frozen=True)
class Placement:
    """One object of a layout: where its body goes and the footprint rectangle it covers."""

    spec: ObjectSpec
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    footprint: np.ndarray
    """(4, 2) corners of the rectangle it covers on the table, counter-clockwise."""


# ----------------------------------------------------------------------------------- groups


@dataclass(frozen=True)
class _Item:
    """An object inside a group: its local centre and quarter turns in the group frame."""

    spec: ObjectSpec
    quarter: int
    center: tuple[float, float]
    half: tuple[float, float]


_Builder = Callable[[Sequence[ObjectSpec]], list[_Item]]
"""Lays out a group's objects (in the group frame)."""


def _footprint_size(spec: ObjectSpec, quarter: int) -> tuple[float, float]:
    sx, sy, _ = resting_pose(spec).size
    return (sy, sx) if quarter % 2 else (sx, sy)


def _row(specs: Sequence[ObjectSpec], rng: np.random.Generator, along: str) -> list[_Item]:
    """Objects in a line along the group's x, touching, their back faces flush on y = 0.

    ``along``: which side of each object runs along the line — ``narrow`` (long sides face each other,
    side by side), ``long`` (end to end, a brick row) or ``any`` (drawn per object).
    """
    items, x = [], 0.0
    for spec in specs:
        sx, sy, _ = resting_pose(spec).size
        quarter = {"narrow": int(sx > sy), "long": int(sx < sy)}.get(along, int(rng.integers(2)))
        quarter += 2 * int(rng.integers(2))  # a half turn changes nothing in the footprint but the look
        w, d = _footprint_size(spec, quarter)
        items.append(_Item(spec, quarter, (x + w / 2, d / 2), (w / 2, d / 2)))
        x += w + rng.uniform(*TOUCH_GAP)
    return items


def _stack(rows: Sequence[Sequence[ObjectSpec]], rng: np.random.Generator, along: str) -> list[_Item]:
    """:func:`_row` s stacked along y, each flush against the one before, shifted along x at random
    within the longest row (a staggered, gap-free cluster)."""
    built = [_row(r, rng, along) for r in rows if r]
    lengths = [max(it.center[0] + it.half[0] for it in row) for row in built]
    items: list[_Item] = []
    y = 0.0
    for row, length in zip(built, lengths):
        shift = rng.uniform(0.0, max(lengths) - length)
        depth = max(2 * it.half[1] for it in row)
        items += [_Item(it.spec, it.quarter, (it.center[0] + shift, it.center[1] + y), it.half) for it in row]
        y += depth + rng.uniform(*TOUCH_GAP)
    return items


def _grid(specs: Sequence[ObjectSpec], rng: np.random.Generator, cols: int) -> list[_Item]:
    """Rows of ``cols`` touching objects in any orientation."""
    return _stack([specs[i : i + cols] for i in range(0, len(specs), cols)], rng, "any")


def _uniform_grid(
    specs: Sequence[ObjectSpec], rng: np.random.Generator, cols: int, quarter: int
) -> list[_Item]:
    """Rows of ``cols`` objects all turned by ``quarter`` quarter turns, touching on every side."""
    w, d = _footprint_size(specs[0], quarter)
    items: list[_Item] = []
    y = 0.0
    for start in range(0, len(specs), cols):
        x = 0.0
        for spec in specs[start : start + cols]:
            items.append(_Item(spec, quarter, (x + w / 2, y + d / 2), (w / 2, d / 2)))
            x += w + rng.uniform(*TOUCH_GAP)
        y += d + rng.uniform(*TOUCH_GAP)
    return items


def _brick_pack(specs: Sequence[ObjectSpec], rng: np.random.Generator) -> list[_Item]:
    """Objects end to end in rows of about equal length, near square overall: every row has the depth
    of its objects' narrow side, so no object sticks out of the pack."""
    lengths = [max(resting_pose(s).size[:2]) for s in specs]
    area = sum(max(resting_pose(s).size[:2]) * min(resting_pose(s).size[:2]) for s in specs)
    target = math.sqrt(area) * rng.uniform(0.8, 1.25)
    rows: list[list[ObjectSpec]] = [[]]
    length = 0.0
    for spec, w in zip(specs, lengths):
        if rows[-1] and length + w / 2 > target:  # the next object would end mostly past the target
            rows.append([])
            length = 0.0
        rows[-1].append(spec)
        length += w
    return _stack(rows, rng, "long")


def _centered(items: list[_Item]) -> tuple[list[_Item], tuple[float, float]]:
    """The group moved so its bounding box is centred on the origin, and that box's half extents."""
    low = np.min([np.subtract(it.center, it.half) for it in items], axis=0)
    high = np.max([np.add(it.center, it.half) for it in items], axis=0)
    mid = 0.5 * (low + high)
    moved = [_Item(it.spec, it.quarter, tuple(np.subtract(it.center, mid)), it.half) for it in items]
    return moved, tuple(0.5 * (high - low))


def _corners(center: Sequence[float], half: Sequence[float], yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * np.asarray(half)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center)


def _separated(a: np.ndarray, b: np.ndarray, gap: float) -> bool:
    """Whether convex polygons ``a`` and ``b`` are at least ``gap`` apart along one of their edge normals."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.column_stack([edges[:, 1], -edges[:, 0]])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        pa, pb = a @ normals.T, b @ normals.T
        if np.any((pb.min(axis=0) - pa.max(axis=0) >= gap) | (pa.min(axis=0) - pb.max(axis=0) >= gap)):
            return True
    return False


def _inside(corners: np.ndarray, area: Workspace) -> bool:
    return bool(
        np.all(corners[:, 0] >= area.x_min)
        and np.all(corners[:, 0] <= area.x_max)
        and np.all(corners[:, 1] >= area.y_min)
        and np.all(corners[:, 1] <= area.y_max)
    )


def _to_placements(items: list[_Item], center: Sequence[float], yaw: float) -> list[Placement]:
    c, s = math.cos(yaw), math.sin(yaw)
    out = []
    for it in items:
        rest = resting_pose(it.spec)
        x, y = (
            center[0] + c * it.center[0] - s * it.center[1],
            center[1] + s * it.center[0] + c * it.center[1],
        )
        turn = yaw + it.quarter * math.pi / 2
        rotation = Rotation.from_euler("z", turn) * Rotation.from_quat(rest.orientation)
        # Body origin = footprint centre minus the turned offset of the resting box's centre.
        ox, oy, oz = rest.offset
        ct, st = math.cos(turn), math.sin(turn)
        position = (x - (ct * ox - st * oy), y - (st * ox + ct * oy), REST_GAP + rest.size[2] / 2 - oz)
        qx, qy, qz, qw = rotation.as_quat()
        out.append(
            Placement(
                it.spec,
                tuple(float(v) for v in position),
                (float(qx), float(qy), float(qz), float(qw)),
                _corners((x, y), it.half, yaw),
            )
        )
    return out


def _place_group(
    items: list[_Item],
    placed: list[Placement],
    area: Workspace,
    rng: np.random.Generator,
    clearance: float,
    yaw: float | None = None,
) -> list[Placement] | None:
    """The group at a random pose in ``area`` at least ``clearance`` from ``placed``; ``None`` if no try fits."""
    items, half = _centered(items)
    for attempt in range(PLACE_TRIES):
        # Late tries go axis-aligned: a long group that fits no slanted pose may still fit straight.
        turn = yaw if yaw is not None else rng.uniform(0, 2 * math.pi)
        if yaw is None and attempt >= PLACE_TRIES // 2:
            turn = math.pi / 2 * int(rng.integers(4))
        box = _corners((0.0, 0.0), half, turn)
        low = (area.x_min - box[:, 0].min(), area.y_min - box[:, 1].min())
        high = (area.x_max - box[:, 0].max(), area.y_max - box[:, 1].max())
        if low[0] > high[0] or low[1] > high[1]:
            continue
        center = (rng.uniform(low[0], high[0]), rng.uniform(low[1], high[1]))
        group = _to_placements(items, center, turn)
        if all(_separated(g.footprint, p.footprint, clearance) for g in group for p in placed):
            return group
    return None


def _add_group(
    build: _Builder,
    specs: list[ObjectSpec],
    placed: list[Placement],
    area: Workspace,
    rng: np.random.Generator,
    clearance: float,
) -> list[Placement]:
    """Place the group ``build(specs)``, dropping its last object while it does not fit (maybe all)."""
    while specs:
        group = _place_group(build(specs), placed, area, rng, clearance)
        if group is not None:
            return group
        specs = specs[:-1]
    return []


def _pick(pool: Sequence[ObjectSpec], count: int, rng: np.random.Generator, same: bool) -> list[ObjectSpec]:
    if same:
        return [pool[int(rng.integers(len(pool)))]] * count
    return [pool[int(i)] for i in rng.integers(len(pool), size=count)]


# ----------------------------------------------------------------------------------- kinds


def _pack(pool: Sequence[ObjectSpec], count: int, ws: Workspace, rng: np.random.Generator) -> list[Placement]:
    specs = _pick(pool, count, rng, same=bool(rng.random() < 0.5))
    return _add_group(partial(_brick_pack, rng=rng), specs, [], ws.shrunk(MARGIN), rng, 0.0)


def _grid_pack(
    pool: Sequence[ObjectSpec], count: int, ws: Workspace, rng: np.random.Generator
) -> list[Placement]:
    """The tightest pack: one object kind in a complete rows × cols grid, all the same way round."""
    spec = pool[int(rng.integers(len(pool)))]
    cols = min(count, int(rng.integers(2, 5)))
    specs = [spec] * (max(1, count // cols) * cols)
    build = partial(_uniform_grid, rng=rng, cols=cols, quarter=int(rng.integers(4)))
    return _add_group(build, specs, [], ws.shrunk(MARGIN), rng, 0.0)


def _edge_center(
    half: Sequence[float], side: int, ws: Workspace, inset: float, t: float
) -> tuple[float, float]:
    """Centre of a group of half extents ``half`` turned ``side`` quarter turns (0: y_min, 1: x_max,
    2: y_max, 3: x_min) whose back (local −y) lies ``inset`` inside that edge, ``t`` along it."""
    depth = inset + half[1]
    return {
        0: (t, ws.y_min + depth),
        1: (ws.x_max - depth, t),
        2: (t, ws.y_max - depth),
        3: (ws.x_min + depth, t),
    }[int(side)]


def _place_on_edge(
    items: list[_Item],
    side: int,
    placed: list[Placement],
    ws: Workspace,
    rng: np.random.Generator,
    inset: float,
) -> list[Placement] | None:
    """The group with its back ``inset`` inside the ``side`` edge at a random place along it, at least
    ``GROUP_CLEARANCE[0]`` from ``placed``; ``None`` if no try fits."""
    items, half = _centered(items)
    along = (ws.x_min, ws.x_max) if side % 2 == 0 else (ws.y_min, ws.y_max)
    span = along[1] - along[0] - 2 * half[0] - 2 * MARGIN
    for _ in range(PLACE_TRIES if span >= 0 else 0):
        t = along[0] + MARGIN + half[0] + rng.uniform(0, span)
        trial = _to_placements(items, _edge_center(half, side, ws, inset, t), float(side) * math.pi / 2)
        if all(_separated(g.footprint, p.footprint, GROUP_CLEARANCE[0]) for g in trial for p in placed):
            return trial
    return None


def _edge_row(
    pool: Sequence[ObjectSpec], count: int, ws: Workspace, rng: np.random.Generator
) -> list[Placement]:
    placed: list[Placement] = []
    sides = rng.permutation(4)  # 0: y_min, 1: x_max, 2: y_max, 3: x_min; the row's back faces the edge
    left = count
    for i, side in enumerate(sides):
        if left <= 0:
            break
        size = left if i == len(sides) - 1 else int(min(left, rng.integers(2, 5)))
        specs = _pick(pool, size, rng, same=bool(rng.random() < 0.5))
        inset = rng.uniform(*EDGE_INSET)
        group = None
        while specs and group is None:
            row = _row(specs, rng, along=str(rng.choice(["narrow", "long"])))
            group = _place_on_edge(row, int(side), placed, ws, rng, inset)
            if group is None:
                specs = specs[:-1]
        placed += group or []
        left -= len(group) if group else size
    return placed


def _groups(
    count: int,
    ws: Workspace,
    rng: np.random.Generator,
    clearance: tuple[float, float],
    next_group: Callable[[int], tuple[_Builder, list[ObjectSpec]]],
) -> list[Placement]:
    """Groups placed one after another until ``count`` objects were tried: ``next_group(left)`` gives the
    next group's builder and objects (``left``: how many are still to go), each group set a clearance drawn
    from the range ``clearance`` away from those placed (objects that do not fit are left out)."""
    placed: list[Placement] = []
    left = count
    while left > 0:
        build, specs = next_group(left)
        placed += _add_group(build, specs, placed, ws.shrunk(MARGIN), rng, rng.uniform(*clearance))
        left -= len(specs)
    return placed


def _side_by_side(
    pool: Sequence[ObjectSpec], count: int, ws: Workspace, rng: np.random.Generator
) -> list[Placement]:
    def row(left: int) -> tuple[_Builder, list[ObjectSpec]]:
        size = int(min(left, rng.integers(2, 4))) if left > 1 else 1
        specs = _pick(pool, size, rng, same=bool(rng.random() < 0.5))
        return partial(_row, rng=rng, along="narrow"), specs

    return _groups(count, ws, rng, GROUP_CLEARANCE, row)


def _mixed(
    pool: Sequence[ObjectSpec], count: int, ws: Workspace, rng: np.random.Generator
) -> list[Placement]:
    def row_or_grid(left: int) -> tuple[_Builder, list[ObjectSpec]]:
        size = int(min(left, rng.integers(1, 5)))
        specs = _pick(pool, size, rng, same=False)
        build = partial(_grid, rng=rng, cols=2) if size == 4 else partial(_row, rng=rng, along="any")
        return build, specs

    return _groups(count, ws, rng, MIXED_CLEARANCE, row_or_grid)


def _tight_grid(spec: ObjectSpec, rng: np.random.Generator, most: int) -> tuple[int, int, int] | None:
    """(quarter, cols, rows) of the smallest complete grid of ``spec``, at a random quarter turn, at least
    :data:`TIGHT_SPAN` wide both ways (now and then doubled in depth); ``None`` if it needs more than ``most``."""
    quarter = int(rng.integers(4))
    w, d = _footprint_size(spec, quarter)
    cols, rows = math.ceil(TIGHT_SPAN / w), math.ceil(TIGHT_SPAN / d)
    # A second row end to end now and then, so some bars have no free end.
    if rows * cols * 2 <= most and rng.random() < 0.3:
        rows *= 2
    return (quarter, cols, rows) if cols * rows <= most else None


def _tight(
    pool: Sequence[ObjectSpec], count: int, ws: Workspace, rng: np.random.Generator
) -> list[Placement]:
    """Packs of one object kind each, complete grids at least :data:`TIGHT_SPAN` wide both ways, turned at
    random or set against an edge, :data:`GROUP_CLEARANCE` apart; one lone object where ``count`` is 1, or
    where no pack fits ``count``. Objects left over too few for any pack (one block; two of a kind that needs
    2×2) are left out."""
    placed: list[Placement] = []
    left = count
    for _ in range(4 * count):  # bounded: a draw whose pack is too big for what is left draws again
        if left <= 0 or (placed and left < 2):
            break
        spec = pool[int(rng.integers(len(pool)))]
        grid = _tight_grid(spec, rng, left) if left >= 2 else (0, 1, 1)
        if grid is None:
            continue
        quarter, cols, rows = grid
        items = _uniform_grid([spec] * (cols * rows), rng, cols=cols, quarter=quarter)
        group = None
        if rng.random() < TIGHT_EDGE:
            group = _place_on_edge(items, int(rng.integers(4)), placed, ws, rng, rng.uniform(*EDGE_INSET))
        if group is None:
            group = _place_group(items, placed, ws.shrunk(MARGIN), rng, rng.uniform(*GROUP_CLEARANCE))
        if group is None:
            continue
        placed += group
        left -= len(group)
    # No pack fit what was left (two objects, every kind drawn needing 2 × 2): one lone object instead, as
    # for a count of 1, so a layout always holds one (drawn only here: every other layout is as it was).
    for _ in range(4 * count if not placed else 0):
        spec = pool[int(rng.integers(len(pool)))]
        items = _uniform_grid([spec], rng, cols=1, quarter=0)
        group = _place_group(items, [], ws.shrunk(MARGIN), rng, rng.uniform(*GROUP_CLEARANCE))
        if group is not None:
            return group
    return placed


Layout = Callable[[Sequence[ObjectSpec], int, Workspace, np.random.Generator], list[Placement]]
ARRANGEMENTS: dict[str, Layout] = {
    "pack": _pack,
    "grid": _grid_pack,
    "edge-row": _edge_row,
    "side-by-side": _side_by_side,
    "mixed": _mixed,
    TIGHT: _tight,
}
"""Arrangement kinds by name: ``(pool of specs, count, workspace, rng) -> placements``."""
ARRANGED = "arranged"
"""Scene name of an arrangement whose kind is drawn per scene; ``arranged-<kind>`` fixes the kind."""
ARRANGED_SCENES: dict[str, str | None] = {ARRANGED: None, **{f"{ARRANGED}-{k}": k for k in ARRANGEMENTS}}
"""Scene name → arrangement kind (``None``: drawn from the scene's rng)."""


def check_layout(
    placements: Sequence[Placement], workspace: Workspace, min_gap: float = TOUCH_GAP[0]
) -> None:
    """Raise ``ValueError`` unless every footprint lies inside ``workspace`` and any two are
    ``min_gap`` apart (less a micrometre for rounding)."""
    for i, p in enumerate(placements):
        if not _inside(p.footprint, workspace):
            raise ValueError(
                f"object {i} ({p.spec.name}) reaches outside the workspace: {p.footprint.tolist()}"
            )
        for j in range(i):
            if not _separated(p.footprint, placements[j].footprint, min_gap - 1e-6):
                raise ValueError(f"objects {j} and {i} overlap (closer than {min_gap} m)")


def arranged_layout(
    kind: str | None,
    object_set: ObjectSet,
    count: int,
    workspace: Workspace,
    rng: np.random.Generator,
) -> tuple[str, list[Placement]]:
    """A checked layout of up to ``count`` objects of ``object_set``: (kind, placements).

    ``kind`` ``None`` draws one of :data:`ARRANGEMENTS` from ``rng``, weighted by :data:`KIND_WEIGHTS`.
    Fewer than ``count`` objects come back only when the drawn groups do not fit the workspace, or (``tight``)
    where too few are left for a pack; at least one always does.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or not 1 <= count <= MAX_OBJECTS:
        raise ValueError(f"count must be an integer in [1, {MAX_OBJECTS}], got {count!r}")
    kinds = list(ARRANGEMENTS)
    if kind is None:
        weights = np.array([KIND_WEIGHTS.get(k, 1.0) for k in kinds])
        kind = kinds[int(rng.choice(len(kinds), p=weights / weights.sum()))]
    if kind not in ARRANGEMENTS:
        raise ValueError(f"arrangement kind must be one of {kinds}, got {kind!r}")
    placements = ARRANGEMENTS[kind](arrangeable_specs(object_set), int(count), workspace, rng)
    if not placements:
        raise ValueError(f"no {kind!r} arrangement of {object_set.name!r} objects fits {workspace}")
    check_layout(placements, workspace)
    return kind, placements


def placed(
    entries: Sequence[tuple[ObjectSpec, tuple[float, float], int]],
    center: Sequence[float],
    yaw: float = 0.0,
) -> list[Placement]:
    """Placements of objects given by their footprint centre in a group frame (metres) and quarter turns,
    each on its broadest face; the group frame's origin goes to ``center``, turned by ``yaw``."""
    items = []
    for spec, xy, quarter in entries:
        if resting_pose(spec) is None:
            raise ValueError(f"object {spec.name!r} has no known geometry to place")
        w, d = _footprint_size(spec, quarter)
        items.append(_Item(spec, int(quarter), (float(xy[0]), float(xy[1])), (w / 2, d / 2)))
    return _to_placements(items, center, yaw)


def layout_case(placements: Sequence[Placement]) -> list[TestCaseObject]:
    """``placements`` as a test case, in VPG's colours by index."""
    return [
        TestCaseObject(
            mesh=p.spec.name,
            rgb=tuple(float(c) for c in VPG_COLORS[i % len(VPG_COLORS)]),
            position=p.position,
            euler_xyz=quaternion_to_euler_xyz(p.orientation),
        )
        for i, p in enumerate(placements)
    ]


def place_layout(
    client: BulletClient,
    workspace: Workspace,
    placements: Sequence[Placement],
    object_set: ObjectSet,
    settle_steps: int = 240,
) -> list[SceneObject]:
    """Put ``placements`` in the simulator as a test case (VPG's colours by index) and let them settle."""
    return arrange(client, workspace, layout_case(placements), object_set, settle_steps=settle_steps)
