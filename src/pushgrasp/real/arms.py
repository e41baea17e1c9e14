"""The arms by name: ``pushgrasp real … --arm NAME`` builds one from here."""

from __future__ import annotations

from typing import Any

from pushgrasp.real.arm import Arm, URArm
from pushgrasp.real.jaka import JakaArm
from pushgrasp.real.safety import SafetyLimits

__all__ = ["ARMS", "make_arm"]

ARMS: dict[str, type[Arm]] = {"ur": URArm, "jaka": JakaArm}
"""Each arm's driver class; its ``driver_arg`` names the keyword that takes its SDK (or a fake of it)."""


def make_arm(name: str, robot_ip: str, limits: SafetyLimits, driver: Any = None, **options: Any) -> Arm:
    """The arm ``name`` at ``robot_ip``; ``driver``: its SDK or a fake (``None``: import the real one)."""
    if name not in ARMS:
        raise ValueError(f"unknown arm {name!r}; expected one of {sorted(ARMS)}")
    cls = ARMS[name]
    return cls(robot_ip, limits, **options, **{cls.driver_arg: driver})
