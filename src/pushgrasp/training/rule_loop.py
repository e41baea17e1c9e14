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
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from pushgrasp.agents.registry import RULE, get_agent, make_rule_policy
from pushgrasp.training.checkpoint import (
    CheckpointError,
    LoadedCheckpoint,
    latest_checkpoint,
    list_checkpoints,
    remove_stale_temporaries,
    set_aside,
    write_checkpoint,
)
from pushgrasp.training.config import ConfigError, TrainConfig, config_from_dict, config_to_dict
from pushgrasp.training.logging import CSV_COLUMNS, CsvLog, TensorBoardLog, truncate_csv
from pushgrasp.training.loop import (
    LoopState,
    ResumeError,
    RunPaths,
    TrainResult,
    _obs_hash,
    _run_lock,
    episode_seed,
    make_env,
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
_MAX_EMPTY_SCENES = 100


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
        if paths.config.exists() or list_checkpoints(paths.checkpoints):
            raise FileExistsError(
                f"{str(paths.root)!r} already holds a run; pass --resume to continue it or choose another "
                "--run-dir"
            )
        return config
    if not paths.config.exists():
        return config
    saved = read_rule_run(paths.root)
    if saved is None:
        raise ResumeError(f"{str(paths.root)!r} holds a learned agent's run, not a {agent!r} run")
    if saved.agent != agent:
        raise ResumeError(f"{str(paths.root)!r} holds a {saved.agent!r} run, not a {agent!r} run")
    have, want = config_to_dict(saved.config), config_to_dict(config)
    want["training"]["iterations"] = have["training"]["iterations"]
    if have != want:
        diff = [
            f"{s}.{k}: {have[s][k]!r} → {want[s].get(k)!r}"
            for s in have
            if isinstance(have[s], dict)
            for k in have[s]
            if have[s][k] != want[s].get(k)
        ] + [
            f"{k}: {have[k]!r} → {want[k]!r}"
            for k in have
            if not isinstance(have[k], dict) and have[k] != want[k]
        ]
        raise ResumeError(
            f"--resume continues the run saved in {str(paths.config)!r}; only the iteration count may change, "
            f"but the config differs: {'; '.join(diff)}"
        )
    return replace(
        saved.config, training=replace(saved.config.training, iterations=config.training.iterations)
    )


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
    say = report or (lambda message: print(message, file=sys.stderr, flush=True))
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
    if loaded is not None:
        ckpt, trainer = loaded
        state = LoopState(**trainer["loop"])
        rng.bit_generator.state = trainer["rng"]["policy"]
        truncate_csv(paths.csv, state.csv_rows, CSV_COLUMNS)
        say(f"pushgrasp train: resuming {paths.root} from {ckpt.path.name} (iteration {state.iteration})")
    else:
        if resume:
            say(f"pushgrasp train: no usable checkpoint in {paths.checkpoints}; starting from iteration 0")
        if paths.csv.exists():
            truncate_csv(paths.csv, 0, CSV_COLUMNS)
    resumed_from = state.iteration if loaded is not None else None

    csv_log = CsvLog(paths.csv, CSV_COLUMNS)
    tb = TensorBoardLog(paths.tensorboard, purge_step=state.iteration) if cfg_t.tensorboard else None
    env = None
    if state.episode_open:
        env, obs = _replay_episode(config, state, say)
    found = list_checkpoints(paths.checkpoints)
    last_ckpt = found[0][1] if found else None
    checkpoint_seconds: list[float] = []
    recent: deque[tuple[float, int, int]] = deque(maxlen=100)
    seconds_total, start_iteration = 0.0, state.iteration
    bar = tqdm(
        total=cfg_t.iterations,
        initial=state.iteration,
        desc=f"train {config.preset}/{agent}",
        unit="it",
        file=sys.stderr,
        disable=not progress,
        dynamic_ncols=True,
    )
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
            state.episode_actions.append([int(v) for v in action.as_array()])
            state.episode_return += reward
            is_grasp = action.primitive == 1
            state.episode_grasps += int(is_grasp)
            state.episode_grasp_successes += int(bool(info["grasp_success"]))
            seconds = t3 - t0
            seconds_total += seconds
            row = {
                "iteration": state.iteration,
                "episode": state.episode,
                "episode_step": len(state.episode_actions) - 1,
                "primitive": "grasp" if is_grasp else "push",
                "rotation": action.rotation,
                "row": action.row,
                "col": action.col,
                "explored": 0,
                "reward": float(reward),
                "grasp_success": bool(info["grasp_success"]),
                "push_changed_scene": bool(info["push_changed_scene"]),
                "objects_left": int(info["objects_left"]),
                "terminated": bool(terminated),
                "truncated": bool(truncated),
                "sim_fault": info["sim_fault"] or "",
                "gradient_steps": 0,
                "seconds": seconds,
                "act_seconds": t2 - t1,
                "env_seconds": (t3 - t2) + (t1 - t0),
                "learn_seconds": 0.0,
                "sim_seconds": float(info["sim_seconds"]),
            }
            csv_log.write(row)
            if tb is not None:
                scalars = {k: v for k, v in row.items() if k not in ("iteration", "episode")}
                tb.scalars(scalars, state.iteration, "train/")
            recent.append((float(reward), int(is_grasp), int(bool(info["grasp_success"]))))
            state.iteration += 1
            state.csv_rows = csv_log.rows
            if terminated or truncated:
                if tb is not None:
                    episode = {
                        "return": state.episode_return,
                        "length": len(state.episode_actions),
                        "cleared": int(terminated),
                        "grasp_success": state.episode_grasp_successes / max(state.episode_grasps, 1),
                    }
                    tb.scalars(episode, state.iteration, "episode/")
                state.episode += 1
                state.episode_open = False
            else:
                state.obs_sha256 = _obs_hash(obs)
            bar.update(1)
            bar.set_postfix(_postfix(state, recent), refresh=False)
            every = cfg_t.checkpoint_every
            if (every and state.iteration % every == 0) or state.iteration == cfg_t.iterations:
                csv_log.sync()
                if tb is not None:
                    tb.flush()
                t_save = time.perf_counter()
                last_ckpt = _save(paths, agent, config, rng, state)
                checkpoint_seconds.append(time.perf_counter() - t_save)
    finally:
        bar.close()
        csv_log.close()
        if tb is not None:
            tb.close()
        if env is not None:
            env.close()
    done = state.iteration - start_iteration
    return TrainResult(
        run_dir=paths.root,
        iterations=state.iteration,
        episodes=state.episode,
        resumed_from=resumed_from,
        last_checkpoint=last_ckpt,
        mean_seconds_per_iteration=seconds_total / done if done else float("nan"),
        evaluations=[],
        checkpoint_seconds=checkpoint_seconds,
    )


def _start_episode(config: TrainConfig, state: LoopState, env):
    """Open the next episode with an object on the table (as the learned loop); returns (env, observation)."""
    for _ in range(_MAX_EMPTY_SCENES):
        if env is None or config.env.fresh_sim_per_episode:
            if env is not None:
                env.close()
            env = make_env(config)
        obs, info = env.reset(seed=episode_seed(config.training.seed, state.episode))
        if info["objects_left"] > 0:
            state.episode_open = True
            state.episode_actions = []
            state.episode_return = 0.0
            state.episode_grasps = state.episode_grasp_successes = 0
            return env, obs
        state.episode += 1
    raise RuntimeError(f"{_MAX_EMPTY_SCENES} scenes in a row had no object on the table; check env settings")


def _replay_episode(config: TrainConfig, state: LoopState, say: Callable[[str], None]):
    """A fresh simulator in the state the open episode had reached: reset with its seed, actions re-run."""
    env = make_env(config)
    obs, _ = env.reset(seed=episode_seed(config.training.seed, state.episode))
    for action in state.episode_actions:
        obs, *_ = env.step(np.asarray(action, dtype=np.int64))
    if state.obs_sha256 and _obs_hash(obs) != state.obs_sha256:
        say(
            "pushgrasp train: warning: re-running the open episode did not reproduce its observation "
            "(the simulator is not deterministic here); the run goes on, but not bit-exactly"
        )
    return env, obs


def _postfix(state: LoopState, recent: deque[tuple[float, int, int]]) -> dict[str, Any]:
    rewards = [r for r, _, _ in recent]
    attempts = sum(a for _, a, _ in recent)
    successes = sum(s for _, _, s in recent)
    return {
        "ep": state.episode,
        "R100": f"{np.mean(rewards):.2f}" if rewards else "-",
        "grasp%": f"{100 * successes / attempts:.0f}" if attempts else "-",
    }


def _save(
    paths: RunPaths, agent: str, config: TrainConfig, rng: np.random.Generator, state: LoopState
) -> Path:
    trainer = {
        "format": RULE_TRAINER_FORMAT,
        "loop": asdict(state),
        "rng": {"policy": rng.bit_generator.state},
    }

    def write_trainer(directory: Path) -> None:
        (directory / "trainer.json").write_text(json.dumps(trainer, indent=1))

    metadata = {
        "kind": "pushgrasp.rule-training",
        "iteration": state.iteration,
        "episode": state.episode,
        "agent_name": agent,
        "csv_rows": state.csv_rows,
        "rule_run": rule_run_to_dict(agent, config),
    }
    return write_checkpoint(
        paths.checkpoints,
        state.iteration,
        {"trainer": write_trainer},
        metadata=metadata,
        keep=config.training.keep_checkpoints,
    )


def _load_latest(
    paths: RunPaths, say: Callable[[str], None]
) -> tuple[LoadedCheckpoint, dict[str, Any]] | None:
    """The newest checkpoint that verifies and whose ``trainer.json`` parses; newer unusable ones set aside."""
    parsed: dict[Path, dict[str, Any]] = {}

    def usable(ckpt: LoadedCheckpoint) -> None:
        try:
            trainer = json.loads((ckpt.path / "trainer.json").read_text())
            if trainer.get("format") != RULE_TRAINER_FORMAT:
                raise ValueError(
                    f"trainer.json format {trainer.get('format')!r}, expected {RULE_TRAINER_FORMAT!r}"
                )
            LoopState(**trainer["loop"])
            if not isinstance(trainer["rng"]["policy"], dict):
                raise ValueError("trainer.json has no policy random state")
        except (OSError, ValueError, KeyError, TypeError, json.JSONDecodeError) as error:
            raise CheckpointError(ckpt.path, f"cannot be parsed ({error})") from error
        parsed[ckpt.path] = trainer

    ckpt = latest_checkpoint(paths.checkpoints, report=say, usable=usable)
    for iteration, path in list_checkpoints(paths.checkpoints):
        if ckpt is None or iteration > ckpt.iteration:
            say(f"pushgrasp train: moved the unusable {path.name} aside to {set_aside(path).name}")
    if ckpt is None:
        return None
    return ckpt, parsed[ckpt.path]
