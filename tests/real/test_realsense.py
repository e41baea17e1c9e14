"""The RealSense wrapper against a fake ``pyrealsense2``: the device's intrinsics and depth unit, aligned
frames in metres, presets by name, bounded retries of late frames, and a heightmap from a real-shaped frame."""

import importlib

import numpy as np
import pytest

from pushgrasp.geometry.workspace import Workspace
from pushgrasp.perception.heightmap import rgbd_to_heightmap
from pushgrasp.real.camera import CameraError, RealSenseCamera, camera_config, import_realsense
from pushgrasp.real.fakes.realsense import D435_INTRINSICS, FakeRealSense

H, W = 480, 640
TABLE = 0.6  # the camera 0.6 m straight above the table
BOX = 0.05  # a 5 cm box in the image's centre


def _scene():
    depth = np.full((H, W), TABLE, np.float32)
    depth[200:280, 280:360] = TABLE - BOX
    depth[:5] = 0.0  # no return along the top rows
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[200:280, 280:360] = (200, 30, 30)
    return rgb, depth


def _looking_down(x=-0.5, y=0.0):
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])  # optical axis straight down
    pose[:3, 3] = (x, y, TABLE)
    return pose


def test_frames_come_in_metres_with_the_devices_intrinsics_and_depth_unit():
    for scale in (0.001, 0.0001):  # a D435's millimetres and a D405's tenths
        with RealSenseCamera(rs=FakeRealSense(_scene, depth_scale=scale)) as camera:
            np.testing.assert_array_equal(camera.intrinsics, D435_INTRINSICS)
            assert camera.depth_scale == scale and camera.serial == "FAKE-D435"
            rgb, depth = camera.capture()
            assert rgb.dtype == np.uint8 and rgb.shape == (H, W, 3) and depth.dtype == np.float32
            assert depth[240, 320] == pytest.approx(TABLE - BOX, abs=scale) and depth[0, 0] == 0.0


def test_the_same_heightmap_code_runs_on_a_real_shaped_frame():
    with RealSenseCamera(rs=FakeRealSense(_scene)) as camera:
        rgb, depth = camera.capture()
        config = camera.config(_looking_down())
    np.testing.assert_allclose(config.pose, _looking_down(), atol=1e-12)
    workspace = Workspace(resolution=0.004)
    color_map, height_map = rgbd_to_heightmap(rgb, depth, config, workspace)
    assert height_map.max() == pytest.approx(BOX, abs=0.002)
    assert np.median(height_map) == pytest.approx(0.0, abs=0.002)
    assert tuple(color_map[np.unravel_index(height_map.argmax(), height_map.shape)]) == (200, 30, 30)


def test_camera_config_is_the_pose_it_was_given():
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    pose = np.eye(4)
    pose[:3, :3] = q * np.sign(np.linalg.det(q))
    pose[:3, 3] = (0.1, -0.2, 0.7)
    np.testing.assert_allclose(camera_config(D435_INTRINSICS, W, H, pose).pose, pose, atol=1e-9)


def test_presets_are_set_by_the_devices_names():
    fake = FakeRealSense(_scene)
    RealSenseCamera(rs=fake, visual_preset="high_accuracy")
    assert fake.preset == "High Accuracy"
    with pytest.raises(CameraError, match=r"'sharp' is not one of this camera's: \['custom', 'default'"):
        RealSenseCamera(rs=fake, visual_preset="sharp")


def test_late_frames_are_waited_for_a_bounded_number_of_times():
    fake = FakeRealSense(_scene, drop_frames=3)
    camera = RealSenseCamera(rs=fake, retries=3, timeout_ms=10)
    assert camera.capture()[1].shape == (H, W)  # three late frames, the fourth wait gets one
    fake.drop_frames = 4
    with pytest.raises(CameraError, match=r"no frame .* in 4 waits of 10 ms .* USB 3 port"):
        camera.capture()


def test_a_camera_that_will_not_start_says_what_to_check():
    with pytest.raises(CameraError, match=r"cannot start the RealSense \(any serial\) at 1280×720"):
        RealSenseCamera(rs=FakeRealSense(_scene), width=1280, height=720)
    with pytest.raises(CameraError, match=r"serial 123\).*rs-enumerate-devices"):
        RealSenseCamera(rs=FakeRealSense(_scene), serial="123")


def test_a_missing_pyrealsense2_or_libusb_names_the_fix(monkeypatch):
    def missing(name, *args):
        raise ImportError(message)

    monkeypatch.setattr(importlib, "import_module", missing)
    message = "No module named 'pyrealsense2'"
    with pytest.raises(CameraError, match=r"pip install -e '\.\[real\]'"):
        import_realsense()
    message = "libusb-1.0.so.0: cannot open shared object file"
    with pytest.raises(CameraError, match=r"apt install libusb-1\.0-0"):
        import_realsense()
