"""Training runs of the rule agents (``heuristic``, ``random``): the training loop's episodes and logs, no learning.

**Why a separate loop.** :func:`pushgrasp.training.loop.train` is built around a learning agent (replay,
gradient steps, agent state in every checkpoint) and ``TrainConfig.agent_name`` names a learned variant.
A rule agent needs none of that, so this small loop runs the same episodes instead, and ``loop.py`` stays
about learning. Its purpose: a rule agent's grasp-success curve and Table 5 row, overlaid with the learned
agents' (``pushgrasp plot``, ``pushgrasp compare``).

**The same as** ``train``: the config (a full :class:`TrainConfig` from the same preset and overrides, so
every ``--set`` key is accepted alike; the learning sections, and its ``agent_name`` — the preset's —
are recorded and unused), the simulator
(:func:`~pushgrasp.training.loop.make_env`), the scenes (episode ``k`` of seed ``s`` is reset with
``episode_seed(s, k)``, as in a learned run), the per-iteration CSV (:data:`CSV_COLUMNS`; the learning
columns — ε, η, entropy, Q, loss, replay — are empty, ``explored`` 0, ``gradient_steps`` 0), TensorBoard's
``train/`` and ``episode/`` scalars, checkpoints every ``training.checkpoint_every`` iterations and at the
end (``trainer.json``: the loop counters and the policy's random stream) and exact resume (a checkpoint
taken mid-episode stores the episode's actions, which a resume re-executes in a fresh simulator).

**Different:** no evaluation hook (``training.eval_every`` is ignored: a rule agent acts in evaluation as it
acts here; evaluate it with ``pushgrasp evaluate --agent NAME``), no replay, and ``config.json`` is a
wrapper ``{"format": RULE_RUN_FORMAT, "agent": NAME, "config": <TrainConfig>}`` so that the learned loop
(and ``pushgrasp train --resume``) refuse it instead of mistaking it for a learned run.
"""

from __future__ import annotations

import json
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pushgrasp.agents.registry import RULE, get_agent, make_rule_policy
from pushgrasp.training.checkpoint import LoadedCheckpoint, remove_stale_temporaries
from pushgrasp.training.config import ConfigError, TrainConfig, config_from_dict, config_to_dict
from pushgrasp.training.loop import (
    LoopState,
    ResumeError,
    RunPaths,
    TrainResult,
    _align_csv,
    _checkpoint_due,
    _close_run,
    _count_step,
    _latest_usable,
    _log_step,
    _newest_checkpoint,
    _open_logs,
    _postfix,
    _progress_bar,
    _read_trainer,
    _refuse_existing_run,
    _replay_episode,
    _reporter,
    _result,
    _resumed_config,
    _run_lock,
    _start_episode,
    _step_row,
    _timed_checkpoint,
    _write_trainer_checkpoint,
)

__all__ = [
    "RULE_RUN_FORMAT",
    "RULE_TRAINER_FORMAT",
    "RuleRun",
    "read_rule_run",
    "rule_run_to_dict",
    "train_rule_agent",
]

RULE_RUN_FORMAT = "pushgrasp.rule-run/1"
RULE_TRAINER_FORMAT = "pushgrasp.rule-trainer-state/1"
_POLICY_STREAM = 0x2B1E  # spawn key of the policy's random stream (ties, random actions)


@dataclass(frozen=True)
class RuleRun:
    """What a rule run's ``config.json`` holds."""

    agent: str
    config: TrainConfig


def rule_run_to_dict(agent: str, config: TrainConfig) -> dict[str, Any]:
    """The JSON form of a rule run's ``config.json``."""
    return {"format": RULE_RUN_FORMAT, "agent": agent, "config": config_to_dict(config)}


def read_rule_run(run_dir: str | os.PathLike[str]) -> RuleRun | None:
    """The rule run in ``run_dir``, or ``None`` if its ``config.json`` is missing or a learned run's;
    :class:`ConfigError` if it is a rule run's but broken."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # not ours to judge: the learned loop reports a broken config.json
    if not isinstance(data, dict) or data.get("format") != RULE_RUN_FORMAT:
        return None
    agent = data.get("agent")
    if not isinstance(agent, str) or agent not in _rule_names():
        raise ConfigError(f"{str(path)!r}: 'agent' must be one of {_rule_names()}, got {agent!r}")
    return RuleRun(agent, config_from_dict(data.get("config", {})))


def _rule_names() -> list[str]:
    from pushgrasp.agents.registry import list_agents

    return list_agents(RULE)


def _write_json(path: Path, document: dict[str, Any]) -> None:
    from pushgrasp.replay.storage import atomic_write_json

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, document)


def _resolve(agent: str, config: TrainConfig, paths: RunPaths, resume: bool) -> TrainConfig:
    """The run's config: ``config`` for a new run; on resume the saved one, only the iteration count may
    change (as :func:`pushgrasp.training.loop.train`)."""
    if not resume:
        _refuse_existing_run(paths)
        return config
    if not paths.config.exists():
        return config
    saved = read_rule_run(paths.root)
    if saved is None:
        raise ResumeError(f"{str(paths.root)!r} holds a learned agent's run, not a {agent!r} run")
    if saved.agent != agent:
        raise ResumeError(f"{str(paths.root)!r} holds a {saved.agent!r} run, not a {agent!r} run")
    return _resumed_config(saved.config, config, paths)


def train_rule_agent(
    agent: str,
    config: TrainConfig,
    run_dir: str | os.PathLike[str],
    resume: bool = False,
    progress: bool = True,
    report: Callable[[str], None] | None = None,
) -> TrainResult:
    """Run rule agent ``agent`` for ``config.training.iterations`` iterations in ``run_dir`` (with ``resume``,
    continue the run there from its newest usable checkpoint), logging as a training run does.

    Raises ``ValueError`` for a learned or unknown agent, ``FileExistsError`` / :class:`ResumeError` as
    :func:`pushgrasp.training.loop.train` does."""
    if get_agent(agent).kind != RULE:
        raise ValueError(f"agent {agent!r} learns: train it with pushgrasp.training.loop.train")
    say = _reporter(report)
    paths = RunPaths(Path(run_dir))
    with _run_lock(paths.lock):
        return _train_locked(agent, config, paths, resume, progress, say)


def _train_locked(
    agent: str,
    config: TrainConfig,
    paths: RunPaths,
    resume: bool,
    progress: bool,
    say: Callable[[str], None],
) -> TrainResult:
    config = _resolve(agent, config, paths, resume)
    config.check_names()
    cfg_t = config.training
    paths.root.mkdir(parents=True, exist_ok=True)
    _write_json(paths.config, rule_run_to_dict(agent, config))
    policy = make_rule_policy(agent, resolution=config.env.resolution, num_rotations=config.network.rotations)
    rng = np.random.default_rng(np.random.SeedSequence([cfg_t.seed, _POLICY_STREAM]))
    state = LoopState()
    remove_stale_temporaries(paths.checkpoints)
    loaded = _load_latest(paths, say) if resume else None
    ckpt = None
    if loaded is not None:
        ckpt, trainer = loaded
        state = LoopState(**trainer["loop"])
        rng.bit_generator.state = trainer["rng"]["policy"]
    _align_csv(paths, state, ckpt, resume, say)
    resumed_from = state.iteration if ckpt is not None else None

    csv_log, tb = _open_logs(paths, config, state)
    env = None
    if state.episode_open:
        env, obs = _replay_episode(config, state, say, what="the run")
    last_ckpt = _newest_checkpoint(paths)
    checkpoint_seconds: list[float] = []
    recent: deque[tuple[float, int, int]] = deque(maxlen=100)
    seconds_total, start_iteration = 0.0, state.iteration
    bar = _progress_bar(config, state, agent, progress)
    try:
        while state.iteration < cfg_t.iterations:
            t0 = time.perf_counter()
            if not state.episode_open:
                env, obs = _start_episode(config, state, env)
            t1 = time.perf_counter()
            action = policy.act(obs, rng)
            t2 = time.perf_counter()
            obs, reward, terminated, truncated, info = env.step(action.as_array())
            t3 = time.perf_counter()
            _count_step(state, action, reward, info)
            seconds = t3 - t0
            seconds_total += seconds
            row = _step_row(
                state,
                action,
                reward,
                terminated,
                truncated,
                info,
                explored=0,
                agent_columns={},
                gradient_steps=0,
                seconds=seconds,
                act_seconds=t2 - t1,
                env_seconds=(t3 - t2) + (t1 - t0),
                learn_seconds=0.0,
            )
            _log_step(row, state, obs, action, terminated, truncated, info, csv_log, tb, recent)
            bar.update(1)
            bar.set_postfix(_postfix(state, recent), refresh=False)
            if _checkpoint_due(config, state):
                last_ckpt, saved_in = _timed_checkpoint(
                    csv_log, tb, lambda: _save(paths, agent, config, rng, state)
                )
                checkpoint_seconds.append(saved_in)
    finally:
        _close_run(bar, csv_log, tb, env)
    return _result(
        paths, state, resumed_from, last_ckpt, seconds_total, start_iteration, [], checkpoint_seconds
    )


def _save(
    paths: RunPaths, agent: str, config: TrainConfig, rng: np.random.Generator, state: LoopState
) -> Path:
    return _write_trainer_checkpoint(
        paths,
        config,
        state,
        trainer_format=RULE_TRAINER_FORMAT,
        rngs={"policy": rng.bit_generator.state},
        metadata={"kind": "pushgrasp.rule-training", "agent_name": agent},
        run={"rule_run": rule_run_to_dict(agent, config)},
        parts={},
    )


def _load_latest(
    paths: RunPaths, say: Callable[[str], None]
) -> tuple[LoadedCheckpoint, dict[str, Any]] | None:
    """The newest checkpoint that verifies and whose ``trainer.json`` parses; newer unusable ones set aside."""

    def parse(directory: Path) -> dict[str, Any]:
        trainer = _read_trainer(directory, RULE_TRAINER_FORMAT)
        LoopState(**trainer["loop"])
        if not isinstance(trainer["rng"]["policy"], dict):
            raise ValueError("trainer.json has no policy random state")
        return trainer

    return _latest_usable(paths, say, parse, (OSError, ValueError, KeyError, TypeError))
