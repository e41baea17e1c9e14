"""VPG's session layout, so VPG's own tools (``evaluate.py``, ``plot.py``) read our runs unchanged.

VPG (Zeng et al. 2018) logs a session as text files under ``transitions/``, one row per action:

* ``executed-action.log.txt``: ``primitive rotation row col`` (primitive 0 = push, 1 = grasp; the
  rotation index and the heightmap pixel of the action);
* ``reward-value.log.txt``: VPG's reward of the action (1 for a successful grasp, 0.5 for a push that
  changed the scene, else 0 — its tools count a grasp as successful when this is ≥ 0.5);
* ``clearance.log.txt``: at the end of each trial (VPG: each scene reset), the number of actions so far.

``plot.py`` also reads which learning mode a session used from the name of the first file in ``models/``;
we write ``models/pushgrasp.reinforcement.json`` there (what the session is and where its checkpoints are),
not weights. Whatever our agent's own reward, the reward log holds VPG's values: VPG's tools interpret it.

:func:`vpg_session_figures` computes what VPG's ``evaluate.py --method reinforcement --num_obj_complete N``
prints from these logs: a trial is complete when it grasped at least N objects; grasp success is the mean of
successes / grasp attempts over complete trials; action efficiency the mean of N / actions over them.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pushgrasp.io import atomic_write_json, atomic_write_text
from pushgrasp.runs.logs import read_csv_rows

__all__ = [
    "VPG_GRASP",
    "VPG_GRASP_REWARD",
    "VPG_PUSH",
    "VPG_PUSH_REWARD",
    "VPGSession",
    "evaluate_py_cannot_read",
    "read_vpg_session",
    "session_from_training_log",
    "vpg_reward",
    "vpg_session_figures",
    "write_vpg_session",
]

VPG_PUSH, VPG_GRASP = 0, 1
"""VPG's primitive ids in ``executed-action.log.txt``."""
VPG_GRASP_REWARD = 1.0
VPG_PUSH_REWARD = 0.5
"""VPG's rewards (``trainer.get_label_value``): a grasp that held, a push that changed the scene."""
VPG_GRASP_SUCCESS_AT = 0.5
"""VPG's ``evaluate.py`` and ``plot.py`` count a grasp as successful when its reward value is at least this."""

ACTION_LOG = "executed-action.log.txt"
REWARD_LOG = "reward-value.log.txt"
CLEARANCE_LOG = "clearance.log.txt"
MODEL_NOTE = "pushgrasp.reinforcement.json"
"""Its name holds ``reinforcement``: VPG's ``plot.py`` reads the session's mode from it."""


def vpg_reward(primitive: int, grasp_success: bool, push_changed_scene: bool) -> float:
    """VPG's reward of one action (``primitive``: :data:`VPG_PUSH` or :data:`VPG_GRASP`)."""
    if primitive == VPG_GRASP:
        return VPG_GRASP_REWARD if grasp_success else 0.0
    return VPG_PUSH_REWARD if push_changed_scene else 0.0


@dataclass(frozen=True)
class VPGSession:
    """One session's three logs."""

    actions: np.ndarray
    """``(N, 4)`` integers: primitive (0 push, 1 grasp), rotation, row, col."""
    rewards: np.ndarray
    """``(N,)`` VPG's reward of each action."""
    clearance: np.ndarray
    """``(T,)`` cumulative action count at the end of each trial, non-decreasing, at most N."""

    def __post_init__(self) -> None:
        actions = np.asarray(self.actions, dtype=np.int64).reshape(-1, 4)
        rewards = np.asarray(self.rewards, dtype=np.float64).reshape(-1)
        clearance = np.asarray(self.clearance, dtype=np.int64).reshape(-1)
        if len(rewards) != len(actions):
            raise ValueError(
                f"{len(actions)} actions but {len(rewards)} reward values; expected one per action"
            )
        if not np.isin(actions[:, 0], (VPG_PUSH, VPG_GRASP)).all():
            raise ValueError(
                f"primitives must be {VPG_PUSH} (push) or {VPG_GRASP} (grasp), "
                f"got {sorted(set(actions[:, 0].tolist()))}"
            )
        if len(clearance) and (
            np.any(np.diff(clearance) < 0) or clearance[0] < 0 or clearance[-1] > len(actions)
        ):
            raise ValueError(
                f"clearance {clearance.tolist()} must be non-decreasing action counts in [0, {len(actions)}]"
            )
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "rewards", rewards)
        object.__setattr__(self, "clearance", clearance)

    def trials(self) -> list[slice]:
        """The actions of each trial, as slices of :attr:`actions`."""
        starts = np.concatenate([[0], self.clearance[:-1]])
        return [slice(int(a), int(b)) for a, b in zip(starts, self.clearance, strict=True)]


def evaluate_py_cannot_read(session: VPGSession) -> str | None:
    """Why VPG's ``evaluate.py`` cannot read ``session`` as written, or ``None``. It loads each log with
    ``np.loadtxt``, which squeezes a one-line file: a one-trial session's ``clearance.log.txt`` becomes a 0-d
    array that ``len()`` refuses, a one-action session's ``executed-action.log.txt`` a 1-d one it cannot
    slice by column. VPG's own writer (``np.savetxt``) gives the same files, so no layout helps: such a
    session needs more trials (ours reads it: :func:`read_vpg_session`, :func:`vpg_session_figures`)."""
    if len(session.clearance) < 2:
        return f"{len(session.clearance)} trial(s): VPG's evaluate.py reads sessions of 2 or more"
    if len(session.actions) < 2:
        return f"{len(session.actions)} action(s): VPG's evaluate.py reads sessions of 2 or more"
    return None


def _rows(values: np.ndarray, fmt: str) -> str:
    if values.ndim == 1:
        return "".join(f"{fmt % v}\n" for v in values)
    return "".join(" ".join(fmt % v for v in row) + "\n" for row in values)


def write_vpg_session(directory: str | os.PathLike[str], session: VPGSession, about: dict[str, Any]) -> Path:
    """Write ``session`` in VPG's layout under ``directory`` (each file atomically) and ``about`` (what the
    session is: agent, checkpoint, protocol, ...) as the model note; returns the directory."""
    root = Path(directory)
    transitions = root / "transitions"
    # VPG writes floats (np.savetxt); integers parse the same in its np.loadtxt and read better.
    atomic_write_text(transitions / ACTION_LOG, _rows(session.actions, "%d"))
    atomic_write_text(transitions / REWARD_LOG, _rows(session.rewards, "%.1f"))
    atomic_write_text(transitions / CLEARANCE_LOG, _rows(session.clearance, "%d"))
    atomic_write_json(root / "models" / MODEL_NOTE, {"format": "pushgrasp.vpg-session/1", **about})
    return root


def _load(path: Path, columns: int | None) -> np.ndarray:
    if not path.exists():
        raise FileNotFoundError(f"{str(path)!r} is missing; a VPG session has transitions/{path.name}")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            rows.append([float(v) for v in line.split()])
        except ValueError:
            raise ValueError(f"{str(path)!r} line {number}: expected numbers, got {line!r}") from None
        if len(rows[-1]) != (columns or 1):
            raise ValueError(f"{str(path)!r} line {number}: expected {columns or 1} values, got {line!r}")
    return np.array(rows, dtype=np.float64).reshape(-1, columns) if columns else np.array(rows).reshape(-1)


def read_vpg_session(directory: str | os.PathLike[str]) -> VPGSession:
    """The session under ``directory`` (ours or VPG's own). VPG logs an action's reward one iteration later,
    so its own sessions may hold one reward fewer than actions: the last action is then left out, as VPG's
    ``evaluate.py`` leaves it out."""
    transitions = Path(directory) / "transitions"
    actions = _load(transitions / ACTION_LOG, 4).astype(np.int64)
    rewards = _load(transitions / REWARD_LOG, None)
    if len(rewards) == len(actions) - 1:
        actions = actions[: len(rewards)]
    clearance = _load(transitions / CLEARANCE_LOG, None).astype(np.int64)
    return VPGSession(actions, rewards, np.minimum(clearance, len(actions)))


def session_from_training_log(csv_path: str | os.PathLike[str]) -> VPGSession:
    """A training run's ``log.csv`` as a VPG session: one trial per training episode (VPG resets its scene
    when the table is empty or nothing changed for a while; ours when the episode ends). Rows are grouped by
    episode (stable), so an Ape-X run's interleaved actors give whole episodes; an episode whose end was not
    logged (an actor's lost chunk, a resume that skipped it) still ends where the next one starts."""
    rows = read_csv_rows(csv_path)
    rows = sorted(rows, key=lambda row: int(row["episode"])) if rows and "episode" in rows[0] else rows
    actions, rewards, clearance = [], [], []
    for k, row in enumerate(rows):
        try:
            primitive = VPG_GRASP if row["primitive"] == "grasp" else VPG_PUSH
            actions.append((primitive, int(row["rotation"]), int(row["row"]), int(row["col"])))
        except (KeyError, ValueError) as error:
            raise ValueError(f"{str(csv_path)!r} row {k + 1}: not a training log row ({error})") from None
        rewards.append(vpg_reward(primitive, row["grasp_success"] == "1", row["push_changed_scene"] == "1"))
        ended = row["terminated"] == "1" or row["truncated"] == "1"
        next_episode = rows[k + 1].get("episode") if k + 1 < len(rows) else None
        if ended or (next_episode is not None and next_episode != row.get("episode")):
            clearance.append(k + 1)
    return VPGSession(np.array(actions).reshape(-1, 4), np.array(rewards), np.array(clearance))


def vpg_session_figures(session: VPGSession, num_obj_complete: int) -> dict[str, Any]:
    """What VPG's ``evaluate.py --method reinforcement --num_obj_complete N`` reports, in percent (``None``
    where no trial is complete), with the trial counts."""
    if isinstance(num_obj_complete, bool) or not isinstance(num_obj_complete, int) or num_obj_complete < 1:
        raise ValueError(f"num_obj_complete must be an integer >= 1, got {num_obj_complete!r}")
    complete: list[tuple[float, float, float]] = []
    trials = session.trials()
    for part in trials:
        grasps = session.actions[part, 0] == VPG_GRASP
        successes = int(np.sum(session.rewards[part][grasps] >= VPG_GRASP_SUCCESS_AT))
        actions = part.stop - part.start
        if successes >= num_obj_complete:
            complete.append(
                (successes / int(grasps.sum()), num_obj_complete / actions, float(grasps.sum()) / actions)
            )

    def mean(values: Sequence[float]) -> float | None:
        return 100.0 * float(np.mean(values)) if values else None

    return {
        "trials": len(trials),
        "complete": len(complete),
        "completion": 100.0 * len(complete) / len(trials) if trials else 0.0,
        "grasp_success": mean([c[0] for c in complete]),
        "action_efficiency": mean([c[1] for c in complete]),
        "grasp_to_push_ratio": mean([c[2] for c in complete]),
    }
