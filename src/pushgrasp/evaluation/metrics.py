"""VPG's evaluation rules, beside this project's (which live with the episode counts in
:mod:`pushgrasp.agents.rollout`: ``completion``, ``grasp_success``, ``action_efficiency``, means over *all*
trials).

**VPG's rules** (:func:`vpg_trial`, :func:`summarize_vpg`), as VPG's ``evaluate.py`` computes them (Zeng et
al. 2018, andyzeng/visual-pushing-grasping) on the trials that ``main.py`` delimits:

* a trial ends when the table is empty or when VPG's no-change counters say so: ``main.py`` keeps one
  counter per primitive, adds 1 after an action of that primitive that changed nothing (VPG's change
  detector: a successful grasp, or enough depth pixels moved) and sets it to 0 after one that changed
  the scene, and resets the scene once push counter + grasp counter > 10. It tests the counters at the
  start of an iteration *before* counting the previous action, so one more action runs after the sum
  passes 10 (12 actions in a row that change nothing end a trial);
* a trial is *complete* when at least N objects were grasped in it, N = the objects the scene started
  with (VPG's ``--num_obj_complete``), so a table cleared partly by pushing objects off it is not complete;
* completion = complete trials / trials;
* grasp success = mean over *complete* trials of successes / attempts;
* action efficiency = mean over *complete* trials of N / actions.

Both VPG means are ``None`` when no trial is complete (VPG prints ``nan``). Our trials also stop at the
protocol's action budget, which VPG's test runs did not have; a trial cut there is simply not complete.
VPG also counts a trial's last action once more, against the next trial's first scene (the counters have
just been reset, and that comparison nearly always sees a change); that quirk is not reproduced.

**Push-then-grasp success** (:func:`push_then_grasp`), VPG's secondary metric (its Fig. 4, dotted): of
the grasps whose previous action in the same trial was a push, the percent that succeeded, pooled over the
trials' grasps as VPG's ``plot.py`` pools them; the training curve of the same is
:func:`pushgrasp.evaluation.plots.grasp_after_push_mask`'s.

To replay the no-change rule a trial carries :attr:`EpisodeStats.outcomes`, one letter per action
(:data:`~pushgrasp.agents.rollout.OUTCOME_CODES`). A trial without it (built by hand, or by the training loop) is taken to have never
met the no-change rule.

All figures are percentages 0–100.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from pushgrasp.agents.rollout import (
    OUTCOME_CODES,
    EpisodeStats,
    action_efficiency,
    completion,
    grasp_success,
    outcome_code,
    summarize,
)
from pushgrasp.runs.vpg_session import VPGSession, vpg_reward

VPG_NO_CHANGE_LIMIT = 10
"""VPG's ``main.py`` resets the scene once push + grasp no-change counters exceed this."""

__all__ = [
    "OUTCOME_CODES",
    "VPG_NO_CHANGE_LIMIT",
    "EpisodeStats",
    "VPGTrial",
    "action_efficiency",
    "completion",
    "grasp_success",
    "outcome_code",
    "push_then_grasp",
    "summarize",
    "summarize_vpg",
    "vpg_action_efficiency",
    "vpg_completion",
    "vpg_grasp_success",
    "vpg_session",
    "vpg_trial",
    "vpg_trials",
]


# ------------------------------------------------------------------------------------------ VPG's rules


@dataclass(frozen=True)
class VPGTrial:
    """One of our trials as VPG's ``main.py`` would have delimited it and ``evaluate.py`` judged it."""

    objects: int
    """N: objects to grasp for the trial to be complete."""
    actions: int
    """Actions VPG would have run (ours, or fewer when its no-change rule ends the trial first)."""
    grasp_attempts: int
    grasp_successes: int
    stopped: bool
    """VPG's no-change rule ended the trial before ours ended."""

    @property
    def complete(self) -> bool:
        # N >= 1: VPG's formulas divide by the grasp attempts, which a 0-object trial has none of
        return self.objects >= 1 and self.grasp_successes >= self.objects

    @property
    def grasp_rate(self) -> float:
        return self.grasp_successes / self.grasp_attempts if self.grasp_attempts else 0.0

    @property
    def efficiency(self) -> float:
        return self.objects / self.actions if self.actions else 0.0


def vpg_trial(episode: EpisodeStats) -> VPGTrial:
    """``episode`` cut where VPG's no-change rule would have ended it (module docstring)."""
    codes = episode.outcomes
    if not codes:  # nothing to replay: the totals as they are
        return VPGTrial(
            int(episode.objects),
            int(episode.actions),
            int(episode.grasp_attempts),
            int(episode.grasp_successes),
            stopped=False,
        )
    if len(codes) != episode.actions or not set(codes) <= set(OUTCOME_CODES):
        raise ValueError(
            f"trial {episode.scene!r}: outcomes {codes!r} must be {episode.actions} letters of "
            f"{''.join(OUTCOME_CODES)}"
        )
    no_change = {"push": 0, "grasp": 0}
    length = len(codes)
    for k, code in enumerate(codes, start=1):
        counter = "grasp" if code in "GFf" else "push"
        no_change[counter] = 0 if code.isupper() else no_change[counter] + 1
        if no_change["push"] + no_change["grasp"] > VPG_NO_CHANGE_LIMIT:
            length = min(length, k + 1)  # VPG tests before counting the latest action: one more runs
            break
    kept = codes[:length]
    return VPGTrial(
        objects=int(episode.objects),
        actions=length,
        grasp_attempts=sum(c in "GFf" for c in kept),
        grasp_successes=kept.count("G"),
        stopped=length < len(codes),
    )


def vpg_trials(episodes: Sequence[EpisodeStats]) -> list[VPGTrial]:
    return [vpg_trial(e) for e in episodes]


def vpg_completion(episodes: Sequence[EpisodeStats]) -> float:
    """VPG's completion: trials with at least N objects grasped / trials, in percent (0 for none)."""
    if not episodes:
        return 0.0
    return 100.0 * float(np.mean([t.complete for t in vpg_trials(episodes)]))


def vpg_grasp_success(episodes: Sequence[EpisodeStats]) -> float | None:
    """VPG's grasp success: mean of successes / attempts over complete trials (``None``: none complete)."""
    rates = [t.grasp_rate for t in vpg_trials(episodes) if t.complete]
    return 100.0 * float(np.mean(rates)) if rates else None


def vpg_action_efficiency(episodes: Sequence[EpisodeStats]) -> float | None:
    """VPG's action efficiency: mean of N / actions over complete trials (``None``: none complete)."""
    rates = [t.efficiency for t in vpg_trials(episodes) if t.complete]
    return 100.0 * float(np.mean(rates)) if rates else None


def summarize_vpg(episodes: Sequence[EpisodeStats]) -> dict[str, float | None]:
    """The three figures under VPG's rules, in percent, keyed as in the result JSON."""
    return {
        "vpg_completion": vpg_completion(episodes),
        "vpg_grasp_success": vpg_grasp_success(episodes),
        "vpg_action_efficiency": vpg_action_efficiency(episodes),
    }


def vpg_session(episodes: Sequence[EpisodeStats]) -> VPGSession:
    """``episodes`` as the session VPG's ``main.py`` would have logged (:mod:`pushgrasp.runs.vpg_session`):
    each trial cut where its no-change rule would have reset the scene (:func:`vpg_trial`), so VPG's
    ``evaluate.py`` on the logs prints :func:`summarize_vpg`'s figures. Every episode must carry its
    ``executed`` actions and ``outcomes``."""
    actions: list[tuple[int, int, int, int]] = []
    rewards: list[float] = []
    clearance: list[int] = []
    for episode in episodes:
        if len(episode.executed) != episode.actions or len(episode.outcomes) != episode.actions:
            raise ValueError(
                f"trial {episode.scene!r}: VPG's logs need each of its {episode.actions} actions and outcomes, "
                f"got {len(episode.executed)} actions and {len(episode.outcomes)} outcomes"
            )
        kept = vpg_trial(episode).actions
        for action, code in zip(episode.executed[:kept], episode.outcomes[:kept], strict=True):
            # the letter is outcome_code's: upper case where VPG's change detector fires, G a held grasp
            grasped, changed = code == "G", code.isupper()
            if outcome_code(action[0], grasped, changed) != code:
                raise ValueError(
                    f"trial {episode.scene!r}: action {action} does not match its outcome {code!r}"
                )
            rewards.append(vpg_reward(action[0], grasped, changed))
            actions.append(action)
        clearance.append(len(actions))
    return VPGSession(np.array(actions).reshape(-1, 4), np.array(rewards), np.array(clearance))


def push_then_grasp(episodes: Sequence[EpisodeStats]) -> tuple[float | None, int]:
    """VPG's push-then-grasp success: (percent of the grasps right after a push of the same trial that
    succeeded, how many such grasps); ``None`` with none. Read from each trial's ``outcomes``."""
    grasps = successes = 0
    for episode in episodes:
        codes = episode.outcomes
        for before, code in pairwise(codes):
            if before in "Pp" and code in "GFf":
                grasps += 1
                successes += code == "G"
    return (100.0 * successes / grasps if grasps else None), grasps
