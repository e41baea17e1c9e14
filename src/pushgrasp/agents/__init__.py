"""Policies and learning agents, by name."""

from pushgrasp.agents.heuristic import HeuristicPolicy
from pushgrasp.agents.policy import Action, Policy
from pushgrasp.agents.random_policy import RandomPolicy

POLICIES = {"heuristic": HeuristicPolicy, "random": RandomPolicy}
"""Non-learning policies by name; each is built with ``resolution=`` and ``num_rotations=``."""


def make_policy(name: str, resolution: float = 0.002, num_rotations: int = 16) -> Policy:
    if name == "heuristic":
        return HeuristicPolicy(resolution=resolution, num_rotations=num_rotations)
    if name == "random":
        return RandomPolicy(num_rotations=num_rotations)
    raise ValueError(f"unknown policy {name!r}; expected one of {sorted(POLICIES)}")


__all__ = ["POLICIES", "Action", "HeuristicPolicy", "Policy", "RandomPolicy", "make_policy"]
