"""RGB-D images to orthographic heightmaps, as in VPG and Ravens. Pure numpy; no simulator.

A depth image is back-projected through the pinhole intrinsics into camera-frame points, moved into
the world by the camera pose, and binned into the workspace grid, keeping the highest point of each
cell. Pixel convention is the Workspace's: ``[row, col]`` covers
``x ∈ [x_min + col·res, x_min + (col+1)·res)`` and ``y ∈ [y_min + row·res, y_min + (row+1)·res)``.
Heights are metres above ``workspace.z_min``; cells that no point falls in are height 0, colour 0.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from pushgrasp.geometry.workspace import Workspace
from pushgrasp.perception.camera import CameraConfig


def _check_depth(depth: np.ndarray) -> np.ndarray:
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth must be an (H, W) image, got shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth must be floating point metres, got dtype {depth.dtype}")
    return depth


def _check_intrinsics(intrinsics: np.ndarray) -> np.ndarray:
    intrinsics = np.asarray(intrinsics, dtype=np.float64)
    if intrinsics.shape != (3, 3):
        raise ValueError(f"intrinsics must be a 3×3 matrix, got shape {intrinsics.shape}")
    if not (intrinsics[0, 0] > 0 and intrinsics[1, 1] > 0):
        raise ValueError(
            f"intrinsics need focal lengths > 0, got fx={intrinsics[0, 0]}, fy={intrinsics[1, 1]}"
        )
    return intrinsics


def valid_depth_mask(depth: np.ndarray) -> np.ndarray:
    """Pixels with a depth return: finite and > 0 (boolean ``(H, W)``)."""
    depth = _check_depth(depth)
    return np.isfinite(depth) & (depth > 0)


def depth_to_points(depth: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    """Camera-frame points ``(N, 3)`` (float64) of the valid pixels of ``depth``, in row-major order.

    Invalid pixels (0, negative or non-finite depth) are skipped; the points line up with
    ``image[valid_depth_mask(depth)]``. Depth is along the optical axis (OpenCV camera frame).
    """
    depth = _check_depth(depth)
    intrinsics = _check_intrinsics(intrinsics)
    rows, cols = np.nonzero(valid_depth_mask(depth))
    z = depth[rows, cols].astype(np.float64)
    # Full K inverse (not just fx, fy, cx, cy) so a skew term is honoured too.
    fx, skew, cx = intrinsics[0]
    fy, cy = intrinsics[1, 1], intrinsics[1, 2]
    y = (rows - cy) / fy
    x = (cols - cx - skew * y) / fx
    return np.stack([x * z, y * z, z], axis=1)


def transform_points(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Points ``(N, 3)`` moved by the 4×4 rigid transform ``pose`` (e.g. camera-to-world)."""
    points = np.asarray(points, dtype=np.float64)
    pose = np.asarray(pose, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    if pose.shape != (4, 4):
        raise ValueError(f"pose must be a 4×4 matrix, got shape {pose.shape}")
    return points @ pose[:3, :3].T + pose[:3, 3]


def _bin_highest(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, valid: np.ndarray | None, workspace: Workspace
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Highest height per cell of points ``(x, y, z)`` (1-D, same length).

    Returns the flat float32 height map, and for each non-empty cell the index of one point that
    reaches its height and that cell's flat index (so the caller can fetch colours for the winners
    only, not for every point).
    """
    rows_n, cols_n = workspace.shape
    with np.errstate(invalid="ignore"):
        # Divide (not multiply by 1/res) so cells agree with Workspace.world_to_pixel to the bit.
        col = np.floor((x - workspace.x_min) / workspace.resolution)
        row = np.floor((y - workspace.y_min) / workspace.resolution)
        # Comparisons with NaN are False, so non-finite points drop out here.
        keep = (col >= 0) & (col < cols_n) & (row >= 0) & (row < rows_n) & (z <= workspace.z_max)
    if valid is not None:
        keep &= valid
    index = np.flatnonzero(keep)
    cell = row[index].astype(np.int64) * cols_n + col[index].astype(np.int64)
    height = np.maximum(z[index] - workspace.z_min, 0.0)
    # Per-cell maximum with an unbuffered ufunc (≈ 1 ms for 300k points, 50× faster than sorting),
    # then each cell takes a point that reaches that maximum; points tied at the maximum are
    # equally valid, so which of them lands last in the fancy assignment does not matter.
    best = np.zeros(rows_n * cols_n, dtype=height.dtype)
    np.maximum.at(best, cell, height)
    winners = np.flatnonzero(height == best[cell])
    return best.astype(np.float32), index[winners], cell[winners]


def points_to_heightmap(
    points_world: np.ndarray, colors: np.ndarray, workspace: Workspace
) -> tuple[np.ndarray, np.ndarray]:
    """Bin world points into the workspace grid, keeping the highest point per cell.

    ``colors`` is ``(N, 3)``, one RGB triple (0–255) per point. Returns ``(color_hm, depth_hm)``:
    uint8 ``(H, W, 3)`` and float32 ``(H, W)`` heights above ``workspace.z_min`` (clipped to >= 0),
    with ``(H, W) = workspace.shape``. Points outside the x/y bounds, above ``z_max`` or
    non-finite are dropped; empty cells are height 0 and colour 0.
    """
    points_world = np.asarray(points_world, dtype=np.float64)
    colors = np.asarray(colors)
    if points_world.ndim != 2 or points_world.shape[1] != 3:
        raise ValueError(f"points_world must have shape (N, 3), got {points_world.shape}")
    if colors.shape != (points_world.shape[0], 3):
        raise ValueError(
            f"colors must have shape ({points_world.shape[0]}, 3) to match the points, got {colors.shape}"
        )
    x, y, z = points_world.T
    best, winner, cell = _bin_highest(x, y, z, None, workspace)
    return _assemble(best, cell, np.clip(colors[winner], 0, 255).astype(np.uint8), workspace)


def _assemble(
    best: np.ndarray, cell: np.ndarray, winner_colors: np.ndarray, workspace: Workspace
) -> tuple[np.ndarray, np.ndarray]:
    rows_n, cols_n = workspace.shape
    color_hm = np.zeros((rows_n * cols_n, 3), dtype=np.uint8)
    color_hm[cell] = winner_colors
    return color_hm.reshape(rows_n, cols_n, 3), best.reshape(rows_n, cols_n)


def rgbd_to_heightmap(
    rgb: np.ndarray, depth: np.ndarray, camera: CameraConfig, workspace: Workspace
) -> tuple[np.ndarray, np.ndarray]:
    """Colour and height maps of the workspace from one RGB-D image taken by ``camera``.

    ``rgb`` is uint8 ``(H, W, 3)`` (an alpha channel is dropped), ``depth`` metres along the optical
    axis ``(H, W)`` with 0 for no return, both of the camera's image size. Same result as
    ``points_to_heightmap(transform_points(depth_to_points(...), camera.pose), ...)``, but it works
    on whole images and fetches colours only for the cells' winning points (≈ 3× faster).
    """
    rgb = np.asarray(rgb)
    depth = _check_depth(depth)
    if depth.shape != camera.shape:
        raise ValueError(f"depth shape {depth.shape} does not match the camera's image {camera.shape}")
    if rgb.ndim != 3 or rgb.shape[:2] != camera.shape or rgb.shape[2] not in (3, 4):
        raise ValueError(f"rgb must have shape {(*camera.shape, 3)}, got {rgb.shape}")
    rays = _world_rays(camera)  # (3, H·W): world-frame direction per unit depth, per pixel
    pose = camera.pose
    d = depth.reshape(-1).astype(np.float64)
    valid = np.isfinite(d) & (d > 0)
    x = pose[0, 3] + d * rays[0]
    y = pose[1, 3] + d * rays[1]
    z = pose[2, 3] + d * rays[2]
    best, winner, cell = _bin_highest(x, y, z, valid, workspace)
    winner_colors = rgb.reshape(-1, rgb.shape[2])[winner, :3]
    return _assemble(best, cell, winner_colors, workspace)


@functools.lru_cache(maxsize=4)  # ≈ 7 MB per 640×480 camera
def _world_rays(camera: CameraConfig) -> np.ndarray:
    """Per-pixel ray ``R · K⁻¹ · (u, v, 1)`` in the world frame, ``(3, H·W)``, read-only.

    Cached because a camera is fixed for a whole run and this is a third of the conversion's work.
    """
    rows, cols = np.indices(camera.shape).reshape(2, -1)
    k = camera.intrinsics
    cam_y = (rows - k[1, 2]) / k[1, 1]
    cam_x = (cols - k[0, 2] - k[0, 1] * cam_y) / k[0, 0]
    rays = camera.pose[:3, :3] @ np.stack([cam_x, cam_y, np.ones_like(cam_x)])
    rays.flags.writeable = False
    return rays


def fuse_heightmaps(views: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Fuse heightmaps of one workspace seen from several cameras: max height, mean colour.

    A cell counts as seen by a view when that view put a point in it (non-zero colour or height);
    its colour is the mean over the views that saw it, and 0 where none did. The height is the
    maximum over all views, so what one camera saw of an object's side is kept.
    """
    if not views:
        raise ValueError("fuse_heightmaps needs at least one (color, depth) view")
    shape = views[0][1].shape
    for color, depth in views:
        if depth.shape != shape or color.shape != (*shape, 3):
            raise ValueError(
                f"every view must be (H×W×3 colour, H×W depth) of one shape {shape}, got {color.shape} and {depth.shape}"
            )
    colors = np.stack([np.asarray(c, np.float32) for c, _ in views])
    depths = np.stack([np.asarray(d, np.float32) for _, d in views])
    seen = (colors.max(axis=-1) > 0) | (depths > 0)
    count = seen.sum(axis=0)
    color_sum = (colors * seen[..., None]).sum(axis=0)
    fused_color = np.where(count[..., None] > 0, color_sum / np.maximum(count, 1)[..., None], 0.0)
    return np.round(fused_color).astype(np.uint8), depths.max(axis=0)
