"""PyBullet rendering: the orthographic heightmap and the RGB-D camera path against known scenes."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np
import pytest
from pybullet_utils.bullet_client import BulletClient
from scipy import ndimage

from pushgrasp.geometry.workspace import VPG_WORKSPACE, Workspace
from pushgrasp.perception.camera import CameraConfig, overhead_camera, realsense_d435i
from pushgrasp.perception.heightmap import rgbd_to_heightmap
from pushgrasp.sim.camera_render import heightmap_from_camera, render_orthographic_heightmap, render_rgbd
from pushgrasp.sim.client import create_client
from pushgrasp.sim.table import create_table

RESOLUTIONS = [0.002, 0.004]  # 224² and 112²


@dataclass(frozen=True)
class Box:
    center: tuple[float, float]
    half: tuple[float, float]
    height: float
    rgba: tuple[float, float, float, float]
    yaw: float = 0.0

    def contains(self, x: np.ndarray, y: np.ndarray, margin: float) -> np.ndarray:
        """Whether (x, y) is inside the footprint shrunk by ``margin`` (negative: grown)."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        dx, dy = x - self.center[0], y - self.center[1]
        local_x, local_y = c * dx + s * dy, -s * dx + c * dy
        return (np.abs(local_x) < self.half[0] - margin) & (np.abs(local_y) < self.half[1] - margin)


@dataclass(frozen=True)
class Cylinder:
    center: tuple[float, float]
    radius: float
    height: float
    rgba: tuple[float, float, float, float]

    def contains(self, x: np.ndarray, y: np.ndarray, margin: float) -> np.ndarray:
        # PyBullet draws a cylinder as a prism whose outline strays up to ≈ 3 % from the radius
        # (measured: 25.8 mm at 25 mm): allow 4 %.
        return (
            np.hypot(x - self.center[0], y - self.center[1])
            < self.radius * (1 - 0.04 * np.sign(margin)) - margin
        )


# Asymmetric: different heights in three quadrants and none in the fourth, a non-square box, a
# rotated box, so a flip of either axis or a transpose moves some height onto the wrong cells.
MIXED_SCENE = (
    Box(center=(-0.62, -0.12), half=(0.02, 0.03), height=0.05, rgba=(0.9, 0.1, 0.1, 1)),
    Box(center=(-0.38, -0.10), half=(0.015, 0.025), height=0.08, rgba=(0.1, 0.9, 0.1, 1), yaw=0.5),
    Box(center=(-0.40, 0.13), half=(0.04, 0.02), height=0.02, rgba=(0.1, 0.1, 0.9, 1)),
    Cylinder(center=(-0.60, 0.11), radius=0.025, height=0.06, rgba=(0.9, 0.9, 0.1, 1)),
)


def _grid_box(r0: int, r1: int, c0: int, c1: int, height: float, rgba: tuple) -> Box:
    """An axis-aligned box over 4 mm cells [r0, r1) × [c0, c1), a quarter millimetre inside them."""
    ws, cell, inset = VPG_WORKSPACE, 0.004, 0.00025
    x0, x1 = ws.x_min + c0 * cell + inset, ws.x_min + c1 * cell - inset
    y0, y1 = ws.y_min + r0 * cell + inset, ws.y_min + r1 * cell - inset
    return Box(
        center=((x0 + x1) / 2, (y0 + y1) / 2), half=((x1 - x0) / 2, (y1 - y0) / 2), height=height, rgba=rgba
    )


# Edges on the cell grid (of 4 mm, hence also of 2 mm): every cell is wholly in or out of a box.
GRID_SCENE = (
    _grid_box(20, 32, 15, 25, 0.05, (0.9, 0.1, 0.1, 1)),
    _grid_box(70, 80, 20, 40, 0.03, (0.1, 0.9, 0.1, 1)),
    _grid_box(30, 45, 75, 85, 0.08, (0.1, 0.1, 0.9, 1)),
)


def _build(shapes: tuple, table: bool = True) -> BulletClient:
    client = create_client()
    if table:
        create_table(client, VPG_WORKSPACE)
    for shape in shapes:
        if isinstance(shape, Box):
            visual = client.createVisualShape(
                client.GEOM_BOX, halfExtents=[*shape.half, shape.height / 2], rgbaColor=shape.rgba
            )
        else:
            visual = client.createVisualShape(
                client.GEOM_CYLINDER, radius=shape.radius, length=shape.height, rgbaColor=shape.rgba
            )
        client.createMultiBody(
            baseMass=0.0,
            baseVisualShapeIndex=visual,
            basePosition=[*shape.center, VPG_WORKSPACE.z_min + shape.height / 2],
            baseOrientation=client.getQuaternionFromEuler([0, 0, getattr(shape, "yaw", 0.0)]),
        )
    return client


@pytest.fixture(scope="module")
def mixed() -> Iterator[BulletClient]:
    client = _build(MIXED_SCENE)
    yield client
    client.disconnect()


@pytest.fixture(scope="module")
def grid() -> Iterator[BulletClient]:
    client = _build(GRID_SCENE)
    yield client
    client.disconnect()


def _centres(workspace: Workspace) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = np.indices(workspace.shape)
    return workspace.pixel_to_world(rows, cols)


@pytest.mark.parametrize("resolution", RESOLUTIONS)
def test_orthographic_heightmap_puts_each_object_on_its_footprint(
    mixed: BulletClient, resolution: float
) -> None:
    workspace = VPG_WORKSPACE.with_resolution(resolution)
    color_hm, depth_hm = render_orthographic_heightmap(mixed, workspace)
    assert depth_hm.shape == workspace.shape and depth_hm.dtype == np.float32
    assert color_hm.shape == (*workspace.shape, 3) and color_hm.dtype == np.uint8
    x, y = _centres(workspace)
    # Cell centres 0.5 mm inside a footprint see the object's top; 0.5 mm outside all, the table.
    anywhere = np.zeros(workspace.shape, dtype=bool)
    for shape in MIXED_SCENE:
        inside = shape.contains(x, y, margin=0.0005)
        assert inside.sum() >= (40 if resolution == 0.002 else 10)
        np.testing.assert_allclose(depth_hm[inside], shape.height, atol=0.0015)
        # Colour: the object's dominant channel(s) stay dominant under TinyRenderer's shading.
        mean_rgb = color_hm[inside].mean(axis=0)
        bright = np.asarray(shape.rgba[:3]) > 0.5
        assert mean_rgb[bright].min() > 2 * mean_rgb[~bright].max()
        anywhere |= shape.contains(x, y, margin=-0.0005)
    assert np.abs(depth_hm[~anywhere]).max() < 0.001
    table = color_hm[~anywhere].reshape(-1, 3).astype(int)
    assert (np.abs(table - table[0]) <= 1).all()  # the grey table everywhere else


@pytest.mark.parametrize("resolution", RESOLUTIONS)
def test_orthographic_samples_cell_centres(grid: BulletClient, resolution: float) -> None:
    # Box edges lie 0.25 mm inside cell boundaries: sampling at a cell corner instead of its centre,
    # or a one-cell shift, would grow or shrink every box by a cell.
    workspace = VPG_WORKSPACE.with_resolution(resolution)
    _, depth_hm = render_orthographic_heightmap(grid, workspace)
    x, y = _centres(workspace)
    expected = np.zeros(workspace.shape)
    for box in GRID_SCENE:
        expected[box.contains(x, y, margin=0.0)] = box.height
    np.testing.assert_allclose(depth_hm, expected, atol=0.0005)


def test_orthographic_empty_view_is_zero_height_and_colour() -> None:
    client = _build(MIXED_SCENE[:1], table=False)
    try:
        color_hm, depth_hm = render_orthographic_heightmap(client, VPG_WORKSPACE)
    finally:
        client.disconnect()
    x, y = _centres(VPG_WORKSPACE)
    off = ~MIXED_SCENE[0].contains(x, y, margin=-0.0005)
    assert not depth_hm[off].any() and not color_hm[off].any()
    assert depth_hm[MIXED_SCENE[0].contains(x, y, margin=0.0005)].min() > 0.049


def test_orthographic_rejects_a_camera_inside_the_workspace(grid: BulletClient) -> None:
    with pytest.raises(ValueError, match="height_above"):
        render_orthographic_heightmap(grid, VPG_WORKSPACE, height_above=0.3)


def _compare(client: BulletClient, camera: CameraConfig, workspace: Workspace) -> tuple:
    _, ortho = render_orthographic_heightmap(client, workspace)
    color_hm, seen = heightmap_from_camera(client, camera, workspace)
    assert seen.shape == workspace.shape and color_hm.shape == (*workspace.shape, 3)
    occupied = (ortho > 0.005) | (seen > 0.005)
    return ortho, seen, occupied


@pytest.mark.parametrize("camera_factory", [realsense_d435i, overhead_camera])
@pytest.mark.parametrize("resolution", RESOLUTIONS)
def test_rgbd_path_matches_orthographic_path(grid: BulletClient, camera_factory, resolution: float) -> None:
    """The plain comparison: every occupied cell counts, nothing is filtered."""
    workspace = VPG_WORKSPACE.with_resolution(resolution)
    ortho, seen, occupied = _compare(grid, camera_factory(workspace), workspace)
    assert occupied.sum() > (1500 if resolution == 0.002 else 400)
    diff = np.abs(ortho - seen)[occupied]
    assert diff.mean() < 0.001
    assert diff.max() < 0.002


@pytest.mark.parametrize("resolution", RESOLUTIONS)
def test_rgbd_path_matches_orthographic_path_on_a_mixed_scene(mixed: BulletClient, resolution: float) -> None:
    """Rotated box and cylinder: edges cut through cells, and there the two paths sample differently.

    The orthographic map samples each cell's centre; the point cloud keeps the highest point
    anywhere in the cell, so it grows objects by up to a cell (plain mean ≈ 3 mm at 2 mm cells,
    all of it on the boundary ring). The comparison erodes the occupied mask by one cell, and
    checks that what the erosion removed is only that ring.
    """
    workspace = VPG_WORKSPACE.with_resolution(resolution)
    ortho, seen, occupied = _compare(mixed, realsense_d435i(workspace), workspace)
    interior = ndimage.binary_erosion(occupied, iterations=1)
    assert interior.sum() > 0.5 * occupied.sum()
    assert np.abs(ortho - seen)[interior].mean() < 0.001
    # Large disagreements happen only next to an object's outline.
    ring = ndimage.binary_dilation(occupied, iterations=1) & ~interior
    assert not ((np.abs(ortho - seen) > 0.002) & ~ring).any()


def test_rgbd_depth_is_along_the_optical_axis(grid: BulletClient) -> None:
    camera = overhead_camera(VPG_WORKSPACE, width=320, height=240)
    rgb, depth = render_rgbd(grid, camera)
    assert rgb.shape == (240, 320, 3) and rgb.dtype == np.uint8
    assert depth.shape == (240, 320) and depth.dtype == np.float32
    # The workspace centre is bare table, 0.7 m straight below: the whole image band through the
    # principal point sees the table at 0.7 m along the axis (not along each ray).
    assert depth[120, 150:170] == pytest.approx(0.7, abs=1e-5)
    # Pixel alignment (a half-pixel error is ≈ 0.6 mm on the table) is pinned by the plain
    # comparison with the orthographic map on grid-aligned boxes above.


def test_rgbd_without_a_surface_is_zero_depth(grid: BulletClient) -> None:
    camera = replace(overhead_camera(VPG_WORKSPACE, width=64, height=48), target=(-0.5, 0.0, 2.0))
    _, depth = render_rgbd(grid, camera)
    assert not depth.any()


def test_depth_noise_only_with_an_rng(grid: BulletClient) -> None:
    clean_camera = realsense_d435i(VPG_WORKSPACE, width=320, height=240)
    noisy_camera = replace(clean_camera, depth_noise_std=0.002)
    rgb_clean, clean = render_rgbd(grid, clean_camera)
    rgb_a, a = render_rgbd(grid, noisy_camera)
    _, b = render_rgbd(grid, noisy_camera)
    np.testing.assert_array_equal(a, clean)
    np.testing.assert_array_equal(b, clean)
    rgb_n, noisy = render_rgbd(grid, noisy_camera, rng=np.random.default_rng(7))
    _, again = render_rgbd(grid, noisy_camera, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(noisy, again)
    np.testing.assert_array_equal(rgb_n, rgb_clean)
    np.testing.assert_array_equal(rgb_a, rgb_clean)
    valid = clean > 0
    assert valid.mean() > 0.8  # the table fills most of the view; beyond its far edge, no return
    assert not noisy[~valid].any()  # and no return stays no return
    assert (noisy - clean)[valid].std() == pytest.approx(0.002, rel=0.05)
    # A noise-free camera ignores the rng.
    _, with_rng = render_rgbd(grid, clean_camera, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(with_rng, clean)
    # And through to the heightmap.
    _, hm_clean = heightmap_from_camera(grid, noisy_camera, VPG_WORKSPACE)
    _, hm_noisy = heightmap_from_camera(grid, noisy_camera, VPG_WORKSPACE, rng=np.random.default_rng(8))
    assert not np.array_equal(hm_clean, hm_noisy)
    assert np.abs(hm_noisy - hm_clean).mean() < 0.01


def test_heightmap_from_camera_is_render_then_convert(grid: BulletClient) -> None:
    camera = realsense_d435i(VPG_WORKSPACE, width=160, height=120)
    rgb, depth = render_rgbd(grid, camera)
    expected = rgbd_to_heightmap(rgb, depth, camera, VPG_WORKSPACE)
    got = heightmap_from_camera(grid, camera, VPG_WORKSPACE)
    np.testing.assert_array_equal(got[0], expected[0])
    np.testing.assert_array_equal(got[1], expected[1])
