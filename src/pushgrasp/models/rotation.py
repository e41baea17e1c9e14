"""Rotating heightmaps into action frames and Q-maps back, with ``grid_sample``.

Convention (shared with the simulator):

- Action rotation ``k`` of ``R`` has angle ``θ = k·2π/R``. A push moves along world direction
  ``(cos θ, sin θ)``; the gripper fingers close along ``(cos θ, sin θ)``.
- Heightmap pixel ``[row, col]``: ``col`` runs along +x, ``row`` along +y (see ``geometry.workspace``), so that
  world direction is the image direction ``(Δcol, Δrow) = (cos θ, sin θ)``.
- Rotation ``k`` resamples the heightmap so that this direction becomes **+col** of the rotated frame: the
  rotated canvas at pixel ``p'`` shows the heightmap at ``p = c + Rot(θ)·(p' − c)``, with ``c`` the canvas
  centre, vectors written ``(col, row)`` and ``Rot(θ) = [[cos θ, −sin θ], [sin θ, cos θ]]``. So one step
  along +col in the rotated frame is one step along ``(cos θ, sin θ)`` in the heightmap. (This is VPG's
  ``affine_mat_before``.) Un-rotating a Q-map evaluates it at ``p' = c + Rot(−θ)·(p − c)``.

Geometry: the heightmap (``H×W``), optionally zoomed by an integer ``zoom`` (VPG: 224 → 448), sits centred
on a zero-padded square canvas of side ``canvas`` pixels large enough that no rotation cuts off a corner
(VPG: 640; CPU presets 112² on 160). Zoom, pad and rotation are one ``grid_sample`` per direction: the input
grid samples the raw heightmap (zeros outside), the output grid samples a trunk's low-resolution map at the
canvas coordinates of each heightmap pixel centre (so un-rotation, upsampling to full resolution and the
crop to ``H×W`` are one bilinear lookup). Pixel ``i``'s centre has coordinate ``i`` throughout. The feature
grid (:func:`rotate_features`) applies the input rotation to a trunk's output instead, cell by cell, so a
trunk can run once on the unrotated canvas and only the heads per rotation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import torch
from torch import Tensor
from torch.nn import functional as F


def rotation_angle(k: int, num_rotations: int) -> float:
    """Angle in radians of action rotation ``k``: ``k·2π/num_rotations``."""
    if num_rotations < 1 or not 0 <= k < num_rotations:
        raise ValueError(f"rotation index must lie in [0, {num_rotations}), got {k}")
    return 2.0 * math.pi * k / num_rotations


def action_direction(k: int, num_rotations: int) -> tuple[float, float]:
    """World direction ``(cos θ, sin θ)`` a push of rotation ``k`` moves along (= gripper closing axis)."""
    theta = rotation_angle(k, num_rotations)
    return math.cos(theta), math.sin(theta)


def minimal_canvas(height: int, width: int, zoom: int = 1, multiple: int = 1) -> int:
    """Smallest multiple of ``multiple`` that holds the zoomed heightmap under every rotation."""
    if min(height, width, zoom, multiple) < 1:
        raise ValueError(
            f"sizes must be >= 1, got height={height}, width={width}, zoom={zoom}, multiple={multiple}"
        )
    side = zoom * max(height, width)
    while not _fits(height, width, zoom, side):  # ends before side reaches 2·zoom·max(height, width)
        side += 1
    return -(-side // multiple) * multiple


def _corner_radius(height: int, width: int, zoom: int, canvas: int) -> float:
    # Distance from the rotation centre to the farthest pixel centre of the (zoomed, padded) heightmap.
    top, left = (canvas - zoom * height) // 2, (canvas - zoom * width) // 2
    c = (canvas - 1) / 2
    half = (zoom - 1) / 2
    rows = (top + half - c, top + zoom * (height - 1) + half - c)
    cols = (left + half - c, left + zoom * (width - 1) + half - c)
    return max(math.hypot(r, q) for r in rows for q in cols)


def _fits(height: int, width: int, zoom: int, canvas: int) -> bool:
    # Rotated pixel centres must stay inside the canvas' inscribed circle, half a pixel in from its edge.
    return (
        canvas >= zoom * max(height, width)
        and _corner_radius(height, width, zoom, canvas) <= (canvas - 1) / 2
    )


@dataclass(frozen=True)
class CanvasGeometry:
    """Where an ``height×width`` heightmap, zoomed by ``zoom``, lies on a ``canvas×canvas`` square."""

    height: int
    width: int
    canvas: int
    zoom: int = 1

    def __post_init__(self) -> None:
        if min(self.height, self.width, self.zoom) < 1:
            raise ValueError(f"height, width and zoom must be >= 1, got {self}")
        if not _fits(self.height, self.width, self.zoom, self.canvas):
            need = minimal_canvas(self.height, self.width, self.zoom)
            raise ValueError(
                f"canvas {self.canvas} is too small for a {self.height}×{self.width} heightmap zoomed ×{self.zoom} "
                f"under rotation; expected at least {need}"
            )

    @property
    def top(self) -> int:
        """Canvas row of the zoomed heightmap's first row."""
        return (self.canvas - self.zoom * self.height) // 2

    @property
    def left(self) -> int:
        """Canvas column of the zoomed heightmap's first column."""
        return (self.canvas - self.zoom * self.width) // 2

    def input_grid(self, angles: Tensor) -> Tensor:
        """``[N, S, S, 2]`` grid that samples the heightmap into ``N`` rotated canvases (for ``grid_sample``)."""
        s = self.canvas
        c = (s - 1) / 2
        idx = torch.arange(s, dtype=torch.float64, device=angles.device) - c
        qr, qc = torch.meshgrid(idx, idx, indexing="ij")  # rotated-frame (row, col) relative to the centre
        cos = torch.cos(angles.double())[:, None, None]
        sin = torch.sin(angles.double())[:, None, None]
        # p = c + Rot(θ)(p' − c) in canvas pixels, then canvas → heightmap pixel → normalised coordinate.
        pc = c + cos * qc - sin * qr
        pr = c + sin * qc + cos * qr
        half = (self.zoom - 1) / 2
        col = (pc - self.left - half) / self.zoom
        row = (pr - self.top - half) / self.zoom
        grid = torch.stack([(2 * col + 1) / self.width - 1, (2 * row + 1) / self.height - 1], dim=-1)
        return grid.float()

    def feature_grid(
        self, angles: Tensor, feature_size: tuple[int, int], stride: float, offset: float
    ) -> Tensor:
        """``[N, f, f, 2]`` grid that samples an unrotated map of ``feature_size`` (cell ``j`` centred on canvas
        pixel ``stride·j + offset``) into ``N`` rotated frames on the same cells: what :meth:`input_grid` does to
        the heightmap, done to a trunk's output (``QNetworkConfig.rotate="features"``)."""
        fh, fw = feature_size
        c = (self.canvas - 1) / 2
        dev = angles.device
        rows = stride * torch.arange(fh, dtype=torch.float64, device=dev) + offset - c
        cols = stride * torch.arange(fw, dtype=torch.float64, device=dev) + offset - c
        qr, qc = torch.meshgrid(rows, cols, indexing="ij")  # rotated-frame cell centres, from the centre
        cos = torch.cos(angles.double())[:, None, None]
        sin = torch.sin(angles.double())[:, None, None]
        # p = c + Rot(θ)(p' − c) in canvas pixels, then canvas pixel → unrotated cell → normalised coordinate.
        uc = (c + cos * qc - sin * qr - offset) / stride
        ur = (c + sin * qc + cos * qr - offset) / stride
        grid = torch.stack([(2 * uc + 1) / fw - 1, (2 * ur + 1) / fh - 1], dim=-1)
        return grid.float()

    def output_grid(
        self, angles: Tensor, feature_size: tuple[int, int], stride: float, offset: float
    ) -> Tensor:
        """``[N, H, W, 2]`` grid that samples ``N`` rotated-frame maps of ``feature_size`` (rows, cols), whose
        cell ``j`` is centred on canvas pixel ``stride·j + offset``, at every heightmap pixel centre."""
        fh, fw = feature_size
        c = (self.canvas - 1) / 2
        half = (self.zoom - 1) / 2
        dev = angles.device
        rows = self.top + half + self.zoom * torch.arange(self.height, dtype=torch.float64, device=dev) - c
        cols = self.left + half + self.zoom * torch.arange(self.width, dtype=torch.float64, device=dev) - c
        pr, pc = torch.meshgrid(rows, cols, indexing="ij")  # heightmap pixel centres relative to the centre
        cos = torch.cos(angles.double())[:, None, None]
        sin = torch.sin(angles.double())[:, None, None]
        # p' = c + Rot(−θ)(p − c), then canvas pixel → feature cell → normalised coordinate.
        qc = c + cos * pc + sin * pr
        qr = c - sin * pc + cos * pr
        uc = (qc - offset) / stride
        ur = (qr - offset) / stride
        grid = torch.stack([(2 * uc + 1) / fw - 1, (2 * ur + 1) / fh - 1], dim=-1)
        return grid.float()


def _angles(ks: Sequence[int], num_rotations: int, device: torch.device) -> Tensor:
    return torch.tensor([rotation_angle(k, num_rotations) for k in ks], dtype=torch.float64, device=device)


# Grids depend only on the geometry and the rotations asked for; a decision or a training step asks for the
# same few again and again, and building one costs about as much as the grid_sample itself.
@lru_cache(maxsize=48)
def _input_grid(
    geometry: CanvasGeometry, ks: tuple[int, ...], num_rotations: int, device: torch.device
) -> Tensor:
    with torch.inference_mode(False):  # a cached inference tensor could not be saved for backward later
        return geometry.input_grid(_angles(ks, num_rotations, device))


@lru_cache(maxsize=96)
def _cell_grid(
    kind: str,
    geometry: CanvasGeometry,
    ks: tuple[int, ...],
    num_rotations: int,
    feature_size: tuple[int, int],
    stride: float,
    offset: float,
    device: torch.device,
) -> Tensor:
    """:meth:`CanvasGeometry.output_grid` (``kind="output"``) or :meth:`~CanvasGeometry.feature_grid`, cached."""
    build = geometry.output_grid if kind == "output" else geometry.feature_grid
    with torch.inference_mode(False):
        return build(_angles(ks, num_rotations, device), feature_size, stride, offset)


def rotate_in(
    images: Tensor, ks: Sequence[int], num_rotations: int, geometry: CanvasGeometry, mode: str = "bilinear"
) -> Tensor:
    """Heightmaps ``[B, C, H, W]`` → rotated canvases ``[B·n, C, S, S]`` (index ``b·n + i`` is rotation
    ``ks[i]`` of image ``b``), zero outside the heightmap."""
    b, _, h, w = images.shape
    if (h, w) != (geometry.height, geometry.width):
        raise ValueError(f"images are {h}×{w}, geometry expects {geometry.height}×{geometry.width}")
    grid = _input_grid(geometry, tuple(int(k) for k in ks), num_rotations, images.device)
    n = grid.shape[0]
    src = images.repeat_interleave(n, dim=0) if n > 1 else images
    grid = grid.repeat(b, 1, 1, 1) if b > 1 else grid
    return F.grid_sample(src, grid.to(images.dtype), mode=mode, padding_mode="zeros", align_corners=False)


def rotate_out(
    maps: Tensor,
    ks: Sequence[int],
    num_rotations: int,
    geometry: CanvasGeometry,
    stride: float = 1.0,
    offset: float = 0.0,
    mode: str = "bilinear",
) -> Tensor:
    """Rotated-frame maps ``[B·n, C, f, f]`` (layout of :func:`rotate_in`, cell ``j`` centred on canvas
    pixel ``stride·j + offset``) → heightmap-frame maps ``[B·n, C, H, W]`` at full resolution."""
    bn, _, fh, fw = maps.shape
    n = len(ks)
    if n == 0 or bn % n != 0:
        raise ValueError(f"maps batch {bn} is not a multiple of the {n} rotations given")
    key = tuple(int(k) for k in ks)
    grid = _cell_grid(
        "output", geometry, key, num_rotations, (fh, fw), float(stride), float(offset), maps.device
    )
    grid = grid.repeat(bn // n, 1, 1, 1) if bn > n else grid
    # "border" keeps values near the canvas edge from fading towards the zeros beyond it.
    return F.grid_sample(maps, grid.to(maps.dtype), mode=mode, padding_mode="border", align_corners=False)


def rotate_features(
    maps: Tensor,
    ks: Sequence[int],
    num_rotations: int,
    geometry: CanvasGeometry,
    stride: float,
    offset: float,
    mode: str = "bilinear",
) -> Tensor:
    """Unrotated feature maps ``[B, C, f, f]`` (cell ``j`` centred on canvas pixel ``stride·j + offset``) →
    rotated-frame maps ``[B·n, C, f, f]`` in :func:`rotate_in`'s layout, on the same cells, so that
    :func:`rotate_out` takes them back. Rotation ``ks[i]`` of map ``b`` is index ``b·n + i``."""
    b, _, fh, fw = maps.shape
    key = tuple(int(k) for k in ks)
    grid = _cell_grid(
        "feature", geometry, key, num_rotations, (fh, fw), float(stride), float(offset), maps.device
    )
    n = grid.shape[0]
    src = maps.repeat_interleave(n, dim=0) if n > 1 else maps
    grid = grid.repeat(b, 1, 1, 1) if b > 1 else grid
    # "border": a trunk's features over the canvas padding are not zero; continuing them is closer than zeros.
    return F.grid_sample(src, grid.to(maps.dtype), mode=mode, padding_mode="border", align_corners=False)
