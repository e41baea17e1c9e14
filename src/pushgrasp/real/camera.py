"""A RealSense D4xx through ``pyrealsense2``, giving what the simulator's camera gives: an RGB image, depth in
metres along the optical axis (0 = no return), and a :class:`~pushgrasp.perception.camera.CameraConfig`
(intrinsics and pose), so the same heightmap code (``rgbd_to_heightmap``) runs on both.

Depth is aligned to the colour stream (``rs.align``); the intrinsics are the colour stream's and the depth
unit the depth sensor's (``get_depth_scale``: 1 mm on a D415/D435, 0.1 mm on a D405), both read from the
device, never assumed. A frame that does not arrive within ``timeout_ms`` is waited for again, ``retries``
times, then :class:`CameraError` says what usually causes it (a USB 2 port or cable).
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

import numpy as np

from pushgrasp.perception.camera import CameraConfig

__all__ = ["CameraError", "RealSenseCamera", "camera_config", "import_realsense"]

REAL_EXTRA = "pip install -e '.[real]'"


class CameraError(RuntimeError):
    """The camera is missing, misconfigured, or stopped delivering frames."""


def import_realsense() -> ModuleType:
    """``pyrealsense2``; a :class:`CameraError` naming the install command or the missing system library."""
    try:
        return importlib.import_module("pyrealsense2")
    except ImportError as error:
        if "libusb" in str(error):
            raise CameraError(
                f"pyrealsense2 needs the libusb-1.0 system library ({error}): "
                "`sudo apt install libusb-1.0-0` (Debian/Ubuntu)"
            ) from error
        raise CameraError(
            f"the RealSense camera needs pyrealsense2, which is not installed: {REAL_EXTRA}"
        ) from error


def camera_config(intrinsics: np.ndarray, width: int, height: int, pose: np.ndarray) -> CameraConfig:
    """The :class:`CameraConfig` of a camera with 3×3 ``intrinsics`` and a 4×4 camera-to-world ``pose``
    (OpenCV axes, e.g. a calibration's): looking along the pose's z, the image's top towards −y."""
    k, pose = np.asarray(intrinsics, np.float64), np.asarray(pose, np.float64)
    if k.shape != (3, 3) or pose.shape != (4, 4):
        raise ValueError(f"need 3×3 intrinsics and a 4×4 pose, got {k.shape} and {pose.shape}")
    position = pose[:3, 3]
    return CameraConfig(
        width=int(width),
        height=int(height),
        fx=float(k[0, 0]),
        fy=float(k[1, 1]),
        cx=float(k[0, 2]),
        cy=float(k[1, 2]),
        position=tuple(position),
        target=tuple(position + pose[:3, 2]),
        up=tuple(-pose[:3, 1]),
    )


class RealSenseCamera:
    """Colour and aligned depth from one RealSense (``serial``, or the only one connected).

    ``rs`` is the ``pyrealsense2`` module (default: imported; a test passes
    :mod:`pushgrasp.real.fakes.realsense`). ``visual_preset`` names a depth preset as the device lists them
    (``"high_accuracy"``, ``"high_density"``, …; ``None`` leaves the device's)."""

    def __init__(
        self,
        serial: str | None = None,
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        visual_preset: str | None = None,
        timeout_ms: int = 5000,
        retries: int = 3,
        rs: Any = None,
    ) -> None:
        if retries < 0 or timeout_ms < 1:
            raise ValueError(f"retries must be >= 0 and timeout_ms >= 1, got {retries}, {timeout_ms}")
        self.rs = rs if rs is not None else import_realsense()
        self.width, self.height, self.timeout_ms, self.retries = width, height, timeout_ms, retries
        config = self.rs.config()
        if serial is not None:
            config.enable_device(serial)
        config.enable_stream(self.rs.stream.depth, width, height, self.rs.format.z16, fps)
        config.enable_stream(self.rs.stream.color, width, height, self.rs.format.rgb8, fps)
        self.pipeline = self.rs.pipeline()
        try:
            profile = self.pipeline.start(config)
        except RuntimeError as error:
            which = f"serial {serial}" if serial else "any serial"
            raise CameraError(
                f"cannot start the RealSense ({which}) at {width}×{height} @ {fps} fps: {error} — is it plugged "
                "in (`rs-enumerate-devices` lists it) and does it offer that mode?"
            ) from error
        device = profile.get_device()
        self.serial = str(device.get_info(self.rs.camera_info.serial_number))
        sensor = device.first_depth_sensor()
        self.depth_scale = float(sensor.get_depth_scale())
        if visual_preset is not None:
            self._set_preset(sensor, visual_preset)
        k = profile.get_stream(self.rs.stream.color).as_video_stream_profile().get_intrinsics()
        self.intrinsics = np.array([[k.fx, 0.0, k.ppx], [0.0, k.fy, k.ppy], [0.0, 0.0, 1.0]])
        self.align = self.rs.align(self.rs.stream.color)

    def _set_preset(self, sensor: Any, name: str) -> None:
        option = self.rs.option.visual_preset
        span = sensor.get_option_range(option)
        names = {}
        for value in range(int(span.min), int(span.max) + 1):
            label = str(sensor.get_option_value_description(option, value))
            names[label.strip().lower().replace(" ", "_")] = value
        if name not in names:
            raise CameraError(f"visual_preset {name!r} is not one of this camera's: {sorted(names)}")
        sensor.set_option(option, names[name])

    def config(self, pose: np.ndarray) -> CameraConfig:
        """This camera as a :class:`CameraConfig` at the 4×4 camera-to-world ``pose`` (the calibration's)."""
        return camera_config(self.intrinsics, self.width, self.height, pose)

    def capture(self) -> tuple[np.ndarray, np.ndarray]:
        """``(rgb uint8 (H, W, 3), depth float32 metres (H, W))``, depth aligned to the colour image."""
        for attempt in range(self.retries + 1):
            try:
                frames = self.pipeline.wait_for_frames(self.timeout_ms)
            except RuntimeError as error:
                if attempt == self.retries:
                    raise CameraError(
                        f"no frame from the RealSense {self.serial} in {self.retries + 1} waits of "
                        f"{self.timeout_ms} ms ({error}): a USB 2 port or cable cannot carry its streams — "
                        "use a USB 3 port and the short cable, or lower the resolution or frame rate"
                    ) from error
                continue
            aligned = self.align.process(frames)
            color, depth = aligned.get_color_frame(), aligned.get_depth_frame()
            if color and depth:
                rgb = np.asanyarray(color.get_data()).copy()
                metres = np.asanyarray(depth.get_data()).astype(np.float32) * np.float32(self.depth_scale)
                return rgb, metres
        raise CameraError(
            f"the RealSense {self.serial} gave frames without colour or depth {self.retries + 1} times"
        )

    def close(self) -> None:
        self.pipeline.stop()

    def __enter__(self) -> RealSenseCamera:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()
