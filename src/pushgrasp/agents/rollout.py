"""One episode of a policy in the work cell, counted: the runner that evaluation, the demo and the
training loop's evaluation hook share, and this project's headline figures over such episodes.

:func:`run_episode` resets the environment with the given seed and options, lets the policy act until the
table is cleared or the action budget is spent, and returns an :class:`EpisodeStats`. Per episode,
``wall_seconds`` is the time spent deciding and executing (the reset and any ``on_decision`` work, such
as pictures, are excluded), and ``outcomes`` has one letter per action, from which VPG's rules are
computed (:mod:`pushgrasp.evaluation.metrics`).

**Ours** (the headline ``completion``, ``grasp_success``, ``action_efficiency``), means over *all* trials:

* completion = trials that cleared the table by grasping / trials (a trial that pushed an object out of
  the workspace, ``info["pushed_out"]``, did not clear it, though its episode may end with nothing left);
* grasp success = mean over trials of (successful grasps / grasp attempts); a trial with no grasp attempt
  counts 0 %;
* action efficiency = mean over trials of min(objects − pushed out, actions) / actions (the blocks a
  grasp could still take, one action each: a block pushed out is neither needed nor credited).

All figures are percentages 0–100.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from pushgrasp.agents.policy import GRASP, Action, Policy

__all__ = [
    "OUTCOME_CODES",
    "EpisodeStats",
    "action_efficiency",
    "completion",
    "grasp_success",
    "outcome_code",
    "run_episode",
    "summarize",
    "trial_action_efficiency",
    "trial_grasp_success",
]

OUTCOME_CODES = {
    "P": "push that changed the scene",
    "p": "push that changed nothing",
    "G": "successful grasp",
    "F": "failed grasp that changed the scene",
    "f": "failed grasp that changed nothing",
}
"""One letter per action in :attr:`EpisodeStats.outcomes`: upper case where VPG's change detector fires."""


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
    """The table ended empty with every object grasped (none pushed out)."""
    sim_faults: int = 0
    pushed_out: int = 0
    """Objects pushed out of the workspace (taken away, not grasped)."""
    sim_seconds: float = 0.0
    wall_seconds: float = 0.0
    outcomes: str = ""
    """One :data:`OUTCOME_CODES` letter per action, in order; ``""`` when not recorded."""
    executed: list[tuple[int, int, int, int]] = field(default_factory=list)
    """(primitive, rotation, row, col) of each action, in order (VPG's action log); empty when not recorded.
    Not a key of the result JSON's trial records."""

    def as_dict(self) -> dict:
        return asdict(self)


def outcome_code(primitive: int, grasp_success: bool, scene_changed: bool) -> str:
    """The :data:`OUTCOME_CODES` letter of one action (``primitive`` 1 = grasp, else push)."""
    if primitive == 1:
        if grasp_success:
            return "G"
        return "F" if scene_changed else "f"
    return "P" if scene_changed else "p"


# ------------------------------------------------------------------------------------------ ours


def completion(episodes: list[EpisodeStats]) -> float:
    if not episodes:
        return 0.0
    return 100.0 * float(np.mean([e.cleared for e in episodes]))


def trial_grasp_success(e: EpisodeStats, scale: float = 1.0) -> float:
    """One trial's ``scale`` · successes / attempts (0 without an attempt): a fraction, or percent with 100."""
    return scale * e.grasp_successes / e.grasp_attempts if e.grasp_attempts else 0.0


def trial_action_efficiency(e: EpisodeStats, scale: float = 1.0) -> float:
    """One trial's ``scale`` · min(objects − pushed out, actions) / actions (0 without an action)."""
    return scale * min(e.objects - e.pushed_out, e.actions) / e.actions if e.actions else 0.0


def grasp_success(episodes: list[EpisodeStats]) -> float:
    if not episodes:
        return 0.0
    return 100.0 * float(np.mean([trial_grasp_success(e) for e in episodes]))


def action_efficiency(episodes: list[EpisodeStats]) -> float:
    if not episodes:
        return 0.0
    return 100.0 * float(np.mean([trial_action_efficiency(e) for e in episodes]))


def summarize(episodes: list[EpisodeStats]) -> dict[str, float]:
    """The three headline figures (ours), in percent."""
    return {
        "completion": completion(episodes),
        "grasp_success": grasp_success(episodes),
        "action_efficiency": action_efficiency(episodes),
    }


def run_episode(
    env: Any,
    policy: Policy,
    seed: int,
    options: Mapping[str, Any] | None = None,
    policy_seed: int = 0,
    scene: str = "",
    on_decision: Callable[[int, dict[str, np.ndarray], Action], None] | None = None,
    on_step: Callable[[Action, dict[str, np.ndarray], float, dict[str, Any]], None] | None = None,
) -> tuple[EpisodeStats, dict[str, np.ndarray]]:
    """Run one episode from ``env.reset(seed=seed, options=options)`` with ``policy`` (its ``reset()``, if
    it has one, is called first; it acts with ``np.random.default_rng(policy_seed)``).

    ``on_decision(step, obs, action)`` runs after each decision, before the action executes (pictures);
    ``on_step(action, next_obs, reward, info)`` after each step (progress bars, returns). Returns the
    counts and the last observation.
    """
    options = {k: list(v) if isinstance(v, list | tuple) else v for k, v in (options or {}).items()}
    obs, info = env.reset(seed=seed, options=options)
    reset_policy = getattr(policy, "reset", None)
    if callable(reset_policy):  # a policy with memory (GreedyAgentPolicy's tried actions) starts afresh
        reset_policy()
    rng = np.random.default_rng(policy_seed)
    stats = EpisodeStats(scene=scene, objects=int(info["objects_left"]))
    done = stats.objects == 0
    terminated = done
    wall = 0.0
    for step in range(env.max_actions):  # bounded: the env truncates at max_actions too
        if done:
            break
        start = time.perf_counter()
        action = policy.act(obs, rng)
        wall += time.perf_counter() - start
        if on_decision is not None:
            on_decision(step, obs, action)
        start = time.perf_counter()
        obs, reward, terminated, truncated, info = env.step(action.as_array())
        wall += time.perf_counter() - start
        stats.actions += 1
        if action.primitive == GRASP:
            stats.grasp_attempts += 1
            stats.grasp_successes += int(bool(info["grasp_success"]))
        else:
            stats.pushes += 1
        # per action, what VPG's rules need: its no-change counters and grasp outcomes (metrics.vpg_trial)
        stats.outcomes += outcome_code(
            action.primitive, bool(info["grasp_success"]), bool(info["scene_changed"])
        )
        stats.executed.append((int(action.primitive), int(action.rotation), int(action.row), int(action.col)))
        stats.pushed_out += int(info["pushed_out"])
        stats.sim_faults += int(info["sim_fault"] is not None)
        stats.sim_seconds += float(info["sim_seconds"])
        done = terminated or truncated
        if on_step is not None:
            on_step(action, obs, float(reward), info)
    stats.cleared = bool(info["success"])  # the environment's: empty, every object grasped
    stats.wall_seconds = wall
    return stats, obs
