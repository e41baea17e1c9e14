"""What every policy looks like to the environment loop: observation in, discrete action out."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

PUSH, GRASP = 0, 1


@dataclass(frozen=True)
class Action:
    """One primitive: ``primitive`` 0 = push, 1 = grasp; ``rotation`` k means angle k·360°/R."""

    primitive: int
    rotation: int
    row: int
    col: int

    def as_array(self) -> np.ndarray:
        return np.array([self.primitive, self.rotation, self.row, self.col], dtype=np.int64)

    @classmethod
    def from_array(cls, action: np.ndarray) -> Action:
        p, k, r, c = (int(v) for v in np.asarray(action).reshape(4))
        return cls(p, k, r, c)


class Policy(Protocol):
    name: str

    def act(self, obs: dict[str, np.ndarray], rng: np.random.Generator) -> Action: ...


def rotation_directions(num_rotations: int) -> np.ndarray:
    """Unit world directions (cos θ, sin θ) for θ = k·2π/R, k = 0..R−1, shape (R, 2)."""
    angles = np.arange(num_rotations) * (2 * np.pi / num_rotations)
    return np.stack([np.cos(angles), np.sin(angles)], axis=1)
