"""Rotation convention, canvas geometry and rotate→un-rotate round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pushgrasp.geometry.workspace import Workspace
from pushgrasp.models.rotation import (
    CanvasGeometry,
    action_direction,
    minimal_canvas,
    rotate_in,
    rotate_out,
    rotation_angle,
)


def _blobs(h: int, w: int, centres: list[tuple[float, float]], sigma: float = 1.5) -> torch.Tensor:
    """[1, n, H, W]: one Gaussian blob per channel at continuous (row, col) centres."""
    rows = torch.arange(h, dtype=torch.float64)[:, None]
    cols = torch.arange(w, dtype=torch.float64)[None, :]
    maps = [torch.exp(-((rows - r) ** 2 + (cols - c) ** 2) / (2 * sigma**2)) for r, c in centres]
    return torch.stack(maps)[None].float()


def _centroid(m: torch.Tensor) -> tuple[float, float]:
    """(row, col) centre of mass of a 2-D map."""
    m = m.double().clamp(min=0)
    rows = torch.arange(m.shape[0], dtype=torch.float64)[:, None]
    cols = torch.arange(m.shape[1], dtype=torch.float64)[None, :]
    total = m.sum()
    return float((m * rows).sum() / total), float((m * cols).sum() / total)


def _smooth(h: int, w: int, seed: int) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[0:h, 0:w] / max(h, w)
    img = np.zeros((h, w))
    for _ in range(4):
        fr, fc, ph = rng.uniform(0.5, 2.0), rng.uniform(0.5, 2.0), rng.uniform(0, 2 * np.pi)
        img += np.sin(2 * np.pi * (fr * rows + fc * cols) + ph)
    img = (img - img.min()) / (img.max() - img.min())  # values in [0, 1]
    return torch.from_numpy(img).float()[None, None]


def test_angles_and_directions() -> None:
    assert rotation_angle(0, 16) == 0.0
    assert rotation_angle(4, 16) == pytest.approx(math.pi / 2)
    assert action_direction(4, 16) == pytest.approx((0.0, 1.0), abs=1e-12)
    assert action_direction(8, 16) == pytest.approx((-1.0, 0.0), abs=1e-12)
    with pytest.raises(ValueError, match=r"\[0, 16\)"):
        rotation_angle(16, 16)
    with pytest.raises(ValueError):
        rotation_angle(-1, 16)


def test_canvas_sizes() -> None:
    assert minimal_canvas(112, 112) == 158  # 112·√2 ≈ 158.4 edge to edge, 157.0 between pixel centres
    assert minimal_canvas(112, 112, multiple=32) == 160
    assert minimal_canvas(224, 224, zoom=2, multiple=32) == 640  # VPG's canvas
    geom = CanvasGeometry(112, 112, 160)
    assert (geom.top, geom.left) == (24, 24)
    assert (CanvasGeometry(224, 224, 640, zoom=2).top) == 96
    with pytest.raises(ValueError, match="too small"):
        CanvasGeometry(112, 112, 150)
    with pytest.raises(ValueError):
        CanvasGeometry(0, 112, 160)


def test_rotation_zero_is_exact_padding() -> None:
    img = _smooth(20, 24, seed=1)
    geom = CanvasGeometry(20, 24, minimal_canvas(20, 24))
    out = rotate_in(img, [0], 16, geom)
    assert out.shape == (1, 1, geom.canvas, geom.canvas)
    inner = out[0, 0, geom.top : geom.top + 20, geom.left : geom.left + 24]
    torch.testing.assert_close(inner, img[0, 0], atol=1e-5, rtol=0)
    assert out.abs().sum() == pytest.approx(inner.abs().sum().item(), rel=1e-5)  # zeros elsewhere


@pytest.mark.parametrize("num_rotations", [16, 6])
def test_action_direction_becomes_plus_col(num_rotations: int) -> None:
    # A feature at distance d along (cos θ, sin θ) (in (Δcol, Δrow)) from an anchor pixel must land d pixels
    # along +col from the rotated anchor, for every rotation k.
    h = w = 48
    geom = CanvasGeometry(h, w, minimal_canvas(h, w))
    anchor = (20.0, 27.0)  # (row, col), off-centre on purpose
    d = 9.0
    for k in range(num_rotations):
        dx, dy = action_direction(k, num_rotations)
        feature = (anchor[0] + d * dy, anchor[1] + d * dx)
        out = rotate_in(_blobs(h, w, [anchor, feature]), [k], num_rotations, geom)[0]
        (ar, ac), (fr, fc) = _centroid(out[0]), _centroid(out[1])
        assert fc - ac == pytest.approx(d, abs=0.15), k
        assert fr - ar == pytest.approx(0.0, abs=0.15), k


def test_world_push_direction_matches_rotated_frame() -> None:
    # Ties the convention to the simulator's: world (x, y) → heightmap via the workspace, push of rotation k
    # along world (cos θ, sin θ) must point along +col after rotation k.
    ws = Workspace(resolution=0.004)
    h, w = ws.shape
    geom = CanvasGeometry(h, w, minimal_canvas(h, w, multiple=32))
    x0, y0 = -0.55, -0.08
    length = 0.05

    def pixel(x: float, y: float) -> tuple[float, float]:  # continuous (row, col) of a world point
        return (y - ws.y_min) / ws.resolution - 0.5, (x - ws.x_min) / ws.resolution - 0.5

    assert ws.pixel_to_world(*[round(v) for v in pixel(x0 + 0.002, y0 + 0.002)]) == pytest.approx(
        (x0 + 0.002, y0 + 0.002), abs=ws.resolution
    )
    for k in (0, 3, 4, 8, 13):
        dx, dy = action_direction(k, 16)
        blobs = _blobs(h, w, [pixel(x0, y0), pixel(x0 + length * dx, y0 + length * dy)])
        out = rotate_in(blobs, [k], 16, geom)[0]
        (ar, ac), (fr, fc) = _centroid(out[0]), _centroid(out[1])
        assert fc - ac == pytest.approx(length / ws.resolution, abs=0.15), k
        assert fr - ar == pytest.approx(0.0, abs=0.15), k


@pytest.mark.parametrize("zoom", [1, 2])
def test_round_trip_interior(zoom: int) -> None:
    h, w = 40, 36
    img = _smooth(h, w, seed=2)
    geom = CanvasGeometry(h, w, minimal_canvas(h, w, zoom=zoom), zoom=zoom)
    ks = list(range(16))
    back = rotate_out(rotate_in(img, ks, 16, geom), ks, 16, geom)
    assert back.shape == (16, 1, h, w)
    err = (back - img).abs()[:, :, 2:-2, 2:-2]
    assert err.max().item() < 0.02
    # Un-rotating with the wrong rotation must not round-trip: the check above can fail.
    wrong = rotate_out(rotate_in(img, [3], 16, geom), [5], 16, geom)
    assert (wrong - img).abs()[:, :, 2:-2, 2:-2].max().item() > 0.2


def test_batch_layout_is_image_major() -> None:
    h = w = 16
    geom = CanvasGeometry(h, w, minimal_canvas(h, w))
    imgs = torch.cat([_smooth(h, w, seed=3), _smooth(h, w, seed=4)])
    both = rotate_in(imgs, [1, 5], 8, geom)
    assert both.shape[0] == 4
    torch.testing.assert_close(both[3:4], rotate_in(imgs[1:2], [5], 8, geom))
    torch.testing.assert_close(both[1:2], rotate_in(imgs[0:1], [5], 8, geom))


def test_strided_maps_land_on_the_right_pixels() -> None:
    # A linear ramp in the rotated frame, sampled only at cells centred on canvas pixels stride·j + offset,
    # must un-rotate to the same values as the full-resolution ramp (bilinear is exact on linear maps).
    h = w = 48
    geom = CanvasGeometry(h, w, 96)
    stride, offset = 8, 3
    idx = torch.arange(geom.canvas, dtype=torch.float32)
    ramp = (0.7 * idx[None, :] - 0.4 * idx[:, None])[None, None]
    coarse = ramp[:, :, offset::stride, offset::stride]
    for k in (0, 2, 5):
        full = rotate_out(ramp, [k], 16, geom)
        sub = rotate_out(coarse, [k], 16, geom, stride=stride, offset=offset)
        assert (sub - full).abs().max().item() < 1e-3
        # Ignoring the offset (as a plain scale_factor upsampling would) misplaces every value.
        naive = rotate_out(coarse, [k], 16, geom, stride=stride, offset=(stride - 1) / 2)
        assert (naive - full).abs().max().item() > 0.1
