"""Episodes of a training run and the loop's own record of them.

:class:`LoopState` is everything besides the learner and its random streams that an exact resume needs:
counters, and the open episode's seed index and actions. An episode's scene is a pure function of (run
seed, episode index) (:func:`episode_seed`); a run checkpointed mid-episode is resumed by resetting a fresh
simulator with that seed and re-executing the stored actions (:func:`replay_episode`), checked against a
hash of the observation. One CSV row per iteration (:func:`step_row`, :func:`log_step`).
"""

from __future__ import annotations

import hashlib
import math
import sys
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from pushgrasp.agents.policy import Action
from pushgrasp.config.schema import TrainConfig
from pushgrasp.numerics import discounted_returns
from pushgrasp.runs.logs import CsvLog, TensorBoardLog
from pushgrasp.sim.env import PushGraspEnv
from pushgrasp.sim.settings import env_from

__all__ = [
    "LoopState",
    "Step",
    "count_step",
    "end_episode",
    "episode_seed",
    "episode_value_error",
    "log_step",
    "open_scene",
    "replay_episode",
    "start_episode",
    "step_row",
    "write_row",
]

_MAX_EMPTY_SCENES = 100  # scenes in a row with no object on the table before giving up


@dataclass(frozen=True)
class Step:
    """One executed step, as the loop hands it to its learner."""

    obs: dict[str, np.ndarray]
    action: Action
    act_info: dict[str, Any] | None
    """The decision's figures (``None`` for a rule agent)."""
    reward: float
    next_obs: dict[str, np.ndarray]
    terminated: bool
    truncated: bool
    info: Mapping[str, Any]


@dataclass
class LoopState:
    """The loop's own counters: everything besides agent, replay and rngs that a resume needs."""

    iteration: int = 0
    """Iterations completed."""
    episode: int = 0
    """Index of the open episode, or of the next one."""
    episode_open: bool = False
    episode_actions: list[list[int]] = field(default_factory=list)
    """Actions of the open episode so far (re-executed on resume)."""
    episode_return: float = 0.0
    episode_grasps: int = 0
    episode_grasp_successes: int = 0
    episode_q: list[float] = field(default_factory=list)
    """Q of each executed action of the open episode when it was chosen (the value diagnostic)."""
    episode_rewards: list[float] = field(default_factory=list)
    obs_sha256: str = ""
    """Hash of the open episode's latest observation (checks the re-execution on resume)."""
    csv_rows: int = 0
    gradient_steps: int = 0
    nonfinite_steps: int = 0
    """Gradient steps the agent refused (non-finite loss or gradient)."""
    actor_episodes: list[int] = field(default_factory=list)
    """Ray actor–learner runs: the episode each actor starts next (a resume continues their scenes)."""


def episode_seed(seed: int, episode: int) -> int:
    """The scene seed of episode ``episode``: a pure function, so no state is needed to repeat it."""
    return int(np.random.SeedSequence([seed, 0x5CE7E, episode]).generate_state(1)[0])


def obs_hash(obs: Mapping[str, np.ndarray]) -> str:
    digest = hashlib.sha256(np.ascontiguousarray(obs["color"]).tobytes())
    digest.update(np.ascontiguousarray(obs["depth"]).tobytes())
    return digest.hexdigest()


def count_step(state: LoopState, action, reward: float, info: Mapping[str, Any]) -> None:
    """Add an executed action to the open episode's record."""
    state.episode_actions.append([int(v) for v in action.as_array()])
    state.episode_return += reward
    state.episode_grasps += int(action.primitive == 1)
    state.episode_grasp_successes += int(bool(info["grasp_success"]))


def step_row(
    state: LoopState,
    action,
    reward: float,
    terminated: bool,
    truncated: bool,
    info: Mapping[str, Any],
    *,
    learner_columns: Mapping[str, Any],
    gradient_steps: int,
    seconds: float,
    act_seconds: float,
    env_seconds: float,
    learn_seconds: float,
) -> dict[str, Any]:
    """One iteration's CSV row (after :func:`count_step`); ``learner_columns`` are the learner's own
    (``explored`` and, for a learning agent, its decision's figures)."""
    return {
        "iteration": state.iteration,
        "episode": state.episode,
        "episode_step": len(state.episode_actions) - 1,
        "primitive": "grasp" if action.primitive == 1 else "push",
        "rotation": action.rotation,
        "row": action.row,
        "col": action.col,
        "reward": float(reward),
        "grasp_success": bool(info["grasp_success"]),
        "push_changed_scene": bool(info["push_changed_scene"]),
        "objects_left": int(info["objects_left"]),
        "pushed_out": int(info["pushed_out"]),
        "terminated": bool(terminated),
        "truncated": bool(truncated),
        "sim_fault": info["sim_fault"] or "",
        **learner_columns,
        "gradient_steps": gradient_steps,
        "seconds": seconds,
        "act_seconds": act_seconds,
        "env_seconds": env_seconds,
        "learn_seconds": learn_seconds,
        "sim_seconds": float(info["sim_seconds"]),
        "wall_time": round(time.time(), 3),
    }


def log_step(
    row: Mapping[str, Any],
    state: LoopState,
    obs: Mapping[str, np.ndarray],
    action,
    terminated: bool,
    truncated: bool,
    info: Mapping[str, Any],
    csv_log: CsvLog,
    tb: TensorBoardLog | None,
    recent: deque[tuple[float, int, int]],
) -> None:
    """Write ``row``, count the iteration done and close the episode if it ended (``obs``: the new one)."""
    write_row(row, state, action, info, csv_log, tb, recent)
    if terminated or truncated:
        summary = {
            "return": state.episode_return,
            "length": len(state.episode_actions),
            "cleared": int(bool(info["success"])),  # empty with every object grasped
            "grasp_success": state.episode_grasp_successes / max(state.episode_grasps, 1),
        }
        end_episode(state, summary, tb)
        state.episode_open = False
    else:
        state.obs_sha256 = obs_hash(obs)


def write_row(
    row: Mapping[str, Any],
    state: LoopState,
    action,
    info: Mapping[str, Any],
    csv_log: CsvLog,
    tb: TensorBoardLog | None,
    recent: deque[tuple[float, int, int]],
) -> None:
    """Write an iteration's ``row`` (CSV, TensorBoard's ``train/``) and count the iteration done."""
    csv_log.write(row)
    if tb is not None:
        tb.scalars(
            {k: v for k, v in row.items() if k not in ("iteration", "episode")}, state.iteration, "train/"
        )
    recent.append((float(row["reward"]), int(action.primitive == 1), int(bool(info["grasp_success"]))))
    state.iteration += 1
    state.csv_rows = csv_log.rows


def end_episode(state: LoopState, summary: Mapping[str, float], tb: TensorBoardLog | None) -> None:
    """An episode ended: its ``summary`` (return, length, cleared, grasp success) to TensorBoard's
    ``episode/``, and one more episode counted."""
    if tb is not None:
        tb.scalars(dict(summary), state.iteration, "episode/")
    state.episode += 1


def episode_value_error(state: LoopState, gamma: float) -> float:
    """Mean over the open episode's steps of (Q of the executed action − the discounted return achieved
    from there), the training-time value diagnostic; a truncated episode's returns miss their tail."""
    returns = discounted_returns(state.episode_rewards, gamma)
    return float(np.mean(np.asarray(state.episode_q) - returns)) if len(returns) else math.nan


def postfix(
    state: LoopState,
    recent: deque[tuple[float, int, int]],
    act_info: Mapping[str, float] | None = None,
    learn: Mapping[str, float] | None = None,
) -> dict[str, Any]:
    """The progress bar's figures; a learner's (``act_info``, ``learn``) add ε and the loss."""
    rewards = [r for r, _, _ in recent]
    attempts = sum(a for _, a, _ in recent)
    successes = sum(s for _, _, s in recent)
    postfix = {
        "ep": state.episode,
        "R100": f"{np.mean(rewards):.2f}" if rewards else "-",
        "grasp%": f"{100 * successes / attempts:.0f}" if attempts else "-",
    }
    if act_info is not None:
        postfix["eps"] = f"{act_info['epsilon']:.2f}"
    if learn is not None and "loss" in learn and math.isfinite(learn["loss"]):
        postfix["loss"] = f"{learn['loss']:.3g}"
    return postfix


def checkpoint_due(config: TrainConfig, state: LoopState) -> bool:
    """Every ``checkpoint_every`` iterations, and after the last one."""
    every = config.training.checkpoint_every
    return bool(every and state.iteration % every == 0) or state.iteration == config.training.iterations


def timed_checkpoint(
    csv_log: CsvLog, tb: TensorBoardLog | None, save: Callable[[], Path]
) -> tuple[Path, float]:
    """Flush the logs (a checkpoint must not point past what is on disk), run ``save``; its path and seconds."""
    csv_log.sync()
    if tb is not None:
        tb.flush()
    t_save = time.perf_counter()
    path = save()
    return path, time.perf_counter() - t_save


def close_run(bar: tqdm, csv_log: CsvLog, tb: TensorBoardLog | None, env) -> None:
    bar.close()
    csv_log.close()
    if tb is not None:
        tb.close()
    if env is not None:
        env.close()


def progress_bar(config: TrainConfig, state: LoopState, agent_name: str, progress: bool) -> tqdm:
    return tqdm(
        total=config.training.iterations,
        initial=state.iteration,
        desc=f"train {config.preset}/{agent_name}",
        unit="it",
        file=sys.stderr,
        disable=not progress,
        dynamic_ncols=True,
    )


def start_episode(
    config: TrainConfig,
    state: LoopState,
    env: PushGraspEnv | None,
    first_frame: Callable[[dict[str, np.ndarray]], None] | None = None,
) -> tuple[PushGraspEnv, dict[str, np.ndarray]]:
    """Open the next episode whose scene has an object on the table (its first observation passed to
    ``first_frame``, e.g. a replay's ``start_episode``); returns (env, first observation)."""
    env, obs, state.episode = open_scene(config, env, state.episode, 1)
    if first_frame is not None:
        first_frame(obs)
    state.episode_open = True
    state.episode_actions = []
    state.episode_return = 0.0
    state.episode_grasps = state.episode_grasp_successes = 0
    state.episode_q, state.episode_rewards = [], []
    return env, obs


def open_scene(
    config: TrainConfig, env: PushGraspEnv | None, episode: int, stride: int
) -> tuple[PushGraspEnv, dict[str, np.ndarray], int]:
    """Reset for episode ``episode``, then ``episode + stride``, … (a fresh simulator each time with
    ``env.fresh_sim_per_episode``) until a scene has an object on the table — when every object fell off,
    there is nothing to learn from it; returns (env, first observation, the episode opened). The serial
    loop walks every episode (stride 1), a Ray actor its own (stride: the actors)."""
    for _ in range(_MAX_EMPTY_SCENES):
        if env is None or config.env.fresh_sim_per_episode:
            if env is not None:
                env.close()
            env = env_from(config.env, config.network.rotations)
        obs, info = reset_episode(env, config, episode)
        if info["objects_left"] > 0:
            return env, obs, episode
        episode += stride
    raise RuntimeError(f"{_MAX_EMPTY_SCENES} scenes in a row had no object on the table; check env settings")


def reset_episode(env, config: TrainConfig, episode: int):
    """``env.reset`` for training episode ``episode``: its seed and, with ``env.min_objects``, its object
    count (drawn from that seed, so a resumed run lays out the same scene)."""
    seed = episode_seed(config.training.seed, episode)
    low, high = config.env.min_objects, config.env.num_objects
    if low is None:
        return env.reset(seed=seed)
    count = int(np.random.default_rng([seed, 0x0B1EC7]).integers(low, high + 1))
    return env.reset(seed=seed, options={"num_objects": count})


def replay_episode(
    config: TrainConfig, state: LoopState, say: Callable[[str], None]
) -> tuple[PushGraspEnv, dict[str, np.ndarray]]:
    """A fresh simulator in the state the open episode had reached: reset with its seed, actions re-run
    (a warning, and training goes on, if that does not reproduce the observation)."""
    env = env_from(config.env, config.network.rotations)
    obs, _ = reset_episode(env, config, state.episode)
    for action in state.episode_actions:
        obs, *_ = env.step(np.asarray(action, dtype=np.int64))
    if state.obs_sha256 and obs_hash(obs) != state.obs_sha256:
        say(
            "pushgrasp train: warning: re-running the open episode did not reproduce its observation "
            "(the simulator is not deterministic here); training goes on, but not bit-exactly"
        )
    return env, obs
