"""Episode statistics and VPG's evaluation formulas (Zeng et al. 2018, ``plot.py`` / Sec. VI).

* completion = trials that cleared the table / trials;
* grasp success = mean over trials of (successful grasps / grasp attempts);
* action efficiency = mean over trials of (objects / actions).

All three are percentages 0–100. A trial with no grasp attempt counts 0 % grasp success.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class EpisodeStats:
    """Counts for one episode (one trial)."""

    scene: str = ""
    objects: int = 0
    actions: int = 0
    grasp_attempts: int = 0
    grasp_successes: int = 0
    pushes: int = 0
    cleared: bool = False
    sim_faults: int = 0
    sim_seconds: float = 0.0
    wall_seconds: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)


def completion(episodes: list[EpisodeStats]) -> float:
    if not episodes:
        return 0.0
    return 100.0 * float(np.mean([e.cleared for e in episodes]))


def grasp_success(episodes: list[EpisodeStats]) -> float:
    if not episodes:
        return 0.0
    rates = [e.grasp_successes / e.grasp_attempts if e.grasp_attempts else 0.0 for e in episodes]
    return 100.0 * float(np.mean(rates))


def action_efficiency(episodes: list[EpisodeStats]) -> float:
    if not episodes:
        return 0.0
    rates = [min(e.objects, e.actions) / e.actions if e.actions else 0.0 for e in episodes]
    return 100.0 * float(np.mean(rates))


def summarize(episodes: list[EpisodeStats]) -> dict[str, float]:
    """The three headline figures, in percent."""
    return {
        "completion": completion(episodes),
        "grasp_success": grasp_success(episodes),
        "action_efficiency": action_efficiency(episodes),
    }
