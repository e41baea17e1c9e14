"""Lazy package exports: a package's ``__getattr__`` and ``__dir__`` that import a name's module only when
the name is first asked for, so importing the package itself stays cheap.

    _EXPORTS = {"make_config": "presets", "TrainConfig": "schema"}
    __all__ = sorted(_EXPORTS)
    __getattr__, __dir__ = lazy_exports("pushgrasp.config", _EXPORTS)
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_exports(
    package: str, exports: dict[str, str], under: str | None = None
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module-level ``__getattr__`` and ``__dir__`` of ``package``: ``exports`` maps each exported name
    to the module that defines it, named relative to ``under`` (``package`` itself when ``None``)."""
    root = package if under is None else under
    names = sorted(exports)

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module '{package}' has no attribute {name!r}")
        return getattr(importlib.import_module(f"{root}.{module}"), name)

    def __dir__() -> list[str]:
        return names

    return __getattr__, __dir__
