"""Arranged scenes: layouts per seed, inside the workspace, apart, tight where they should be; placed, they rest."""

from __future__ import annotations

import numpy as np
import pytest

from pushgrasp.geometry.workspace import VPG_WORKSPACE
from pushgrasp.sim.arranged import (
    ARRANGED,
    ARRANGED_SCENES,
    ARRANGEMENTS,
    EDGE_INSET,
    GROUP_CLEARANCE,
    KIND_WEIGHTS,
    TIGHT,
    TIGHT_SPAN,
    TOUCH_GAP,
    arranged_layout,
    check_layout,
)
from pushgrasp.sim.env import PushGraspEnv
from pushgrasp.sim.objects import get_object_set, local_points
from pushgrasp.sim.resting import resting_pose
from pushgrasp.sim.settings import EnvConfig
from pushgrasp.sim.testcases import quaternion_to_matrix
from pushgrasp.sim.workcell import SCENES, WorkCell, WorkCellConfig

KINDS = sorted(ARRANGEMENTS)
BLOCKS = get_object_set("blocks")


def layout(kind, seed, count=10, object_set=BLOCKS):
    return arranged_layout(kind, object_set, count, VPG_WORKSPACE, np.random.default_rng(seed))[1]


def poses(placements) -> np.ndarray:
    return np.array([[*p.position, *p.orientation] for p in placements])


def inside_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Points strictly inside a counter-clockwise convex polygon (an independent test of overlap)."""
    edges = np.roll(polygon, -1, axis=0) - polygon
    rel = points[:, None, :] - polygon[None, :, :]
    cross = edges[None, :, 0] * rel[..., 1] - edges[None, :, 1] * rel[..., 0]
    return np.all(cross > 1e-9, axis=1)


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def footprint_distance(f: np.ndarray, g: np.ndarray) -> float:
    """Distance between two non-overlapping convex polygons: the closest vertex-to-edge pair."""
    return min(
        segment_distance(v, poly[i], poly[(i + 1) % len(poly)])
        for src, poly in ((f, g), (g, f))
        for v in src
        for i in range(len(poly))
    )


def test_scene_names_come_from_the_registry():
    assert ARRANGED in SCENES and all(f"{ARRANGED}-{k}" in SCENES for k in ARRANGEMENTS)
    assert set(ARRANGED_SCENES.values()) == {None, *ARRANGEMENTS}


def test_resting_poses_lie_flat_on_the_broadest_face():
    heights = {s.name: resting_pose(s).size[2] for s in BLOCKS}
    assert heights["6.obj"] == pytest.approx(0.05, abs=1e-3)  # the 5×5×10 cuboid lies down
    assert heights["8.obj"] == pytest.approx(0.05, abs=1e-3)  # the cylinder stands on its disc
    assert heights["2.obj"] == pytest.approx(0.025, abs=1e-3)  # the thin cuboid lies flat
    assert resting_pose(get_object_set("unknown-train").specs[0]) is not None


@pytest.mark.parametrize("kind", KINDS)
def test_layouts_are_a_function_of_their_seed(kind):
    first, again, other = layout(kind, 7), layout(kind, 7), layout(kind, 8)
    assert [p.spec.name for p in first] == [p.spec.name for p in again]
    np.testing.assert_array_equal(poses(first), poses(again))
    assert len(first) != len(other) or not np.array_equal(poses(first), poses(other))


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("object_set", ["blocks", "unknown-train"])
def test_layouts_are_inside_the_workspace_and_apart(kind, object_set):
    objects = get_object_set(object_set)
    for seed in range(12):
        placements = layout(kind, seed, count=10, object_set=objects)
        assert 1 <= len(placements) <= 10 and all(p.spec.name in objects for p in placements)
        check_layout(placements, VPG_WORKSPACE)
        corners = np.concatenate([p.footprint for p in placements])
        assert VPG_WORKSPACE.contains(*corners.min(axis=0)) and VPG_WORKSPACE.contains(*corners.max(axis=0))
        for i, p in enumerate(placements):
            # Independent of the generator's own check: a grid of points in each footprint lies in no other.
            u, v = np.meshgrid(np.linspace(0.02, 0.98, 9), np.linspace(0.02, 0.98, 9))
            a, b, d = p.footprint[0], p.footprint[1], p.footprint[3]
            points = a + u.reshape(-1, 1) * (b - a) + v.reshape(-1, 1) * (d - a)
            for j, q in enumerate(placements):
                assert i == j or not inside_polygon(points, q.footprint).any(), (seed, i, j)


def test_packs_touch_and_edge_rows_sit_on_the_edge():
    grid = layout("grid", 3)
    assert len({p.spec.name for p in grid}) == 1 and len(grid) in (8, 9, 10)  # one kind, complete rows
    ws = VPG_WORKSPACE
    for seed in range(8):
        for kind in ("pack", "grid"):
            pack = layout(kind, seed)
            for i, p in enumerate(pack):
                nearest = min(
                    footprint_distance(p.footprint, q.footprint) for j, q in enumerate(pack) if j != i
                )
                # Touching within the drawn gap, or a few mm more behind a shallower block (a 4.5 cm
                # cylinder in a 5 cm row): either way no fingertip fits in.
                assert nearest <= TOUCH_GAP[1] + 0.006, (kind, seed, i, nearest)
        for p in layout("edge-row", seed):
            x, y = p.footprint[:, 0], p.footprint[:, 1]
            to_edge = min(x.min() - ws.x_min, ws.x_max - x.max(), y.min() - ws.y_min, ws.y_max - y.max())
            assert 0 < to_edge <= EDGE_INSET[1] + 1e-6


def _packs(placements, gap=TOUCH_GAP[1] + 1e-4):
    """Groups of footprints within ``gap`` of each other (transitively)."""
    groups: list[set[int]] = []
    for i, p in enumerate(placements):
        near = [
            g
            for g in groups
            if any(footprint_distance(p.footprint, placements[j].footprint) <= gap for j in g)
        ]
        merged = {i}.union(*near)
        groups = [g for g in groups if g not in near] + [merged]
    return groups


@pytest.mark.parametrize("object_set", ["blocks", "unknown-train"])
def test_tight_packs_are_grids_wider_than_the_stroke_both_ways(object_set):
    objects = get_object_set(object_set)
    ws = VPG_WORKSPACE
    on_edge = 0
    for seed in range(12):
        placements = layout(TIGHT, seed, count=10, object_set=objects)
        # What is left too few for a pack stays out: one block, or a few of the small unknown objects.
        assert (9 if object_set == "blocks" else 6) <= len(placements) <= 10, (seed, len(placements))
        for pack in _packs(placements):
            members = [placements[i] for i in pack]
            assert len(members) >= 2 and len({p.spec.name for p in members}) == 1  # one kind, never alone
            corners = np.concatenate([p.footprint for p in members])
            # Wider than the stroke along both of the pack's own axes (its first footprint's edges).
            edges = members[0].footprint[[1, 3]] - members[0].footprint[0]
            axes = edges / np.linalg.norm(edges, axis=1, keepdims=True)
            spans = np.ptp(corners @ axes.T, axis=0)
            assert spans.min() >= TIGHT_SPAN - 1e-6, (seed, spans)
            x, y = corners[:, 0], corners[:, 1]
            to_edge = min(x.min() - ws.x_min, ws.x_max - x.max(), y.min() - ws.y_min, ws.y_max - y.max())
            on_edge += to_edge <= EDGE_INSET[1] + 1e-6
            for other in _packs(placements):
                if other != pack:  # packs stand apart: room for a fingertip, not for a grasp
                    d = min(
                        footprint_distance(placements[i].footprint, placements[j].footprint)
                        for i in pack
                        for j in other
                    )
                    assert d >= GROUP_CLEARANCE[0] - 1e-6, (seed, d)
    assert on_edge > 0  # some packs stand against an edge
    assert len(layout(TIGHT, 0, count=1)) == 1  # a one-object scene is a lone object


def test_arranged_draws_tight_packs_by_their_weight():
    kinds = [arranged_layout(None, BLOCKS, 4, VPG_WORKSPACE, np.random.default_rng(s))[0] for s in range(600)]
    share = KIND_WEIGHTS[TIGHT] / (KIND_WEIGHTS[TIGHT] + len(ARRANGEMENTS) - 1)
    assert abs(kinds.count(TIGHT) / len(kinds) - share) < 0.07 and set(kinds) == set(ARRANGEMENTS)


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="kind"):
        arranged_layout("pyramid", BLOCKS, 5, VPG_WORKSPACE, np.random.default_rng(0))
    with pytest.raises(ValueError, match="count"):
        arranged_layout("pack", BLOCKS, 0, VPG_WORKSPACE, np.random.default_rng(0))
    with pytest.raises(ValueError, match="Generator"):
        arranged_layout("pack", BLOCKS, 5, VPG_WORKSPACE, 0)
    with pytest.raises(ValueError, match="arranged_fraction"):
        EnvConfig(arranged_fraction=1.5)
    with pytest.raises(ValueError, match="arranged_fraction"):
        PushGraspEnv(arranged_fraction=-0.1)


@pytest.fixture(scope="module")
def cell():
    work_cell = WorkCell(WorkCellConfig(resolution=0.004))
    yield work_cell
    work_cell.close()


@pytest.mark.parametrize("kind", KINDS)
def test_each_kind_rests_on_the_table_where_it_was_put(cell, kind):
    for seed in range(2):
        cell.reset_scene(np.random.default_rng(seed), scene=f"{ARRANGED}-{kind}", num_objects=10)
        planned = layout(kind, seed)
        assert cell.scene_name == f"{ARRANGED}-{kind}" and cell.objects_left == len(planned)
        assert cell.check_health() is None
        for p, o in zip(planned, cell.objects):
            position, orientation = cell.client.getBasePositionAndOrientation(o.body_id)
            lowest = position[2] + float(
                (local_points(o.spec) @ quaternion_to_matrix(orientation).T)[:, 2].min()
            )
            assert -0.001 < lowest < 0.003, (seed, o.spec.name, lowest)  # resting on the table, not tipped
            assert np.linalg.norm(np.subtract(position, p.position)) < 0.005, (seed, o.spec.name)
        depth = cell.observe()[1]
        assert depth.max() > 0.02


def test_env_with_arranged_fraction_one_yields_arranged_scenes():
    env = PushGraspEnv(num_objects=6, resolution=0.004, arranged_fraction=1.0)
    mixed = PushGraspEnv(num_objects=6, resolution=0.004, arranged_fraction=0.5)
    try:
        first, info = env.reset(seed=4)
        assert info["scene"].startswith(f"{ARRANGED}-") and info["objects_left"] >= 1
        again, info_again = env.reset(seed=4)
        assert info_again["scene"] == info["scene"]
        np.testing.assert_array_equal(first["depth"], again["depth"])  # a function of the reset seed
        _, named = env.reset(seed=4, options={"scene": "random"})  # an explicit scene is honoured
        assert named["scene"] == "random"
        scenes = [mixed.reset(seed=s)[1]["scene"] for s in range(8)]
        assert "random" in scenes and any(s.startswith(ARRANGED) for s in scenes)
    finally:
        env.close()
        mixed.close()


def test_a_tight_layout_of_two_objects_always_holds_one():
    """Two objects where every kind drawn needs a 2 × 2 pack (seed 167) once left the layout empty, which
    stopped a training run; one lone object is placed instead, and every other layout is as it was."""
    blocks = get_object_set("blocks")
    kind, placements = arranged_layout(TIGHT, blocks, 2, VPG_WORKSPACE, np.random.default_rng(167))
    assert kind == TIGHT and len(placements) == 1
    check_layout(placements, VPG_WORKSPACE)
    counts = [
        len(arranged_layout(TIGHT, blocks, 2, VPG_WORKSPACE, np.random.default_rng(s))[1]) for s in range(300)
    ]
    assert min(counts) >= 1 and counts.count(2) > 280
