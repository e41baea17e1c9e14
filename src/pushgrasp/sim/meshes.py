"""Wavefront .obj meshes as data: their vertices, checked, and the rotations that place them (pure numpy).

A mesh a user hands over (``--mesh-dir``) is checked here before any simulator sees it, so a bad file is
named with what is wrong instead of surfacing as a PyBullet error or an invisible object."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["matrix_to_quaternion", "read_obj_vertices", "rotation_matrix"]


def read_obj_vertices(path: str | Path, check: bool = False) -> np.ndarray:
    """All ``v x y z`` vertices of a Wavefront .obj file, shape (N, 3), in file units. ``ValueError`` naming
    the file for a ``v`` line (``check``: or ``f`` line) that does not parse; ``check``: for no vertices,
    no faces, a face naming a vertex the file lacks, or no extent along an axis."""
    vertices: list[list[float]] = []
    refs: list[int] = []  # with check: the vertex numbers the faces name (0 for a face of under 3)
    with open(path, encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(map(str.rstrip, f), start=1):
            try:
                if line.startswith("v "):
                    x, y, z = map(float, line.split()[1:4])
                    vertices.append([x, y, z])
                elif check and line.startswith("f "):
                    face = [int(ref.split("/")[0]) for ref in line.split()[1:]]
                    refs += face if len(face) >= 3 else [0]
            except ValueError:
                raise ValueError(f"mesh {str(path)!r} line {number}: cannot parse {line[:50]!r}") from None
    points = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    if check:
        extent = np.ptp(points, axis=0) if len(points) else np.zeros(3)
        bad_faces = [r for r in refs if r == 0 or abs(r) > len(points)]
        for wrong, what in (
            (not len(points), "it has no vertices ('v x y z' lines)"),
            (not refs, "it has no faces ('f' lines)"),
            (bool(bad_faces), f"a face has under 3 vertices or names one beyond its {len(points)}"),
            (not np.isfinite(points).all(), "a vertex is not finite"),
            (extent.min() <= 0, f"it has zero extent along {'xyz'[int(np.argmin(extent))]}"),
        ):
            if wrong:
                raise ValueError(f"mesh {str(path)!r} is not a usable .obj: {what}")
    return points


def rotation_matrix(q: Sequence[float]) -> np.ndarray:
    """The 3×3 rotation of quaternion ``q`` = (x, y, z, w)."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(m: Sequence[Sequence[float]]) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of rotation matrix ``m``."""
    x, y, z, w = Rotation.from_matrix(np.asarray(m, dtype=np.float64)).as_quat()
    return (float(x), float(y), float(z), float(w))
