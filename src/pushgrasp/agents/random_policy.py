"""The random baseline: a random primitive and rotation at a random occupied heightmap cell.

Cells are drawn among those standing above the table (so the baseline is not dominated by grasps at
empty table); an empty heightmap falls back to any cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pushgrasp.agents.policy import Action


@dataclass
class RandomPolicy:
    num_rotations: int = 16
    occupied_height: float = 0.01
    """Metres above the table that count as an object."""
    name: str = "random"

    def act(self, obs: dict[str, np.ndarray], rng: np.random.Generator) -> Action:
        depth = obs["depth"]
        occupied = np.flatnonzero(depth.reshape(-1) > self.occupied_height)
        cell = int(rng.choice(occupied)) if len(occupied) else int(rng.integers(depth.size))
        r, c = np.unravel_index(cell, depth.shape)
        return Action(int(rng.integers(2)), int(rng.integers(self.num_rotations)), int(r), int(c))
