"""The centre corner of a calibration checkerboard in a colour image, in pure numpy/scipy: VPG's calibration
board (4 × 4 squares, so 3 × 3 inner corners) as ``cv2.findChessboardCorners`` + ``cornerSubPix`` would give
its middle corner, without OpenCV.

An inner corner of a checkerboard is an X-junction: the smoothed intensity is a saddle there, so the
Hessian's determinant is strongly negative (an edge gives about zero, a blob a positive one). The
candidates are the strongest such saddles; the board's centre is the candidate about which the others
pair up symmetrically (the middle of a 3 × 3 grid has 4 such pairs, an edge's middle 1, a corner none),
which rejects X-like clutter elsewhere in the view. The corner is refined to sub-pixel precision as the
stationary point of the local quadratic model, as ``cornerSubPix`` does for X-junctions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

__all__ = ["BoardNotFound", "CheckerboardDetector"]


class BoardNotFound(ValueError):
    """No checkerboard centre in the image (occluded, out of view, blurred or too small)."""


@dataclass(frozen=True)
class CheckerboardDetector:
    """Finds the middle inner corner of a board of 4 × 4 squares (3 × 3 inner corners) seen face on."""

    sigma: float = 1.5
    """Gaussian smoothing, pixels: about a tenth of a square's side in the image."""
    candidates: int = 30
    """The strongest saddles considered."""
    relative_threshold: float = 0.4
    """A saddle weaker than this fraction of the strongest is not an inner corner: an X-junction's response
    is four times an L-corner's (a square's outer corner against the margin), at equal contrast."""
    min_pairs: int = 3
    """Symmetric pairs the centre needs (of its 4: one may be lost to glare or the tool)."""
    tolerance: float = 0.15
    """How far (fraction of the pair's half-length) a pair's midpoint may be from the centre."""

    def __post_init__(self) -> None:
        if not self.sigma > 0:
            raise ValueError(f"sigma must be > 0 pixels, got {self.sigma}")
        if not 1 <= self.min_pairs <= 4:
            raise ValueError(
                f"min_pairs must be 1..4 (a 3 × 3 grid's centre has 4 pairs), got {self.min_pairs}"
            )

    def saddles(self, gray: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(points (N, 2) as (col, row), strengths (N,))`` of the strongest saddles, strongest first."""
        response = -self._determinant(gray)
        peaks = (response == ndimage.maximum_filter(response, size=int(4 * self.sigma) | 1)) & (response > 0)
        rows, cols = np.nonzero(peaks)
        if len(rows) == 0:
            return np.zeros((0, 2)), np.zeros(0)
        strength = response[rows, cols]
        order = np.argsort(-strength)[: self.candidates]
        keep = strength[order] >= self.relative_threshold * strength[order[0]]
        order = order[keep]
        return np.column_stack([cols[order], rows[order]]).astype(np.float64), strength[order]

    def _determinant(self, gray: np.ndarray) -> np.ndarray:
        g = np.asarray(gray, np.float64)
        ixx = ndimage.gaussian_filter(g, self.sigma, order=(0, 2))
        iyy = ndimage.gaussian_filter(g, self.sigma, order=(2, 0))
        ixy = ndimage.gaussian_filter(g, self.sigma, order=(1, 1))
        return ixx * iyy - ixy**2

    def centre(self, image: np.ndarray) -> np.ndarray:
        """The board's centre corner ``(col, row)``, sub-pixel, in an RGB ``(H, W, 3)`` or grey ``(H, W)``
        image; :class:`BoardNotFound` if no saddle has ``min_pairs`` symmetric pairs about it."""
        gray = _gray(image)
        points, _ = self.saddles(gray)
        best, best_pairs = None, 0
        for i, c in enumerate(points):
            others = np.delete(points, i, axis=0)
            pairs = self._symmetric_pairs(c, others)
            if pairs > best_pairs:
                best, best_pairs = c, pairs
        if best is None or best_pairs < self.min_pairs:
            raise BoardNotFound(
                f"no checkerboard centre: the best of {len(points)} corner candidates has {best_pairs} "
                f"symmetric neighbour pairs, need {self.min_pairs} (is the whole 4 × 4 board in view, flat "
                "to the camera and lit without glare?)"
            )
        return self._refine(gray, best)

    def _symmetric_pairs(self, c: np.ndarray, others: np.ndarray) -> int:
        """Disjoint pairs ``(a, b)`` among ``others`` whose midpoint is ``c`` (within the tolerance)."""
        used: set[int] = set()
        pairs = 0
        for i in range(len(others)):
            if i in used:
                continue
            mirror = 2 * c - others[i]
            half = np.linalg.norm(others[i] - c)
            if half < 2 * self.sigma:
                continue
            gaps = np.linalg.norm(others - mirror, axis=1)
            gaps[list(used | {i})] = np.inf
            j = int(np.argmin(gaps))
            if gaps[j] <= self.tolerance * half:
                used |= {i, j}
                pairs += 1
        return pairs

    def _refine(self, gray: np.ndarray, point: np.ndarray) -> np.ndarray:
        """The saddle's stationary point ``x = −H⁻¹ g`` of the smoothed image, iterated a few times."""
        smooth = [
            ndimage.gaussian_filter(gray, self.sigma, order=o)
            for o in ((0, 1), (1, 0), (0, 2), (2, 0), (1, 1))
        ]
        p = point.astype(np.float64)
        for _ in range(5):
            gx, gy, gxx, gyy, gxy = (
                float(ndimage.map_coordinates(s, [[p[1]], [p[0]]], order=1)[0]) for s in smooth
            )
            hessian = np.array([[gxx, gxy], [gxy, gyy]])
            if abs(np.linalg.det(hessian)) < 1e-12:
                break
            step = -np.linalg.solve(hessian, [gx, gy])
            if np.linalg.norm(step) > 2 * self.sigma:  # not a saddle's basin: keep the pixel
                break
            p = p + step
            if np.linalg.norm(step) < 1e-3:
                break
        return p


def _gray(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] in (3, 4):
        return image[..., :3].astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    if image.ndim == 2:
        return image.astype(np.float64)
    raise ValueError(f"need an (H, W) or (H, W, 3) image, got shape {image.shape}")
