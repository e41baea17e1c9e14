"""VPG's hand-designed test cases: reading and writing their text format.

One object per line, ten whitespace-separated fields::

    mesh r g b x y z rx ry rz

``mesh`` is a file name in the object set ("0.obj"), ``r g b`` a colour in [0, 1], ``x y z`` the
object's position in metres (robot base frame, table top z = 0) and ``rx ry rz`` its orientation in
radians with V-REP's convention R = Rx(rx)·Ry(ry)·Rz(rz) (intrinsic x, then y, then z). Blank lines
and ``#`` comments are allowed. VPG parks unused objects far below the table (z ≈ -686 or -1000)
and some beside it (x ≈ -0.9); objects outside the workspace are dropped on loading (with a warning when
one lies farther out than VPG's spares), and one above it (z > ``Workspace.z_max``), which VPG never writes
and no episode could clear, is refused, as is a file that leaves no object on the table.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pushgrasp.geometry.workspace import VPG_WORKSPACE, Workspace
from pushgrasp.io import atomic_write_text

logger = logging.getLogger(__name__)

NUM_FIELDS = 10
PARKED_Z = -0.1
"""Objects below this height are VPG's parked spares, not part of the case."""
VPG_TEST_CASES_DIR = Path(__file__).resolve().parent / "assets" / "blocks" / "test-cases"
"""VPG's 11 published test cases (``test-10-obj-00.txt`` .. ``-10.txt``), shipped with the package."""


def vpg_test_case_paths() -> list[Path]:
    """The packaged VPG test-case files, sorted by name."""
    return sorted(VPG_TEST_CASES_DIR.glob("*.txt"))


class TestCaseError(ValueError):
    """A malformed or missing test-case file; the message names the file and line."""

    __test__ = False  # not a pytest test class despite the name


@dataclass(frozen=True)
class TestCaseObject:
    """One object of a test case."""

    __test__ = False

    mesh: str
    """Object name in the object set, e.g. "0.obj"."""
    rgb: tuple[float, float, float]
    """Colour, each channel in [0, 1]."""
    position: tuple[float, float, float]
    """Metres, robot base frame."""
    euler_xyz: tuple[float, float, float]
    """Radians, R = Rx·Ry·Rz (V-REP)."""

    @property
    def orientation(self) -> tuple[float, float, float, float]:
        """PyBullet quaternion [x, y, z, w]."""
        return euler_xyz_to_quaternion(*self.euler_xyz)

    @property
    def rgba(self) -> tuple[float, float, float, float]:
        return (*self.rgb, 1.0)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of [x, y, z, w] quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def euler_xyz_to_quaternion(rx: float, ry: float, rz: float) -> tuple[float, float, float, float]:
    """Quaternion [x, y, z, w] of R = Rx(rx)·Ry(ry)·Rz(rz), V-REP's Euler convention.

    Not ``pybullet.getQuaternionFromEuler``, which composes the other way (Rz·Ry·Rx).
    """
    qx = np.array([math.sin(rx / 2), 0.0, 0.0, math.cos(rx / 2)])
    qy = np.array([0.0, math.sin(ry / 2), 0.0, math.cos(ry / 2)])
    qz = np.array([0.0, 0.0, math.sin(rz / 2), math.cos(rz / 2)])
    q = _qmul(_qmul(qx, qy), qz)
    q /= np.linalg.norm(q)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def quaternion_to_matrix(q: Sequence[float]) -> np.ndarray:
    """3×3 rotation matrix of a unit quaternion [x, y, z, w]."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quaternion_to_euler_xyz(q: Sequence[float]) -> tuple[float, float, float]:
    """Angles (rx, ry, rz) with R = Rx·Ry·Rz for quaternion [x, y, z, w]; inverse of the above."""
    m = quaternion_to_matrix(q)
    # R = Rx·Ry·Rz has first row (cy·cz, -cy·sz, sy) and last column (sy, -sx·cy, cx·cy).
    ry = math.asin(float(np.clip(m[0, 2], -1.0, 1.0)))
    if abs(m[0, 2]) < 1.0 - 1e-9:
        rx = math.atan2(-m[1, 2], m[2, 2])
        rz = math.atan2(-m[0, 1], m[0, 0])
    else:  # gimbal lock: only rx ± rz is defined; put it all in rx
        rx = math.atan2(m[2, 1], m[1, 1])
        rz = 0.0
    return (rx, ry, rz)


def _parse_line(path: Path, lineno: int, text: str, mesh_names: set[str] | None) -> TestCaseObject:
    fields = text.split()
    where = f"{path}:{lineno}"
    if len(fields) != NUM_FIELDS:
        raise TestCaseError(
            f"{where}: expected {NUM_FIELDS} fields 'mesh r g b x y z rx ry rz', got {len(fields)}: {text!r}"
        )
    mesh = fields[0]
    if mesh_names is not None and mesh not in mesh_names:
        raise TestCaseError(f"{where}: unknown mesh {mesh!r}; known: {sorted(mesh_names)}")
    values: list[float] = []
    for i, token in enumerate(fields[1:], start=2):
        try:
            value = float(token)
        except ValueError:
            raise TestCaseError(f"{where}: field {i} is not a number: {token!r}") from None
        if not math.isfinite(value):
            raise TestCaseError(f"{where}: field {i} is not finite: {token!r}")
        values.append(value)
    rgb = tuple(values[0:3])
    if any(not 0.0 <= c <= 1.0 for c in rgb):
        raise TestCaseError(f"{where}: colour must be in [0, 1] per channel, got {list(rgb)}")
    return TestCaseObject(mesh=mesh, rgb=rgb, position=tuple(values[3:6]), euler_xyz=tuple(values[6:9]))


SPARE_MARGIN = 0.25
"""Metres beside the workspace where VPG parks spare objects (x ≈ −0.9 against the workspace's −0.724):
skipped quietly there, with a warning farther out."""


def _distance_outside(workspace: Workspace, x: float, y: float) -> float:
    dx = max(workspace.x_min - x, 0.0, x - workspace.x_max)
    dy = max(workspace.y_min - y, 0.0, y - workspace.y_max)
    return float((dx * dx + dy * dy) ** 0.5)


def load_test_case(
    path: str | Path,
    mesh_names: set[str] | None = None,
    workspace: Workspace = VPG_WORKSPACE,
) -> list[TestCaseObject]:
    """The in-workspace objects of a VPG test-case file, in file order.

    ``mesh_names``, if given, are the allowed mesh names (an unknown one is an error). Objects
    whose (x, y) lies outside ``workspace`` or whose z < -0.1 are VPG's parked spares: skipped.
    An object above the workspace volume (z > ``workspace.z_max``) is refused with a
    :class:`TestCaseError` naming its file and line (at z = 1e9 it would stay counted and the table
    could never be cleared), and so is a file none of whose objects is inside (an empty table is not a case:
    it would count as cleared).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TestCaseError(f"{path}: test case file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TestCaseError(f"{path}: cannot read test case file: {exc}") from None
    parsed: list[tuple[int, TestCaseObject]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if line:
            obj = _parse_line(path, lineno, line, mesh_names)
            if obj.position[2] > workspace.z_max:
                raise TestCaseError(
                    f"{path}:{lineno}: object {obj.mesh!r} at z = {obj.position[2]:g} m lies above the "
                    f"workspace (z_max {workspace.z_max:g} m); a case's objects must start inside it"
                )
            parsed.append((lineno, obj))
    if not parsed:
        raise TestCaseError(f"{path}: no objects in test case file")
    kept = []
    for lineno, obj in parsed:
        x, y, z = obj.position
        if workspace.contains(x, y) and z >= PARKED_Z:
            kept.append(obj)
        elif z >= PARKED_Z and (outside := _distance_outside(workspace, x, y)) > SPARE_MARGIN:
            # VPG parks spares below the table or just beside it; this one is neither: most likely a typo
            logger.warning(
                "%s:%d: object %r at (x, y) = (%g, %g) m lies %.2f m outside the workspace: skipped",
                path, lineno, obj.mesh, x, y, outside,
            )  # fmt: skip
    if len(kept) < len(parsed):
        logger.debug("%s: skipped %d objects outside the workspace", path, len(parsed) - len(kept))
    if not kept:
        raise TestCaseError(
            f"{path}: none of its {len(parsed)} objects lies inside the workspace (x {workspace.x_min:g} … "
            f"{workspace.x_max:g}, y {workspace.y_min:g} … {workspace.y_max:g} m): a case must place at "
            "least one object on the table"
        )
    return kept


def save_test_case(path: str | Path, objects: Iterable[TestCaseObject]) -> None:
    """Write ``objects`` in VPG's format, atomically (a temp file renamed over ``path``)."""
    path = Path(path)
    lines = []
    for i, o in enumerate(objects):
        if not o.mesh or any(c.isspace() for c in o.mesh) or "#" in o.mesh:
            raise ValueError(
                f"object {i}: mesh name must be non-empty, without spaces or '#', got {o.mesh!r}"
            )
        numbers = [*o.rgb, *o.position, *o.euler_xyz]
        if len(numbers) != NUM_FIELDS - 1 or not all(math.isfinite(v) for v in numbers):
            raise ValueError(
                f"object {i}: needs 3 colour, 3 position and 3 angle finite values, got {numbers}"
            )
        if any(not 0.0 <= c <= 1.0 for c in o.rgb):
            raise ValueError(f"object {i}: colour must be in [0, 1], got {list(o.rgb)}")
        # %.18e like VPG's numpy.savetxt: enough digits to round-trip a float64 exactly
        lines.append(" ".join([o.mesh, *(f"{v:.18e}" for v in numbers)]))
    if not lines:
        raise ValueError("a test case needs at least one object")
    atomic_write_text(path, "\n".join(lines) + "\n")
