"""The checkerboard's centre corner on synthetic images with a known answer: a board of 4 × 4 squares seen
through a homography (turned, tilted, scaled), supersampled as a camera's pixels average light."""

from __future__ import annotations

import numpy as np
import pytest

from pushgrasp.perception.checkerboard import BoardNotFound, CheckerboardDetector


def _homography(centre, scale, angle, tilt=0.0):
    """Board coordinates (squares; the centre corner at (2, 2)) → image (col, row)."""
    c, s = np.cos(angle), np.sin(angle)
    to_centre = np.array([[1, 0, -2], [0, 1, -2], [0, 0, 1]], float)
    similarity = np.array([[scale * c, -scale * s, centre[0]], [scale * s, scale * c, centre[1]], [0, 0, 1]])
    perspective = np.array([[1, 0, 0], [0, 1, 0], [tilt, 0.5 * tilt, 1]])
    return similarity @ perspective @ to_centre


def _render(h, shape=(240, 320), samples=4, extra=None):
    """Grey image: background 0.45, a white margin of one square around the board, black squares."""
    rows, cols = shape
    offsets = (np.arange(samples) + 0.5) / samples - 0.5
    r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    total = np.zeros(shape)
    inverse = np.linalg.inv(h)
    for dr in offsets:
        for dc in offsets:
            pts = np.stack([c + dc, r + dr, np.ones_like(r, float)], axis=-1) @ inverse.T
            u, v = pts[..., 0] / pts[..., 2], pts[..., 1] / pts[..., 2]
            value = np.full(shape, 0.45)
            value[(u > -1) & (u < 5) & (v > -1) & (v < 5)] = 0.95
            board = (u >= 0) & (u < 4) & (v >= 0) & (v < 4)
            dark = ((np.floor(u) + np.floor(v)) % 2 == 1) & board
            value[dark] = 0.05
            total += value
    image = total / samples**2
    if extra is not None:
        extra(image)
    return (255 * image).astype(np.uint8)


def _truth(h):
    p = h @ np.array([2.0, 2.0, 1.0])
    return p[:2] / p[2]


@pytest.mark.parametrize(
    "centre, scale, angle, tilt",
    [((160.0, 120.0), 22.0, 0.0, 0.0), ((141.3, 97.6), 18.0, 0.4, 0.0), ((180.2, 130.9), 25.0, -1.1, 0.01)],
)
def test_centre_corner_is_found_to_a_tenth_of_a_pixel(centre, scale, angle, tilt):
    h = _homography(centre, scale, angle, tilt)
    found = CheckerboardDetector().centre(_render(h))
    assert np.linalg.norm(found - _truth(h)) < 0.1, (found, _truth(h))


def test_colour_images_and_noise():
    h = _homography((150.5, 110.25), 20.0, 0.3)
    gray = _render(h).astype(float)
    noisy = np.clip(gray + np.random.default_rng(0).normal(0, 4, gray.shape), 0, 255).astype(np.uint8)
    found = CheckerboardDetector().centre(np.stack([noisy] * 3, axis=-1))
    assert np.linalg.norm(found - _truth(h)) < 0.3


def test_an_x_corner_elsewhere_is_not_the_board():
    """A 2 × 2 patch (one strong X-junction, no symmetric neighbours) in the view does not fool it."""

    def clutter(image):
        image[20:40, 20:40] = 0.05
        image[40:60, 40:60] = 0.05
        image[20:40, 40:60] = 0.95
        image[40:60, 20:40] = 0.95

    h = _homography((200.0, 150.0), 20.0, 0.2)
    found = CheckerboardDetector().centre(_render(h, extra=clutter))
    assert np.linalg.norm(found - _truth(h)) < 0.1


def test_no_board_is_said():
    with pytest.raises(BoardNotFound, match="symmetric neighbour pairs"):
        CheckerboardDetector().centre(np.full((120, 160, 3), 128, np.uint8))
    half = _homography((310.0, 120.0), 20.0, 0.0)  # the board's centre off the image's right edge
    with pytest.raises(BoardNotFound):
        CheckerboardDetector().centre(_render(half))


@pytest.mark.parametrize("bad, match", [({"sigma": 0}, "sigma"), ({"min_pairs": 5}, "min_pairs")])
def test_bad_settings(bad, match):
    with pytest.raises(ValueError, match=match):
        CheckerboardDetector(**bad)
    with pytest.raises(ValueError, match="image"):
        CheckerboardDetector().centre(np.zeros((4, 4, 4, 4)))
