"""Randomised appearance and physics: off changes nothing, on is a function of the seed, the
held-out settings lie outside what training draws, and each part reaches the world and the renders."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from pushgrasp.perception.depth_artifacts import DepthArtifacts
from pushgrasp.sim.appearance import (
    APPEARANCES,
    HELD_OUT,
    NOMINAL,
    RANDOMIZED,
    TRAINING,
    Look,
    Randomization,
    get_appearance,
    pose_error_matrix,
    table_texture,
)
from pushgrasp.sim.env import PushGraspEnv

CLEAN = replace(  # everything drawn except what blurs a render: no depth artefacts, no camera error
    RANDOMIZED,
    depth_noise=(0.0, 0.0),
    depth_bias=(0.0, 0.0),
    edge_hole_rate=(0.0, 0.0),
    dark_hole_rate=(0.0, 0.0),
    bright_hole_rate=(0.0, 0.0),
    camera_shift=(0.0, 0.0),
    camera_turn_deg=(0.0, 0.0),
)


def _steps(env: PushGraspEnv, seed: int, n: int = 2):
    obs, _ = env.reset(seed=seed)
    frames = [obs]
    for k in range(n):
        obs, *_ = env.step(np.array([1, 0, 100 + 10 * k, 112]))
        frames.append(obs)
    return frames


def test_none_is_the_simulator_as_it_was():
    plain, named = PushGraspEnv(num_objects=4), PushGraspEnv(num_objects=4, appearance=NOMINAL)
    try:
        for a, b in zip(_steps(plain, 3), _steps(named, 3), strict=True):
            np.testing.assert_array_equal(a["color"], b["color"])
            np.testing.assert_array_equal(a["depth"], b["depth"])
        assert named.cell.look is None
    finally:
        plain.close()
        named.close()


def test_a_randomised_episode_is_a_function_of_its_seed_and_seeds_differ():
    one, two = (
        PushGraspEnv(num_objects=4, appearance="randomized"),
        PushGraspEnv(num_objects=4, appearance="randomized"),
    )
    try:
        for a, b in zip(_steps(one, 5), _steps(two, 5), strict=True):
            np.testing.assert_array_equal(a["color"], b["color"])
            np.testing.assert_array_equal(a["depth"], b["depth"])
        looks = {one.reset(seed=s)[0]["color"][2, 2].tobytes() for s in range(4)}
        assert len(looks) == 4  # four tables, four colours
        again = one.reset(seed=0)[0]
        np.testing.assert_array_equal(
            again["color"], one.reset(seed=0)[0]["color"]
        )  # after a textured table too
    finally:
        one.close()
        two.close()


def test_the_table_and_objects_take_the_drawn_colours_and_physics():
    env = PushGraspEnv(num_objects=3, appearance="none")
    try:
        env.reset(seed=1)
        look = Look(
            table_rgb=(0.8, 0.1, 0.1),
            object_rgbs=((0.1, 0.9, 0.1),),
            mass_scale=2.0,
            object_friction=0.55,
            table_friction=0.6,
        )
        env.cell.set_look(look)
        color, depth = env.cell.observe()
        table = color[depth < 0.002]
        assert np.median(table[:, 0]) > 150 and np.median(table[:, 1]) < 60  # red, under the default light
        block = color[depth > 0.02]
        assert np.median(block[:, 1]) > 150 and np.median(block[:, 0]) < 60  # green
        client = env.cell.client
        for obj in env.cell.objects:
            info = client.getDynamicsInfo(obj.body_id, -1)
            assert info[0] == pytest.approx(2.0 * obj.spec.mass) and info[1] == pytest.approx(0.55)
        assert client.getDynamicsInfo(env.cell.table_id, -1)[1] == pytest.approx(0.6)
    finally:
        env.close()


@pytest.mark.parametrize("texture", ["speckle", "grain"])
def test_a_textured_table_shows_its_texture_and_keeps_the_scene_where_it_was(texture):
    env = PushGraspEnv(num_objects=4)
    try:
        obs, _ = env.reset(seed=2)
        env.cell.set_look(
            Look(table_rgb=(0.5, 0.35, 0.2), table_texture=texture, texture_seed=4, texture_contrast=0.3)
        )
        color, depth = env.cell.observe()
        np.testing.assert_allclose(depth, obs["depth"], atol=1e-6)  # the new table is where the old one was
        assert color[depth < 0.002].std(axis=0).mean() > 5  # not one flat colour
        obs2, *_ = env.step(np.array([1, 0, 112, 112]))  # the scene still acts on the new table
        assert np.isfinite(obs2["depth"]).all() and env.cell.check_health() is None
    finally:
        env.close()


def test_texture_images():
    for kind in ("plain", "speckle", "grain"):
        image = table_texture(kind, (0.4, 0.3, 0.2), 0.3, seed=1, size=64)
        assert image.shape == (64, 64, 3) and image.dtype == np.uint8
    np.testing.assert_array_equal(
        table_texture("grain", (0.4, 0.3, 0.2), 0.3, 1, 64),
        table_texture("grain", (0.4, 0.3, 0.2), 0.3, 1, 64),
    )
    with pytest.raises(ValueError, match="texture"):
        table_texture("marble", (0.4, 0.3, 0.2), 0.3, 1)


def test_the_heightmap_is_computed_from_the_nominal_pose_so_a_camera_off_by_5_mm_shifts_the_scene():
    env = PushGraspEnv(num_objects=1, resolution=0.002)
    try:
        obs, _ = env.reset(seed=0)
        env.cell.set_look(Look(camera_error=(0.005, 0.0, 0.0, 0.0, 0.0, 0.0)))
        _, shifted = env.cell.observe()
        rows, cols = np.nonzero(obs["depth"] > 0.01)
        rows2, cols2 = np.nonzero(shifted > 0.01)
        # the camera 5 mm along +x sees the block 5 mm further along −x (columns are x, 2 mm cells)
        assert cols2.mean() - cols.mean() == pytest.approx(-2.5, abs=0.5)
        assert rows2.mean() == pytest.approx(rows.mean(), abs=0.3)
        env.cell.set_look(Look(camera_error=(0.0, 0.0, 0.0, math.radians(1.0), 0.0, 0.0)))
        _, tilted = env.cell.observe()
        table = tilted[(obs["depth"] < 0.002) & (tilted < 0.02)]  # the table's cells, not the block's edge
        spread = table.max() - table.min()
        # a 1° tilt: ± 0.224 m · tan 1° ≈ ± 3.9 mm across the workspace; the lower half clips to 0
        assert 0.003 < spread < 0.0045
    finally:
        env.close()


def test_pose_error_matrix_is_a_rigid_motion_about_its_pivot():
    e = pose_error_matrix((0.0, 0.0, 0.0, 0.0, 0.0, math.pi / 2), (1.0, 2.0, 0.0))
    np.testing.assert_allclose(e @ np.array([1.0, 2.0, 0.0, 1.0]), [1.0, 2.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(e @ np.array([2.0, 2.0, 0.0, 1.0]), [1.0, 3.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(e[:3, :3] @ e[:3, :3].T, np.eye(3), atol=1e-12)
    shift = pose_error_matrix((0.01, 0.0, 0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(shift[:3, 3], [0.01, 0.0, 0.0])


@pytest.mark.parametrize("training", TRAINING)
def test_every_held_out_setting_leaves_the_training_ranges(training):
    train = APPEARANCES[training]

    def outside(value: tuple[float, float], r: tuple[float, float]) -> bool:
        return value[0] > r[1] or value[1] < r[0]

    held = {name: APPEARANCES[name] for name in HELD_OUT}
    assert set(held) == {"wood", "dark", "bright-specular", "noisy-depth", "camera-off"}
    assert not set(held["wood"].table_textures) & set(train.table_textures)
    assert outside(held["dark"].light_intensity, train.light_intensity)
    assert outside(held["bright-specular"].specular, train.specular)
    assert outside(held["bright-specular"].bright_hole_rate, train.bright_hole_rate)
    assert outside(held["noisy-depth"].depth_noise, train.depth_noise)
    assert outside(held["noisy-depth"].edge_hole_rate, train.edge_hole_rate)
    assert outside(held["camera-off"].camera_shift, train.camera_shift)
    assert outside(held["camera-off"].camera_turn_deg, train.camera_turn_deg)
    for name, rand in held.items():  # each draws a look, a function of the rng
        a, b = rand.draw(np.random.default_rng(7), 5), rand.draw(np.random.default_rng(7), 5)
        assert a == b, name
    camera = held["camera-off"].draw(np.random.default_rng(0), 3).camera_error
    assert np.linalg.norm(camera[:3]) == pytest.approx(0.005) and np.linalg.norm(camera[3:]) == pytest.approx(
        math.radians(1.0)
    )


def test_training_draws_cover_their_ranges():
    looks = [RANDOMIZED.draw(np.random.default_rng(s), 4) for s in range(200)]
    assert {look.table_texture for look in looks} == set(RANDOMIZED.table_textures)
    intensity = [look.light.ambient / 0.6 for look in looks]
    assert min(intensity) >= 0.7 and max(intensity) <= 1.3 and max(intensity) - min(intensity) > 0.5
    assert all(0.7 <= look.mass_scale <= 1.5 for look in looks)
    assert all(np.linalg.norm(look.camera_error[:3]) <= 0.002 + 1e-12 for look in looks)
    assert all(
        isinstance(look.depth, DepthArtifacts) and 0.6 <= look.depth.noise_scale <= 1.25 for look in looks
    )


def test_camouflage_gives_some_objects_the_tables_colour_and_draws_the_rest_as_drifted():
    camouflage, drifted = APPEARANCES["camouflage"], APPEARANCES["drifted"]
    same = total = 0
    for seed in range(100):
        look = camouflage.draw(np.random.default_rng(seed), 10)
        base = drifted.draw(np.random.default_rng(seed), 10)
        # the same draws up to the objects' colours: drifted's (and every other look's) are unchanged
        assert replace(look, object_rgbs=None) == replace(base, object_rgbs=None)
        for rgb, drawn in zip(look.object_rgbs, base.object_rgbs, strict=True):
            assert rgb in (look.table_rgb, drawn)
            same += rgb == look.table_rgb
            total += 1
    assert 0.15 < same / total < 0.25  # one object in five


def test_unknown_names_and_bad_ranges_are_refused_before_a_simulator_starts():
    with pytest.raises(ValueError, match="appearance must be one of"):
        PushGraspEnv(appearance="marble")
    with pytest.raises(ValueError, match="appearance must be one of"):
        get_appearance("sunny")
    with pytest.raises(ValueError, match="light_intensity"):
        Randomization(light_intensity=(1.0, 0.5))
    with pytest.raises(ValueError, match="table_textures"):
        Randomization(table_textures=("marble",))
    with pytest.raises(ValueError, match="same_as_table must lie in"):
        Randomization(same_as_table=1.5)
    with pytest.raises(ValueError, match="same_as_table needs random_object_colors"):
        Randomization(same_as_table=0.2, random_object_colors=False)


def test_the_randomised_env_passes_gymnasiums_checker():
    env = PushGraspEnv(num_objects=2, resolution=0.008, num_rotations=4, appearance="randomized")
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.parametrize("source", ["camera", "rig"])
def test_the_camera_paths_render_the_look_too(source):
    env = PushGraspEnv(num_objects=2, resolution=0.008, heightmap_source=source, appearance="camera-off")
    try:
        obs, _ = env.reset(seed=1)
        assert obs["depth"].shape == (56, 56) and np.isfinite(obs["depth"]).all()
        assert env.cell.look is not None and not env.cell.look.camera_is_nominal
    finally:
        env.close()


def test_a_clean_randomised_look_keeps_the_geometry():
    env = PushGraspEnv(num_objects=4)
    try:
        obs, _ = env.reset(seed=4)
        env.cell.set_look(CLEAN.draw(np.random.default_rng(3), 4))
        _, depth = env.cell.observe(np.random.default_rng(0))
        np.testing.assert_allclose(depth, obs["depth"], atol=1e-6)
    finally:
        env.close()
