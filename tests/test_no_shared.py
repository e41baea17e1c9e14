"""No test reads a ``shared`` folder beside the repository: a user's clone has none, so such a test fails
there (or checks less) although the package ships VPG's blocks and test cases itself
(``pushgrasp.sim.objects.BLOCKS_DIR``, ``pushgrasp.sim.testcases.VPG_TEST_CASES_DIR``).

The scan parses every ``tests/**/*.py`` and reports a string that names a ``shared`` path component where it is
used as a path: an operand of ``/`` (``Path(...).parent / "shared"``), an argument of ``Path``, ``PurePath``,
``os.path.join`` or ``joinpath``, or a literal path without spaces that climbs out with ``..`` (as in the
string ``../shared/reference``). Messages and docstrings that merely mention the folder are not references.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path, PurePosixPath

TESTS = Path(__file__).resolve().parent

_CLIMB_OUT = re.compile(r"(^|[/\\])\.\.[/\\](\.\.[/\\])*shared([/\\]|$)")
_PATH_CALLS = {"Path", "PurePath", "PurePosixPath", "join", "joinpath"}

PENDING: dict[str, str] = {
    # Tests that compare the package's copies with VPG's originals when the folder is there, and skip or
    # fall back to the packaged copies when it is not (a user's clone); remove an entry with its reference
    # (test_pending_entries_still_need_their_exemption says when).
    "sim/test_primitives.py": "grasps VPG's original block meshes from it (skipped when absent)",
    "sim/test_scenes.py": "takes VPG's test cases from it when present, else the packaged ones",
    "sim/test_testcases.py": "compares the packaged test cases with VPG's when present",
    "sim/test_objects.py": "compares the packaged blocks with VPG's when present",
}
"""Known references, by path under ``tests/``, with what each does."""


def _names_shared(value: str) -> bool:
    return "shared" in PurePosixPath(value.replace("\\", "/")).parts


def _call_name(node: ast.Call) -> str:
    func = node.func
    return func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")


def shared_references(source: str) -> list[tuple[int, str]]:
    """``(line, string)`` of each reference to a ``shared`` directory in the Python ``source``."""
    tree = ast.parse(source)
    found: set[tuple[int, str]] = set()

    def strings(node: ast.AST) -> list[ast.Constant]:
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            return [node]
        if isinstance(node, ast.JoinedStr):  # an f-string: its literal parts
            return [v for v in node.values if isinstance(v, ast.Constant) and isinstance(v.value, str)]
        return []

    for node in ast.walk(tree):
        candidates: list[ast.Constant] = []
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
            candidates = [*strings(node.left), *strings(node.right)]
        elif isinstance(node, ast.Call) and _call_name(node) in _PATH_CALLS:
            candidates = [c for arg in node.args for c in strings(arg)]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if not any(ch.isspace() for ch in node.value) and _CLIMB_OUT.search(node.value):
                found.add((node.lineno, node.value))
        found.update((c.lineno, c.value) for c in candidates if _names_shared(c.value))
    return sorted(found)


def _scan() -> dict[str, list[tuple[int, str]]]:
    hits = {}
    for path in sorted(TESTS.rglob("*.py")):
        references = shared_references(path.read_text(encoding="utf-8"))
        if references:
            hits[path.relative_to(TESTS).as_posix()] = references
    return hits


def test_no_test_reads_a_shared_folder_outside_the_repository():
    offenders = {path: refs for path, refs in _scan().items() if path not in PENDING}
    listing = "\n".join(
        f"tests/{path}:{line}: {text!r}" for path, refs in offenders.items() for line, text in refs
    )
    assert not offenders, f"tests that read a `shared` folder outside the repository:\n{listing}"


def test_pending_entries_still_need_their_exemption():
    stale = sorted(set(PENDING) - set(_scan()))
    assert not stale, f"no longer reference a `shared` folder: remove them from PENDING: {stale}"


def test_the_scan_finds_each_form_and_passes_the_package_data():
    up = ".."  # the expected strings below are built, so that this file does not reference the folder itself
    forms = {
        'SHARED = Path(__file__).resolve().parents[2].parent / "shared"': [(1, "shared")],
        'CASES = ROOT / "shared/reference/vpg/test-cases"': [(1, "shared/reference/vpg/test-cases")],
        'CASES = Path("../shared/reference/vpg")': [(1, f"{up}/shared/reference/vpg")],
        'CASES = os.path.join(ROOT, "..", "shared")': [(1, "shared")],
        'shutil.copy("../../shared/x.txt", tmp)': [(1, f"{up}/{up}/shared/x.txt")],
        'BLOCKS = HERE.parent.parent.joinpath("shared", "blocks")': [(1, "shared")],
        'f = f"{ROOT}/../shared/cases"': [(1, f"/{up}/shared/cases")],
        # not references: the package's data, a message, a word in other names
        "from pushgrasp.sim.testcases import VPG_TEST_CASES_DIR": [],
        'assert ok, "the package must not read ../shared at run time"': [],
        'SHARED_HELPERS = ROOT / "shared_helpers" / "sharedness"': [],
    }
    for source, expected in forms.items():
        assert shared_references(source) == expected, source


def test_the_scan_would_have_caught_the_compare_test():
    """The form ``tests/evaluation/test_compare.py`` used to take VPG's test case from."""
    source = (
        'SHARED = Path(__file__).resolve().parents[2].parent / "shared"\n'
        'CASES = SHARED / "reference" / "vpg" / "test-cases"\n'
        'shutil.copy(CASES / "test-10-obj-00.txt", cases / "test-10-obj-00.txt")\n'
    )
    assert shared_references(source) == [(1, "shared")]
    assert "evaluation/test_compare.py" not in _scan()
