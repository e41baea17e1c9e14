"""Argument checks shared by every floor: each raises ``ValueError`` naming the argument, the value given
and what was expected, before any work starts (and :func:`positive_int_arg` the argparse form of it); and
:func:`config_from_args`, a command's parsed options into its config."""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Collection
from pathlib import PurePath
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")


def is_int(value: Any) -> bool:
    """A Python or numpy integer, not a bool."""
    return not isinstance(value, bool) and isinstance(value, int | np.integer)


def is_number(value: Any) -> bool:
    """A finite real number (Python or numpy), not a bool."""
    real = isinstance(value, int | float | np.floating | np.integer) and not isinstance(value, bool)
    return real and math.isfinite(value)


def finite(name: str, value: Any, low: float | None = None, high: float | None = None) -> None:
    """``value`` is a finite real number within ``[low, high]`` (either end open when ``None``)."""
    ok = is_number(value)
    if ok and low is not None:
        ok = value >= low
    if ok and high is not None:
        ok = value <= high
    if not ok:
        lo = "-inf" if low is None else low
        hi = "inf" if high is None else high
        raise ValueError(f"{name} must be a finite number in [{lo}, {hi}], got {value!r}")


def positive(name: str, value: Any) -> None:
    """``value`` is a finite number > 0."""
    finite(name, value, 0.0)
    if value <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")


def one_of(name: str, value: Any, choices: Collection[Any]) -> None:
    """``value`` is one of ``choices`` (the message shows them as given: a registry's tuple, a sorted list)."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")


def int_at_least(name: str, value: Any, low: int, high: int | None = None) -> int:
    """``value`` is an integer in ``[low, high]``; returned as a Python ``int``."""
    if not is_int(value) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    if high is not None and value > high:
        raise ValueError(f"{name} must be at most {high}, got {value}")
    return int(value)


def _int_arg(text: str, low: int, expected: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
    return value


def positive_int_arg(text: str) -> int:
    """argparse ``type=`` for a count of 1 or more."""
    return _int_arg(text, 1, "a positive integer")


def seed_arg(text: str) -> int:
    """argparse ``type=`` for a random seed (an integer >= 0)."""
    return _int_arg(text, 0, "an integer seed >= 0")


def add_overrides_argument(parser: argparse.ArgumentParser, help: str) -> None:
    """``--set KEY=VALUE ...`` (repeatable) into ``args.overrides``: training-config overrides, checked when
    the config is built (``pushgrasp.config.presets.apply_overrides``)."""
    parser.add_argument(
        "--set", dest="overrides", nargs="+", action="extend", default=[], metavar="KEY=VALUE", help=help
    )


def config_from_args(cls: type[T], args: argparse.Namespace, **given: Any) -> T:
    """The dataclass ``cls`` from the parsed ``args`` whose names are its fields, ``given`` over them, each path
    as text (as configs keep it): a command's options named as its config's fields are not listed twice."""
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]
    values = {f.name: getattr(args, f.name) for f in fields if hasattr(args, f.name)}
    values.update(given)
    return cls(**{name: str(v) if isinstance(v, PurePath) else v for name, v in values.items()})
