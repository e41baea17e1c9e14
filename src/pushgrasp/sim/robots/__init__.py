"""Robots by name: ``make_robot("floating")`` or ``make_robot("ur5")``, then ``robot.load(client, workspace)``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pushgrasp.sim.robots.base import Robot
from pushgrasp.sim.robots.floating import FloatingGripper
from pushgrasp.sim.robots.gripper import DEFAULT_GRIPPER, GripperSpec
from pushgrasp.sim.robots.ur5 import UR5

ROBOTS: dict[str, Callable[..., Robot]] = {
    "floating": FloatingGripper,
    "ur5": UR5,
}
"""Factories by name; each takes keyword options and returns an unloaded robot."""


def make_robot(name: str, **kwargs: Any) -> Robot:
    """A new, unloaded robot registered as ``name``."""
    try:
        factory = ROBOTS[name]
    except KeyError:
        raise ValueError(f"unknown robot {name!r}; known robots: {', '.join(sorted(ROBOTS))}") from None
    return factory(**kwargs)


__all__ = ["DEFAULT_GRIPPER", "ROBOTS", "UR5", "FloatingGripper", "GripperSpec", "Robot", "make_robot"]
