"""CameraConfig, the D435i-like factories and depth noise: pure numpy, no simulator."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pushgrasp.geometry.workspace import VPG_WORKSPACE, Workspace
from pushgrasp.perception.camera import CameraConfig, add_depth_noise, overhead_camera, realsense_d435i


def _camera(**overrides: object) -> CameraConfig:
    fields = dict(
        width=64,
        height=48,
        fx=60.0,
        fy=62.0,
        cx=31.5,
        cy=23.5,
        position=(0.0, 0.0, 1.0),
        target=(0.1, 0.0, 0.0),
        up=(1.0, 0.0, 0.0),
    )
    fields.update(overrides)
    return CameraConfig(**fields)  # type: ignore[arg-type]


def test_intrinsics_matrix() -> None:
    k = _camera().intrinsics
    np.testing.assert_array_equal(k, [[60.0, 0.0, 31.5], [0.0, 62.0, 23.5], [0.0, 0.0, 1.0]])


def test_pose_is_a_right_handed_opencv_frame_looking_at_the_target() -> None:
    cam = _camera()
    pose = cam.pose
    rot = pose[:3, :3]
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    np.testing.assert_allclose(pose[:3, 3], cam.position)
    np.testing.assert_array_equal(pose[3], [0, 0, 0, 1])
    forward = np.subtract(cam.target, cam.position)
    np.testing.assert_allclose(rot[:, 2], forward / np.linalg.norm(forward))
    # The target projects onto the principal point, in front of the camera.
    u, v, z = cam.project(np.array([cam.target]))
    assert (u[0], v[0]) == pytest.approx((cam.cx, cam.cy))
    assert z[0] == pytest.approx(np.linalg.norm(forward))


def test_up_is_the_top_of_the_image_and_the_right_is_plus_x_of_the_image() -> None:
    # Looking straight down with +x world up in the image: +x world → smaller row (top),
    # and the right of the image is forward × up = (−z) × (+x) = −y world.
    cam = _camera(target=(0.0, 0.0, 0.0))
    base = np.array(cam.target)
    u, v, _ = cam.project(np.array([base, base + np.array([0.05, 0, 0]), base + np.array([0, -0.05, 0])]))
    assert v[1] < v[0] and u[1] == pytest.approx(u[0])
    assert u[2] > u[0] and v[2] == pytest.approx(v[0])


def test_project_matches_the_pinhole_formula() -> None:
    cam = _camera()
    rng = np.random.default_rng(0)
    points = rng.uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 0.3], size=(50, 3))
    u, v, z = cam.project(points)
    cam_points = (points - cam.pose[:3, 3]) @ cam.pose[:3, :3]
    np.testing.assert_allclose(z, cam_points[:, 2])
    np.testing.assert_allclose(u, cam.fx * cam_points[:, 0] / cam_points[:, 2] + cam.cx)
    np.testing.assert_allclose(v, cam.fy * cam_points[:, 1] / cam_points[:, 2] + cam.cy)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("width", 0, "width"),
        ("height", 2.5, "height"),
        ("fx", -1.0, "fx"),
        ("fy", float("nan"), "fy"),
        ("cx", float("inf"), "cx"),
        ("z_near", 0.0, "z_near"),
        ("z_far", 0.05, "z_near"),
        ("depth_noise_std", -0.001, "depth_noise_std"),
        ("position", (0.0, 0.0), "position"),
        ("target", (0.0, 0.0, 1.0), "target must differ"),
        ("up", (0.0, 0.0, 0.0), "up"),
        ("up", (0.1, 0.0, -1.0), "parallel"),
    ],
)
def test_bad_config_raises(field: str, value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _camera(**{field: value})


def test_config_is_frozen_and_hashable() -> None:
    cam = _camera(position=[0, 0, 1])
    assert cam.position == (0.0, 0.0, 1.0)
    assert hash(cam) == hash(_camera())
    with pytest.raises(dataclasses.FrozenInstanceError):
        cam.fx = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("workspace", [VPG_WORKSPACE, VPG_WORKSPACE.with_resolution(0.004)])
def test_realsense_defaults_see_the_whole_workspace_with_margin(workspace: Workspace) -> None:
    cam = realsense_d435i(workspace)
    assert (cam.width, cam.height) == (640, 480)
    assert cam.fx == cam.fy == pytest.approx(615.0)
    assert (cam.cx, cam.cy) == (319.5, 239.5)
    assert cam.z_near == pytest.approx(0.1) and cam.z_far == pytest.approx(10.0)
    assert cam.depth_noise_std == 0.0
    assert cam.position[2] == pytest.approx(workspace.z_min + 0.7)
    # Every corner of the workspace, on the table and 0.1 m above it (taller than any object), is in
    # view at least 8 px from the image border.
    corners = np.array(
        [
            [x, y, z]
            for x in (workspace.x_min, workspace.x_max)
            for y in (workspace.y_min, workspace.y_max)
            for z in (workspace.z_min, workspace.z_min + 0.1)
        ]
    )
    assert cam.sees(corners, margin_px=8).all()
    # And it sees no further than needed: the image is not mostly outside the workspace.
    assert not cam.sees(corners * [1, 3, 1], margin_px=0).any()


def test_realsense_scales_focal_length_with_width_and_takes_noise() -> None:
    small = realsense_d435i(VPG_WORKSPACE, width=320, height=240, depth_noise_std=0.001)
    assert small.fx == pytest.approx(307.5) and small.cx == 159.5
    assert small.depth_noise_std == 0.001


def test_overhead_camera_looks_straight_down() -> None:
    cam = overhead_camera(VPG_WORKSPACE)
    np.testing.assert_allclose(cam.pose[:3, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(cam.position[:2], VPG_WORKSPACE.center)


def test_add_depth_noise_only_on_valid_pixels() -> None:
    depth = np.full((100, 100), 0.7, dtype=np.float32)
    depth[:10] = 0.0
    depth[10, :5] = np.nan
    noisy = add_depth_noise(depth, 0.002, np.random.default_rng(1))
    assert noisy.dtype == np.float32 and noisy is not depth
    assert (noisy[:10] == 0).all() and np.isnan(noisy[10, :5]).all()
    valid = noisy[11:] - 0.7
    assert valid.std() == pytest.approx(0.002, rel=0.05)
    assert abs(valid.mean()) < 2e-4
    np.testing.assert_array_equal(depth[11:], np.float32(0.7))  # input untouched
    again = add_depth_noise(depth, 0.002, np.random.default_rng(1))
    np.testing.assert_array_equal(noisy, again)


def test_add_depth_noise_zero_std_is_a_copy_and_negative_raises() -> None:
    depth = np.full((4, 4), 0.5)
    out = add_depth_noise(depth, 0.0, np.random.default_rng(0))
    np.testing.assert_array_equal(out, depth)
    assert out is not depth
    with pytest.raises(ValueError, match="std"):
        add_depth_noise(depth, -1.0, np.random.default_rng(0))


def test_add_depth_noise_never_turns_a_return_into_no_return() -> None:
    depth = np.full((50, 50), 0.001, dtype=np.float32)
    noisy = add_depth_noise(depth, 0.01, np.random.default_rng(2))
    assert (noisy > 0).all()
