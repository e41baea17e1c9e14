"""Scenes: VPG's test cases arranged and settled, random drops, determinism, settling."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pushgrasp.geometry.workspace import VPG_WORKSPACE
from pushgrasp.sim.client import create_client
from pushgrasp.sim.objects import get_object_set, local_points
from pushgrasp.sim.scenes import (
    VPG_COLORS,
    arrange,
    drop_random,
    drop_specs,
    remove_objects,
    scene_to_test_case,
    settle,
)
from pushgrasp.sim.table import create_table
from pushgrasp.sim.testcases import (
    TestCaseObject,
    load_test_case,
    quaternion_to_matrix,
    save_test_case,
    vpg_test_case_paths,
)

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
VPG_CASES = SHARED / "reference" / "vpg" / "test-cases"
CASE_FILES = sorted(VPG_CASES.glob("test-10-obj-*.txt")) if VPG_CASES.is_dir() else vpg_test_case_paths()


@pytest.fixture(scope="module")
def client():
    c = create_client()
    create_table(c, VPG_WORKSPACE)
    yield c
    c.disconnect()


def fresh_client():
    c = create_client()
    create_table(c, VPG_WORKSPACE)
    return c


def poses(client, scene) -> np.ndarray:
    return np.array([np.concatenate(client.getBasePositionAndOrientation(o.body_id)) for o in scene])


def lowest_point(client, scene_object) -> float:
    position, orientation = client.getBasePositionAndOrientation(scene_object.body_id)
    points = local_points(scene_object.spec) @ quaternion_to_matrix(orientation).T
    return position[2] + float(points[:, 2].min())


# --------------------------------------------------------------------------- VPG's test cases


def test_all_eleven_cases_are_tested():
    assert len(CASE_FILES) == 11


@pytest.mark.parametrize("path", CASE_FILES, ids=lambda p: p.stem)
def test_vpg_case_settles_in_place(client, path):
    """Spec: each published case loads, settles, and its median displacement is below 5 mm."""
    blocks = get_object_set("blocks")
    case = load_test_case(path, set(blocks.names))
    scene = arrange(client, VPG_WORKSPACE, case, blocks)
    try:
        assert len(scene) == len(case) >= 3
        final = poses(client, scene)[:, :3]
        displacement = np.linalg.norm(final - np.array([o.position for o in case]), axis=1)
        assert np.median(displacement) < 0.005, displacement
        # Stricter than the spec: no object of any case moves by 5 mm (they move < 1 mm).
        assert displacement.max() < 0.005, displacement
        for o, s in zip(case, scene):
            assert s.rgba == (*o.rgb, 1.0)
    finally:
        remove_objects(client, scene)


def test_arrange_lifts_an_object_out_of_the_table(client):
    blocks = get_object_set("blocks")
    sunk = TestCaseObject(
        mesh="4.obj", rgb=(0.2, 0.4, 0.6), position=(-0.5, 0.0, 0.0), euler_xyz=(0.0, 0.0, 0.3)
    )
    scene = arrange(client, VPG_WORKSPACE, [sunk], blocks, settle_steps=0)
    try:
        assert -0.0005 < lowest_point(client, scene[0]) < 0.002
        assert client.getBasePositionAndOrientation(scene[0].body_id)[0][2] == pytest.approx(0.026, abs=0.001)
    finally:
        remove_objects(client, scene)


def test_arrange_rejects_unknown_objects_before_spawning(client):
    before = client.getNumBodies()
    stranger = TestCaseObject(mesh="9.obj", rgb=(0, 0, 0), position=(-0.5, 0, 0.03), euler_xyz=(0, 0, 0))
    with pytest.raises(ValueError, match=r"9\.obj"):
        arrange(client, VPG_WORKSPACE, [stranger], get_object_set("blocks"))
    assert client.getNumBodies() == before


def test_scene_round_trips_through_a_test_case_file(client, tmp_path):
    blocks = get_object_set("blocks")
    scene = arrange(client, VPG_WORKSPACE, load_test_case(CASE_FILES[0], set(blocks.names)), blocks)
    try:
        before = poses(client, scene)
        path = tmp_path / "saved.txt"
        save_test_case(path, scene_to_test_case(client, scene))
    finally:
        remove_objects(client, scene)
    again = arrange(client, VPG_WORKSPACE, load_test_case(path, set(blocks.names)), blocks, settle_steps=0)
    try:
        after = poses(client, again)
        np.testing.assert_allclose(after[:, :3], before[:, :3], atol=1e-9)
        dots = np.abs(np.sum(after[:, 3:] * before[:, 3:], axis=1))  # q and -q are one rotation
        np.testing.assert_allclose(dots, 1.0, atol=1e-9)
    finally:
        remove_objects(client, again)


# --------------------------------------------------------------------------- random drops


def test_random_drop_rests_inside_the_workspace(client):
    scene = drop_random(client, VPG_WORKSPACE, get_object_set("blocks"), 10, np.random.default_rng(7))
    try:
        assert len(scene) == 10
        for o in scene:
            (x, y, z), _ = client.getBasePositionAndOrientation(o.body_id)
            assert VPG_WORKSPACE.contains(x, y), (x, y)
            assert 0.0 < z < 0.3
            assert lowest_point(client, o) > -0.003  # not sunk into the table
            v, w = client.getBaseVelocity(o.body_id)
            assert np.linalg.norm(v) < 0.02 and np.linalg.norm(w) < 0.2
        for i, o in enumerate(scene):
            np.testing.assert_allclose(o.rgba[:3], VPG_COLORS[i % 10])
            assert client.getVisualShapeData(o.body_id)[0][7] == pytest.approx(o.rgba)
    finally:
        remove_objects(client, scene)


def test_random_drop_of_unknown_objects(client):
    scene = drop_random(client, VPG_WORKSPACE, get_object_set("unknown-test"), 6, np.random.default_rng(1))
    try:
        assert all(VPG_WORKSPACE.contains(*poses(client, [o])[0, :2]) for o in scene)
    finally:
        remove_objects(client, scene)


def test_same_seed_gives_identical_poses_in_fresh_clients():
    results = []
    for seed in (5, 5, 6):
        c = fresh_client()
        try:
            scene = drop_random(c, VPG_WORKSPACE, get_object_set("blocks"), 6, np.random.default_rng(seed))
            results.append(([o.spec.name for o in scene], poses(c, scene)))
        finally:
            c.disconnect()
    assert results[0][0] == results[1][0]
    np.testing.assert_array_equal(results[0][1], results[1][1])
    assert not np.allclose(results[0][1][:, :3], results[2][1][:, :3], atol=1e-3)


def test_structure_same_and_different(client):
    blocks = get_object_set("blocks")
    same = drop_random(client, VPG_WORKSPACE, blocks, 4, np.random.default_rng(2), structure="same")
    names = {o.spec.name for o in same}
    remove_objects(client, same)
    assert len(names) == 1
    mixed = drop_random(
        client,
        VPG_WORKSPACE,
        blocks,
        8,
        np.random.default_rng(2),
        structure="different",
        final_settle_steps=0,
    )
    names = {o.spec.name for o in mixed}
    remove_objects(client, mixed)
    assert len(names) > 1


@pytest.mark.parametrize("count", [0, -1, 31, 2.5, True, "3"])
def test_drop_count_is_validated_before_any_work(client, count):
    before = client.getNumBodies()
    with pytest.raises(ValueError, match="count"):
        drop_random(client, VPG_WORKSPACE, get_object_set("blocks"), count, np.random.default_rng(0))
    assert client.getNumBodies() == before


def test_drop_other_arguments_are_validated(client):
    blocks = get_object_set("blocks")
    with pytest.raises(ValueError, match="structure"):
        drop_random(client, VPG_WORKSPACE, blocks, 3, np.random.default_rng(0), structure="odd")
    with pytest.raises(ValueError, match="Generator"):
        drop_random(client, VPG_WORKSPACE, blocks, 3, 42)


# --------------------------------------------------------------------------- settling


def test_settle_is_bounded_and_stops_early(client):
    blocks = get_object_set("blocks")
    falling = TestCaseObject(mesh="4.obj", rgb=(1, 1, 1), position=(-0.5, 0.0, 0.3), euler_xyz=(0, 0, 0))
    scene = arrange(client, VPG_WORKSPACE, [falling], blocks, settle_steps=0)
    try:
        body = scene[0].body_id
        assert settle(client, [body], max_steps=5) == 5  # still falling: the budget ends it
        used = settle(client, [body], max_steps=2000)
        assert used < 2000
        assert settle(client, [body], max_steps=100) < 10  # already at rest
        assert settle(client, [], max_steps=100) <= 3
    finally:
        remove_objects(client, scene)
    with pytest.raises(ValueError):
        settle(client, [], max_steps=-1)


def test_drop_specs_is_drop_random_with_the_picks_given():
    blocks = get_object_set("blocks")
    first, second = fresh_client(), fresh_client()
    try:
        rng = np.random.default_rng(5)
        scene = drop_random(first, VPG_WORKSPACE, blocks, 3, rng)
        again = np.random.default_rng(5)
        picks = again.integers(len(blocks.specs), size=3)  # drop_random's draw of the objects
        given = drop_specs(second, VPG_WORKSPACE, [blocks.specs[int(p)] for p in picks], again)
        assert [o.spec.name for o in given] == [o.spec.name for o in scene]
        np.testing.assert_array_equal(poses(second, given), poses(first, scene))
        with pytest.raises(ValueError, match=r"expected 1\.\.30 specs, got 0"):
            drop_specs(second, VPG_WORKSPACE, [], again)
    finally:
        first.disconnect()
        second.disconnect()
