"""VPG test-case files: the Euler convention, parsing, errors, saving, and the 11 published cases."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pybullet
import pytest

from pushgrasp.sim.objects import get_object_set
from pushgrasp.sim.testcases import (
    TestCaseError,
    TestCaseObject,
    euler_xyz_to_quaternion,
    load_test_case,
    quaternion_to_euler_xyz,
    quaternion_to_matrix,
    save_test_case,
    vpg_test_case_paths,
)

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
VPG_CASES = SHARED / "reference" / "vpg" / "test-cases"
BLOCK_NAMES = set(get_object_set("blocks").names)
GOOD = "4.obj 0.5 0.5 0.5 -0.5 0.0 0.026 0.1 0.2 0.3"


def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def pybullet_matrix(q) -> np.ndarray:
    return np.asarray(pybullet.getMatrixFromQuaternion(q)).reshape(3, 3)


# --------------------------------------------------------------------------- Euler convention


def test_euler_xyz_is_rx_ry_rz():
    rng = np.random.default_rng(0)
    for rxa, rya, rza in rng.uniform(-math.pi, math.pi, size=(50, 3)):
        q = euler_xyz_to_quaternion(rxa, rya, rza)
        assert np.linalg.norm(q) == pytest.approx(1.0)
        expected = rx(rxa) @ ry(rya) @ rz(rza)
        np.testing.assert_allclose(pybullet_matrix(q), expected, atol=1e-12)
        np.testing.assert_allclose(quaternion_to_matrix(q), expected, atol=1e-12)


def test_euler_xyz_differs_from_pybullets_convention():
    angles = (0.3, -0.7, 1.1)
    ours = pybullet_matrix(euler_xyz_to_quaternion(*angles))
    theirs = pybullet_matrix(pybullet.getQuaternionFromEuler(angles))  # Rz·Ry·Rx
    np.testing.assert_allclose(theirs, rz(1.1) @ ry(-0.7) @ rx(0.3), atol=1e-12)
    assert not np.allclose(ours, theirs, atol=1e-3)


@pytest.mark.parametrize(
    "angles", [(0.3, -0.7, 1.1), (-1.57, 0.85, -1.57), (0.2, math.pi / 2, -0.4), (1.0, -math.pi / 2, 0.5)]
)
def test_quaternion_to_euler_xyz_inverts(angles):
    q = euler_xyz_to_quaternion(*angles)
    back = quaternion_to_euler_xyz(q)
    np.testing.assert_allclose(pybullet_matrix(euler_xyz_to_quaternion(*back)), pybullet_matrix(q), atol=1e-9)


# --------------------------------------------------------------------------- parsing


def write(tmp_path: Path, text: str, name: str = "case.txt") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_load_accepts_blank_lines_comments_and_any_count(tmp_path):
    text = "# a comment\n\n" + GOOD + "\n" + GOOD.replace("-0.5 0.0", "-0.4 0.1") + "  # trailing\n\n"
    objects = load_test_case(write(tmp_path, text), BLOCK_NAMES)
    assert len(objects) == 2
    first = objects[0]
    assert first.mesh == "4.obj" and first.rgb == (0.5, 0.5, 0.5)
    assert first.position == (-0.5, 0.0, 0.026) and first.euler_xyz == (0.1, 0.2, 0.3)
    assert first.orientation == euler_xyz_to_quaternion(0.1, 0.2, 0.3)
    assert first.rgba == (0.5, 0.5, 0.5, 1.0)
    assert len(load_test_case(write(tmp_path, GOOD + "\n"), None)) == 1


def test_load_skips_objects_outside_the_workspace(tmp_path):
    lines = [
        GOOD,
        "4.obj 0.5 0.5 0.5 -0.5 0.0 -686.0 0 0 0",  # parked below the table
        "4.obj 0.5 0.5 0.5 -0.5 0.0 -1000 0 0 0",
        "4.obj 0.5 0.5 0.5 -0.9 0.1 0.026 0 0 0",  # beside the workspace in x
        "4.obj 0.5 0.5 0.5 -0.5 0.3 0.026 0 0 0",  # beyond it in y
    ]
    objects = load_test_case(write(tmp_path, "\n".join(lines)), BLOCK_NAMES)
    assert [o.position for o in objects] == [(-0.5, 0.0, 0.026)]


@pytest.mark.parametrize(
    ("line", "fragment"),
    [
        ("4.obj 0.5 0.5 0.5 -0.5 0.0 0.026 0.1 0.2", "expected 10 fields"),
        (GOOD + " 7", "expected 10 fields"),
        ("4.obj 0.5 0.5 0.5 -0.5 zero 0.026 0.1 0.2 0.3", "not a number"),
        ("4.obj 0.5 0.5 0.5 -0.5 nan 0.026 0.1 0.2 0.3", "not finite"),
        ("5.obj 0.5 0.5 0.5 -0.5 0.0 0.026 0.1 0.2 0.3", "unknown mesh"),
        ("4.obj 1.5 0.5 0.5 -0.5 0.0 0.026 0.1 0.2 0.3", "colour"),
        ("4.obj 0.5 -0.1 0.5 -0.5 0.0 0.026 0.1 0.2 0.3", "colour"),
    ],
)
def test_load_errors_name_file_and_line(tmp_path, line, fragment):
    path = write(tmp_path, f"# header\n{GOOD}\n\n{line}\n")
    with pytest.raises(TestCaseError) as info:
        load_test_case(path, BLOCK_NAMES)
    message = str(info.value)
    assert f"{path}:4:" in message and fragment in message
    assert isinstance(info.value, ValueError)


def test_load_missing_and_empty_files(tmp_path):
    missing = tmp_path / "nope.txt"
    with pytest.raises(TestCaseError, match=r"nope\.txt.*not found"):
        load_test_case(missing)
    with pytest.raises(TestCaseError, match="no objects"):
        load_test_case(write(tmp_path, "# nothing\n\n"))


# --------------------------------------------------------------------------- saving


def test_save_load_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(3)
    objects = [
        TestCaseObject(
            mesh=name,
            rgb=tuple(float(c) for c in rng.uniform(0, 1, 3)),
            position=(
                float(rng.uniform(-0.7, -0.3)),
                float(rng.uniform(-0.2, 0.2)),
                float(rng.uniform(0, 0.1)),
            ),
            euler_xyz=tuple(float(a) for a in rng.uniform(-math.pi, math.pi, 3)),
        )
        for name in ["0.obj", "1.obj", "8.obj"]
    ]
    path = tmp_path / "saved.txt"
    path.write_text("old contents\n")
    save_test_case(path, objects)
    assert load_test_case(path, BLOCK_NAMES) == objects
    assert sorted(p.name for p in tmp_path.iterdir()) == ["saved.txt"]  # no temp file left behind


def test_save_rejects_bad_objects_and_leaves_file_alone(tmp_path):
    path = write(tmp_path, GOOD + "\n", "keep.txt")
    bad = TestCaseObject(mesh="a b.obj", rgb=(0.1, 0.2, 0.3), position=(0, 0, 0), euler_xyz=(0, 0, 0))
    with pytest.raises(ValueError, match="mesh name"):
        save_test_case(path, [bad])
    with pytest.raises(ValueError, match="colour"):
        save_test_case(path, [TestCaseObject("4.obj", (2.0, 0, 0), (0, 0, 0), (0, 0, 0))])
    with pytest.raises(ValueError, match="at least one"):
        save_test_case(path, [])
    assert path.read_text() == GOOD + "\n"


# --------------------------------------------------------------------------- VPG's published cases


def test_packaged_cases_are_vpgs():
    packaged = vpg_test_case_paths()
    assert [p.name for p in packaged] == [f"test-10-obj-{i:02d}.txt" for i in range(11)]
    if VPG_CASES.is_dir():
        for path in packaged:
            assert path.read_bytes() == (VPG_CASES / path.name).read_bytes()


def test_vpg_cases_parse():
    source = VPG_CASES if VPG_CASES.is_dir() else vpg_test_case_paths()[0].parent
    counts = []
    for path in sorted(source.glob("test-10-obj-*.txt")):
        objects = load_test_case(path, BLOCK_NAMES)
        assert all(o.position[2] < 0.1 for o in objects)
        counts.append(len(objects))
    assert len(counts) == 11
    assert sum(counts) == 52  # of 110 lines, 58 are parked or beside the workspace
