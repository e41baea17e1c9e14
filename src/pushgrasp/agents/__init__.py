"""Policies and learning agents, by name."""

from collections.abc import Callable

from pushgrasp.agents.heuristic import HeuristicPolicy
from pushgrasp.agents.policy import Action, Policy
from pushgrasp.agents.random_policy import RandomPolicy

POLICIES: dict[str, Callable[[float, int], Policy]] = {
    "heuristic": lambda resolution, num_rotations: HeuristicPolicy(
        resolution=resolution, num_rotations=num_rotations
    ),
    "random": lambda resolution, num_rotations: RandomPolicy(num_rotations=num_rotations),
}
"""Non-learning policies by name → a builder taking the heightmap ``resolution`` and ``num_rotations``."""


def make_policy(name: str, resolution: float = 0.002, num_rotations: int = 16) -> Policy:
    """The non-learning policy ``name`` of :data:`POLICIES`."""
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; expected one of {sorted(POLICIES)}")
    return POLICIES[name](resolution, num_rotations)


__all__ = ["POLICIES", "Action", "HeuristicPolicy", "Policy", "RandomPolicy", "make_policy"]
