"""A fake ``pyrealsense2``: the subset :class:`~pushgrasp.real.camera.RealSenseCamera` uses, with frames shaped
like the real ones (``z16`` depth in the device's unit, ``rgb8`` colour), rendered by a callable — a PyBullet
render with a D435's intrinsics in an end-to-end run, a synthetic image in a unit test.

Pass an instance where the module would go: ``RealSenseCamera(rs=FakeRealSense(render))``. ``drop_frames``
makes the next waits time out as a starved USB link does; ``depth_scale`` 0.0001 plays a D405.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

__all__ = ["D435_INTRINSICS", "FakeRealSense"]

D435_INTRINSICS = np.array([[615.0, 0.0, 319.5], [0.0, 615.0, 239.5], [0.0, 0.0, 1.0]])
"""A D435's colour stream at 640×480 (≈ 55° × 43°), as ``get_intrinsics`` reports one."""

Render = Callable[[], tuple[np.ndarray, np.ndarray]]
"""``() -> (rgb uint8 (H, W, 3), depth float metres (H, W), 0 = no return)``, from the colour camera."""


@dataclass
class _Frame:
    data: np.ndarray

    def get_data(self) -> np.ndarray:
        return self.data

    def __bool__(self) -> bool:
        return True


class _Frames:
    def __init__(self, color: np.ndarray, depth: np.ndarray) -> None:
        self._color, self._depth = _Frame(color), _Frame(depth)

    def get_color_frame(self) -> _Frame:
        return self._color

    def get_depth_frame(self) -> _Frame:
        return self._depth


class _Config:
    def __init__(self) -> None:
        self.streams: dict[str, tuple[int, int, str, int]] = {}
        self.serial: str | None = None

    def enable_device(self, serial: str) -> None:
        self.serial = serial

    def enable_stream(self, stream: str, width: int, height: int, fmt: str, fps: int) -> None:
        self.streams[stream] = (width, height, fmt, fps)


class _Sensor:
    def __init__(self, fake: FakeRealSense) -> None:
        self.fake = fake

    def get_depth_scale(self) -> float:
        return self.fake.depth_scale

    def get_option_range(self, option: str) -> SimpleNamespace:
        return SimpleNamespace(min=0.0, max=float(len(self.fake.presets) - 1), step=1.0, default=1.0)

    def get_option_value_description(self, option: str, value: float) -> str:
        return self.fake.presets[int(value)]

    def set_option(self, option: str, value: float) -> None:
        self.fake.preset = self.fake.presets[int(value)]


class _Device:
    def __init__(self, fake: FakeRealSense) -> None:
        self.fake = fake

    def get_info(self, info: str) -> str:
        return self.fake.serial

    def first_depth_sensor(self) -> _Sensor:
        return _Sensor(self.fake)


class _Profile:
    def __init__(self, fake: FakeRealSense) -> None:
        self.fake = fake

    def get_device(self) -> _Device:
        return _Device(self.fake)

    def get_stream(self, stream: str) -> SimpleNamespace:
        k = self.fake.intrinsics
        intrinsics = SimpleNamespace(fx=k[0, 0], fy=k[1, 1], ppx=k[0, 2], ppy=k[1, 2], width=self.fake.width,
                                     height=self.fake.height)  # fmt: skip
        return SimpleNamespace(
            as_video_stream_profile=lambda: SimpleNamespace(get_intrinsics=lambda: intrinsics)
        )


class _Pipeline:
    def __init__(self, fake: FakeRealSense) -> None:
        self.fake = fake
        self.running = False

    def start(self, config: _Config) -> _Profile:
        if config.serial is not None and config.serial != self.fake.serial:
            raise RuntimeError("No device connected")
        for width, height, fmt, _ in config.streams.values():
            if (width, height) != (self.fake.width, self.fake.height) or fmt not in ("z16", "rgb8"):
                raise RuntimeError("Couldn't resolve requests")
        self.running = True
        return _Profile(self.fake)

    def wait_for_frames(self, timeout_ms: int = 5000) -> _Frames:
        if not self.running:
            raise RuntimeError("wait_for_frames cannot be called before start()")
        if self.fake.drop_frames > 0:
            self.fake.drop_frames -= 1
            raise RuntimeError(f"Frame didn't arrive within {timeout_ms}")
        rgb, depth = self.fake.render()
        units = np.round(np.nan_to_num(np.asarray(depth, np.float64), nan=0.0) / self.fake.depth_scale)
        return _Frames(np.ascontiguousarray(rgb, np.uint8), np.clip(units, 0, 65535).astype(np.uint16))

    def stop(self) -> None:
        self.running = False


class FakeRealSense:
    """The fake module: ``config()``, ``pipeline()``, ``align(stream)`` and the enums the camera reads."""

    stream = SimpleNamespace(depth="depth", color="color")
    format = SimpleNamespace(z16="z16", rgb8="rgb8", bgr8="bgr8")
    option = SimpleNamespace(visual_preset="visual_preset")
    camera_info = SimpleNamespace(serial_number="serial_number")

    def __init__(
        self,
        render: Render,
        width: int = 640,
        height: int = 480,
        intrinsics: np.ndarray = D435_INTRINSICS,
        serial: str = "FAKE-D435",
        depth_scale: float = 0.001,
        presets: Sequence[str] = (
            "Custom",
            "Default",
            "Hand",
            "High Accuracy",
            "High Density",
            "Medium Density",
        ),
        drop_frames: int = 0,
    ) -> None:
        self.render, self.width, self.height = render, width, height
        self.intrinsics, self.serial, self.depth_scale = np.asarray(intrinsics, float), serial, depth_scale
        self.presets, self.preset, self.drop_frames = list(presets), None, drop_frames

    def config(self) -> _Config:
        return _Config()

    def pipeline(self) -> _Pipeline:
        return _Pipeline(self)

    def align(self, to: Any) -> SimpleNamespace:
        return SimpleNamespace(process=lambda frames: frames)  # the render is the colour camera's already
