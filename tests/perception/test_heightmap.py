"""Heightmap maths on synthetic depth images and point sets: pure numpy, no simulator."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from pushgrasp.geometry.workspace import VPG_WORKSPACE, Workspace
from pushgrasp.perception.camera import CameraConfig, overhead_camera, realsense_d435i
from pushgrasp.perception.heightmap import (
    depth_to_points,
    points_to_heightmap,
    rgbd_to_heightmap,
    transform_points,
    valid_depth_mask,
)

TABLE_RGB = (80, 80, 90)
BOX_RGB = (200, 30, 20)


def _ray_cast(camera: CameraConfig, boxes: list[tuple[tuple[float, ...], tuple[float, ...]]]) -> tuple:
    """Exact depth and colour of a table plane z = 0 plus axis-aligned boxes ``(lo, hi)``.

    An independent renderer for the tests: per-pixel rays through ``K⁻¹`` and the pose, slab
    intersection for the boxes, the nearest hit wins. Depth is along the optical axis.
    """
    rows, cols = np.indices(camera.shape)
    k_inv = np.linalg.inv(camera.intrinsics)
    pix = np.stack([cols, rows, np.ones_like(cols)], axis=-1).reshape(-1, 3).astype(np.float64)
    rays_cam = pix @ k_inv.T  # z component 1: parameter t along these rays is optical-axis depth
    rays = rays_cam @ camera.pose[:3, :3].T
    origin = camera.pose[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(rays[:, 2] < 0, -origin[2] / rays[:, 2], np.inf)
        rgb = np.tile(np.array(TABLE_RGB, dtype=np.uint8), (depth.size, 1))
        for lo, hi in boxes:
            t1 = (np.asarray(lo) - origin) / rays
            t2 = (np.asarray(hi) - origin) / rays
            t_near = np.nanmax(np.minimum(t1, t2), axis=1)
            t_far = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (t_far >= t_near) & (t_near > 0) & (t_near < depth)
            depth[hit] = t_near[hit]
            rgb[hit] = BOX_RGB
    depth[~np.isfinite(depth)] = 0.0
    return rgb.reshape(*camera.shape, 3), depth.reshape(camera.shape).astype(np.float32)


def _cell_centres(workspace: Workspace) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = np.indices(workspace.shape)
    return workspace.pixel_to_world(rows, cols)


@pytest.mark.parametrize("camera_factory", [overhead_camera, realsense_d435i])
@pytest.mark.parametrize("resolution", [0.002, 0.004])
def test_flat_table_gives_a_flat_full_heightmap(camera_factory, resolution: float) -> None:
    workspace = VPG_WORKSPACE.with_resolution(resolution)
    camera = camera_factory(workspace)
    rgb, depth = _ray_cast(camera, [])
    color_hm, depth_hm = rgbd_to_heightmap(rgb, depth, camera, workspace)
    assert depth_hm.shape == workspace.shape and depth_hm.dtype == np.float32
    assert color_hm.shape == (*workspace.shape, 3) and color_hm.dtype == np.uint8
    assert np.abs(depth_hm).max() < 1e-6
    # The camera sees the whole workspace densely: every cell got the table's colour.
    assert (color_hm == TABLE_RGB).all()


@pytest.mark.parametrize("camera_factory", [overhead_camera, realsense_d435i])
@pytest.mark.parametrize("resolution", [0.002, 0.004])
def test_box_height_over_its_footprint(camera_factory, resolution: float) -> None:
    workspace = VPG_WORKSPACE.with_resolution(resolution)
    camera = camera_factory(workspace)
    lo, hi = (-0.62, -0.15, 0.0), (-0.55, -0.11, 0.06)  # off-centre and not square
    rgb, depth = _ray_cast(camera, [(lo, hi)])
    color_hm, depth_hm = rgbd_to_heightmap(rgb, depth, camera, workspace)
    x, y = _cell_centres(workspace)
    margin = workspace.resolution  # cells that straddle an edge take the highest point: excluded
    inside = (x > lo[0] + margin) & (x < hi[0] - margin) & (y > lo[1] + margin) & (y < hi[1] - margin)
    outside = (x < lo[0] - margin) | (x > hi[0] + margin) | (y < lo[1] - margin) | (y > hi[1] + margin)
    assert inside.sum() > 100 if resolution == 0.002 else inside.sum() > 20
    np.testing.assert_allclose(depth_hm[inside], 0.06, atol=1e-5)
    assert (color_hm[inside] == BOX_RGB).all()
    # Outside: the table (height 0); cells hidden behind the box stay empty (also 0, colour 0).
    assert np.abs(depth_hm[outside]).max() < 1e-5
    seen = (color_hm[outside] != 0).any(axis=-1)
    assert (color_hm[outside][seen] == TABLE_RGB).all()


def test_highest_point_wins_and_brings_its_colour() -> None:
    workspace = VPG_WORKSPACE
    x, y = workspace.pixel_to_world(10, 20)
    heights = np.array([0.01, 0.07, 0.03, 0.05])
    colors = np.array([[1, 1, 1], [2, 2, 2], [3, 3, 3], [4, 4, 4]])
    rng = np.random.default_rng(0)
    for _ in range(5):  # any order of arrival
        order = rng.permutation(4)
        # Spread the points inside the one cell.
        jitter = rng.uniform(-0.45, 0.45, size=(4, 2)) * workspace.resolution
        points = np.column_stack([x + jitter[:, 0], y + jitter[:, 1], heights])[order]
        color_hm, depth_hm = points_to_heightmap(points, colors[order], workspace)
        assert depth_hm[10, 20] == pytest.approx(0.07)
        assert (color_hm[10, 20] == 2).all()
        assert np.count_nonzero(depth_hm) == 1


def test_cell_convention_matches_the_workspace() -> None:
    workspace = VPG_WORKSPACE
    rows, cols = workspace.shape
    rng = np.random.default_rng(3)
    r = rng.integers(0, rows, 200)
    c = rng.integers(0, cols, 200)
    # A point anywhere in [x_min + c·res, x_min + (c+1)·res) lands in column c, and likewise rows.
    frac = rng.uniform(0.01, 0.99, size=(200, 2))
    px = workspace.x_min + (c + frac[:, 0]) * workspace.resolution
    py = workspace.y_min + (r + frac[:, 1]) * workspace.resolution
    heights = rng.uniform(0.01, 0.2, 200)
    _, depth_hm = points_to_heightmap(np.column_stack([px, py, heights]), np.zeros((200, 3)), workspace)
    expected = np.zeros(workspace.shape)
    np.maximum.at(expected, (r, c), heights)
    np.testing.assert_allclose(depth_hm, expected, rtol=1e-6)
    assert workspace.world_to_pixel(px[0], py[0]) == (r[0], c[0])


def test_points_outside_and_above_are_dropped_and_below_is_clipped() -> None:
    workspace = VPG_WORKSPACE
    cx, cy = workspace.center
    points = np.array(
        [
            [workspace.x_min - 1e-4, cy, 0.1],  # left of the workspace
            [workspace.x_max + 1e-6, cy, 0.1],  # just past the (open) upper bound
            [cx, workspace.y_min - 1e-4, 0.1],
            [cx, workspace.y_max + 0.05, 0.1],
            [cx, cy, workspace.z_max + 0.01],  # above z_max
            [cx, cy, np.nan],
            [np.inf, cy, 0.1],
            [cx + 0.01, cy, -0.02],  # below the table: height clipped to 0, still a seen cell
        ]
    )
    colors = np.full((len(points), 3), 9)
    color_hm, depth_hm = points_to_heightmap(points, colors, workspace)
    assert depth_hm.max() == 0.0 and depth_hm.min() == 0.0
    seen = np.argwhere((color_hm != 0).any(axis=-1))
    assert seen.tolist() == [list(workspace.world_to_pixel(cx + 0.01, cy))]


def test_empty_cells_are_zero_and_no_points_is_fine() -> None:
    workspace = VPG_WORKSPACE.with_resolution(0.004)
    color_hm, depth_hm = points_to_heightmap(np.zeros((0, 3)), np.zeros((0, 3)), workspace)
    assert depth_hm.shape == (112, 112) and not depth_hm.any() and not color_hm.any()
    x, y = workspace.pixel_to_world(5, 7)
    color_hm, depth_hm = points_to_heightmap(np.array([[x, y, 0.02]]), np.array([[10, 20, 30]]), workspace)
    assert depth_hm[5, 7] == pytest.approx(0.02) and np.count_nonzero(depth_hm) == 1
    assert (color_hm[5, 7] == [10, 20, 30]).all() and np.count_nonzero(color_hm) == 3


@pytest.mark.parametrize("resolution", [0.002, 0.003, 0.004, 0.0035])
def test_heightmap_shape_follows_the_workspace(resolution: float) -> None:
    workspace = VPG_WORKSPACE.with_resolution(resolution)
    camera = overhead_camera(workspace, width=160, height=120)
    rgb, depth = _ray_cast(camera, [])
    color_hm, depth_hm = rgbd_to_heightmap(rgb, depth, camera, workspace)
    assert depth_hm.shape == workspace.shape and color_hm.shape[:2] == workspace.shape


def test_depth_to_points_inverts_projection_and_skips_invalid() -> None:
    camera = realsense_d435i(VPG_WORKSPACE, width=64, height=48)
    rng = np.random.default_rng(4)
    depth = rng.uniform(0.3, 1.2, camera.shape)
    depth[0, 0] = 0.0
    depth[1, 2] = np.nan
    depth[3, 4] = -0.5
    depth[5, 6] = np.inf
    points = depth_to_points(depth, camera.intrinsics)
    mask = valid_depth_mask(depth)
    assert mask.sum() == depth.size - 4 and points.shape == (mask.sum(), 3)
    world = transform_points(points, camera.pose)
    u, v, z = camera.project(world)
    rows, cols = np.nonzero(mask)
    np.testing.assert_allclose(u, cols, atol=1e-9)
    np.testing.assert_allclose(v, rows, atol=1e-9)
    np.testing.assert_allclose(z, depth[mask], rtol=1e-12)


def test_depth_to_points_honours_skew() -> None:
    k = np.array([[100.0, 5.0, 10.0], [0.0, 100.0, 8.0], [0.0, 0.0, 1.0]])
    depth = np.full((16, 20), 2.0)
    points = depth_to_points(depth, k)
    pix = (k @ (points / points[:, 2:3]).T).T
    rows, cols = np.indices(depth.shape).reshape(2, -1)
    np.testing.assert_allclose(pix[:, 0], cols, atol=1e-9)
    np.testing.assert_allclose(pix[:, 1], rows, atol=1e-9)


def test_transform_points_applies_rotation_then_translation() -> None:
    pose = np.eye(4)
    pose[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # 90° about z
    pose[:3, 3] = [1.0, 2.0, 3.0]
    out = transform_points(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), pose)
    np.testing.assert_allclose(out, [[1.0, 3.0, 3.0], [1.0, 2.0, 4.0]])


def test_rgbd_to_heightmap_equals_the_step_by_step_pipeline() -> None:
    workspace = VPG_WORKSPACE
    camera = realsense_d435i(workspace, width=320, height=240)
    rng = np.random.default_rng(5)
    rgb, depth = _ray_cast(camera, [((-0.6, -0.1, 0.0), (-0.5, 0.05, 0.04))])
    depth = depth + rng.normal(0, 0.003, depth.shape).astype(np.float32)  # no height ties
    rgb = rng.integers(0, 256, rgb.shape, dtype=np.uint8)
    depth[::7, ::5] = 0.0
    color_hm, depth_hm = rgbd_to_heightmap(rgb, depth, camera, workspace)
    points = transform_points(depth_to_points(depth, camera.intrinsics), camera.pose)
    ref_color, ref_depth = points_to_heightmap(points, rgb[valid_depth_mask(depth)], workspace)
    np.testing.assert_allclose(depth_hm, ref_depth, atol=1e-6)
    np.testing.assert_array_equal(color_hm, ref_color)
    # An RGBA image works the same.
    rgba = np.concatenate([rgb, np.full((*rgb.shape[:2], 1), 255, np.uint8)], axis=-1)
    np.testing.assert_array_equal(rgbd_to_heightmap(rgba, depth, camera, workspace)[0], color_hm)


def test_cached_rays_follow_the_camera() -> None:
    # Conversions alternate between two cameras; each must match the uncached step-by-step path.
    box = [((-0.6, -0.1, 0.0), (-0.5, 0.05, 0.04))]
    cameras = [
        realsense_d435i(VPG_WORKSPACE, width=160, height=120),
        overhead_camera(VPG_WORKSPACE, 160, 120),
    ]
    images = [_ray_cast(cam, box) for cam in cameras]
    for _ in range(2):
        for cam, (rgb, depth) in zip(cameras, images):
            _, depth_hm = rgbd_to_heightmap(rgb, depth, cam, VPG_WORKSPACE)
            points = transform_points(depth_to_points(depth, cam.intrinsics), cam.pose)
            _, ref = points_to_heightmap(points, rgb[valid_depth_mask(depth)], VPG_WORKSPACE)
            np.testing.assert_allclose(depth_hm, ref, atol=1e-6)


def test_perception_does_not_import_pybullet() -> None:
    code = (
        "import sys, pushgrasp.perception.heightmap, pushgrasp.perception.camera; "
        "sys.exit('pybullet' in sys.modules)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_bad_inputs_raise() -> None:
    camera = realsense_d435i(VPG_WORKSPACE, width=32, height=24)
    depth = np.ones(camera.shape)
    rgb = np.zeros((*camera.shape, 3), np.uint8)
    with pytest.raises(ValueError, match="depth"):
        depth_to_points(np.ones((4, 4, 1)), camera.intrinsics)
    with pytest.raises(ValueError, match="floating"):
        depth_to_points(np.ones((4, 4), dtype=np.int32), camera.intrinsics)
    with pytest.raises(ValueError, match="3×3"):
        depth_to_points(depth, np.eye(4))
    with pytest.raises(ValueError, match="3×3"):
        depth_to_points(depth, np.eye(3)[:2])
    with pytest.raises(ValueError, match="focal"):
        depth_to_points(depth, np.diag([0.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        transform_points(np.ones((5, 2)), np.eye(4))
    with pytest.raises(ValueError, match="4×4"):
        transform_points(np.ones((5, 3)), np.eye(3))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        points_to_heightmap(np.ones(3), np.ones(3), VPG_WORKSPACE)
    with pytest.raises(ValueError, match="colors"):
        points_to_heightmap(np.ones((5, 3)), np.ones((4, 3)), VPG_WORKSPACE)
    with pytest.raises(ValueError, match="does not match"):
        rgbd_to_heightmap(rgb, np.ones((24, 31)), camera, VPG_WORKSPACE)
    with pytest.raises(ValueError, match="rgb"):
        rgbd_to_heightmap(rgb[..., :2], depth, camera, VPG_WORKSPACE)
    with pytest.raises(ValueError, match="rgb"):
        rgbd_to_heightmap(rgb[:, :-1], depth, camera, VPG_WORKSPACE)
