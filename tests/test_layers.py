"""The package's floors: every import (module- or function-level) points down or sideways, never up, no
two packages import each other, no private name crosses a module, and no module outgrows 600 lines.

Floors (docs/ARCHITECTURE.md): the simulator, perception, networks, replay and the shared pure helpers at
the bottom; agents; the training configuration; runs on disk; training; evaluation, Ray and the real robot;
the CLI.
A new top-level package must be given a floor here before it can be imported.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import pushgrasp

ROOT = Path(pushgrasp.__file__).parent
FLOORS = {
    "envs": 0,  # the Gymnasium registration: names an entry point as a string
    "checks": 1,
    "geometry": 1,
    "io": 1,
    "lazy": 1,  # lazy package exports: importlib only
    "quiet_import": 1,  # PyBullet imported without its banner: os and sys only
    "numerics": 1,
    "models": 1,
    "perception": 1,
    "replay": 1,
    "sim": 1,
    "agents": 2,
    "config": 3,  # the training configuration: sections and presets
    "runs": 4,  # runs on disk: directories, checkpoints, logs, loading, VPG's sessions
    "training": 5,
    "distributed": 6,
    "evaluation": 6,
    "real": 6,
    "study": 7,  # the one study runner: trains and evaluates (compare, the paper's study, its tables)
    "cli": 8,
    "entry": 9,  # the command's entry point: PyBullet imported quietly, then cli
    "__init__": 9,
    "__main__": 9,
}
MAX_LINES = 600


def _package(relative: Path) -> str:
    return relative.parts[0] if len(relative.parts) > 1 else relative.stem


def _imports(root: Path = ROOT) -> list[tuple[Path, int, str, list[str]]]:
    """(module, line, imported pushgrasp module, names) for every absolute and relative import."""
    found = []
    for path in sorted(root.rglob("*.py")):
        relative = path.relative_to(root)
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                if node.level:  # relative: resolve against the module's own package
                    base = list(relative.parent.parts)[: len(relative.parent.parts) - node.level + 1]
                    module = ".".join(["pushgrasp", *base, *([node.module] if node.module else [])])
                else:
                    module = node.module or ""
                if module == "pushgrasp" or module.startswith("pushgrasp."):
                    found.append((relative, node.lineno, module, [a.name for a in node.names]))
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.startswith("pushgrasp."):
                        found.append((relative, node.lineno, alias.name, []))
    return found


IMPORTS = _imports()


def test_every_package_has_a_floor() -> None:
    packages = {_package(p.relative_to(ROOT)) for p in ROOT.rglob("*.py")}
    assert packages <= set(FLOORS), (
        f"give these a floor in tests/test_layers.py: {sorted(packages - set(FLOORS))}"
    )


def test_no_import_points_up() -> None:
    upward = []
    for relative, line, module, _names in IMPORTS:
        source, target = _package(relative), module.split(".")[1] if "." in module else "__init__"
        if source != target and FLOORS[target] > FLOORS[source]:
            upward.append(
                f"{relative}:{line} ({source}, floor {FLOORS[source]}) imports {module} (floor {FLOORS[target]})"
            )
    assert not upward, "\n".join(upward)


def test_no_two_packages_import_each_other() -> None:
    edges: dict[str, set[str]] = {}
    for relative, _line, module, _names in IMPORTS:
        source, target = _package(relative), module.split(".")[1] if "." in module else "__init__"
        if source != target:
            edges.setdefault(source, set()).add(target)

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        for nxt in edges.get(start, ()):
            if nxt == goal or (nxt not in seen and reaches(nxt, goal, seen | {nxt})):
                return True
        return False

    cycles = sorted(f"{a} -> {b} -> … -> {a}" for a in edges for b in edges[a] if reaches(b, a, {b}))
    assert not cycles, "\n".join(cycles)


def test_no_private_name_crosses_a_module() -> None:
    private = [
        f"{relative}:{line} takes {[n for n in names if n.startswith('_') and not n.startswith('__')]} from {module}"
        for relative, line, module, names in IMPORTS
        if any(n.startswith("_") and not n.startswith("__") for n in names)
    ]
    assert not private, "\n".join(private)


@pytest.mark.parametrize("path", sorted(ROOT.rglob("*.py")), ids=lambda p: str(p.relative_to(ROOT)))
def test_module_size(path: Path) -> None:
    lines = path.read_text().count("\n")
    assert lines <= MAX_LINES, f"{path.relative_to(ROOT)} has {lines} lines; split it (> {MAX_LINES})"


def test_the_checker_sees_function_level_and_relative_imports(tmp_path) -> None:
    """The walk finds function-level imports too (a checker that missed them could not fail)."""
    fake = tmp_path / "pushgrasp"
    (fake / "sim").mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "sim" / "x.py").write_text(
        "def f():\n    from pushgrasp.training.loop import train\n    from ..agents import _secret\n"
    )
    found = [(str(p), m, n) for p, _l, m, n in _imports(fake)]
    assert found == [
        ("sim/x.py", "pushgrasp.training.loop", ["train"]),
        ("sim/x.py", "pushgrasp.agents", ["_secret"]),
    ]


def test_only_the_study_imports_training_and_only_to_train() -> None:
    """Reading runs, loading models, building simulators and the value probe live below training
    (``runs``, ``sim.settings``, ``agents.probe``): evaluation and the real robot import nothing of training,
    and the study runner (which trains) only its loop."""
    allowed = {"evaluation": set(), "real": set(), "study": {"pushgrasp.training.loop"}}
    found = [
        f"{relative}:{line} imports {module}"
        for relative, line, module, _names in IMPORTS
        if _package(relative) in allowed
        and module.startswith("pushgrasp.training")
        and module not in allowed[_package(relative)]
    ]
    assert not found, "\n".join(found)
