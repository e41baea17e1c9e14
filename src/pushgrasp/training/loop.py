"""The training loop: one iteration = one environment step (+ gradient steps once learning has started).

Read :func:`train` top to bottom: set up (fresh or from the newest usable checkpoint), then per iteration

1. start an episode if none is open (a fresh simulator, ``reset(seed=episode_seed(seed, episode))``);
2. ``agent.act`` → ``env.step`` → ``replay.add_step``;
3. once the replay holds ``learning_starts`` transitions: (with ``train_on_current``, VPG's, one
   ``train_step`` on the just-executed transition, then) ``gradient_steps`` × (sample, ``train_step``,
   ``update_priorities``);
4. one CSV row and TensorBoard scalars; every ``eval_every`` iterations the evaluation hook; every
   ``checkpoint_every`` iterations a checkpoint.

**Exact resume.** Every random draw comes from a stream that is checkpointed: the agent's own torch stream
(in its ``state_dict``), ``act_rng`` (exploration), ``replay_rng`` (sampling), the global torch generator,
and the episode seeds, which are a pure function of (seed, episode index). The simulator is the one piece
whose state cannot be saved exactly (Bullet's contact caches, body order), so a checkpoint taken
mid-episode stores the episode's seed and the actions taken so far; resuming builds a fresh simulator,
resets it with that seed and re-executes those actions, which reproduces the scene bit for bit because
every episode is run in a freshly built simulator (``env.fresh_sim_per_episode``) in the first place. A
hash of the observation is stored and checked after the replay, so a simulator that stops being
deterministic is reported instead of silently breaking exactness.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import math
import os
import shutil
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import torch
from tqdm import tqdm

from pushgrasp.agents.medqn import MEDQNAgent, single_transition
from pushgrasp.evaluation.metrics import EpisodeStats, summarize
from pushgrasp.replay import PrioritizedReplay, PriorityConfig, ReplaySample, StorageSpec
from pushgrasp.replay.storage import atomic_write_json
from pushgrasp.sim.rewards import make_reward, return_bounds
from pushgrasp.training.checkpoint import (
    CheckpointError,
    LoadedCheckpoint,
    latest_checkpoint,
    list_checkpoints,
    remove_stale_temporaries,
    set_aside,
    write_checkpoint,
)
from pushgrasp.training.config import TrainConfig, config_from_dict, config_to_dict, load_config, save_config
from pushgrasp.training.envs import make_env
from pushgrasp.training.logging import CSV_COLUMNS, CsvLog, TensorBoardLog, truncate_csv
from pushgrasp.training.probe import discounted_returns, probe_values

__all__ = [
    "EvalContext",
    "EvalHook",
    "LoopState",
    "ResumeError",
    "RunLockedError",
    "RunPaths",
    "TrainResult",
    "build_agent",
    "episode_seed",
    "greedy_evaluation",
    "load_agent",
    "make_env",
    "train",
]

TRAINER_FORMAT = "pushgrasp.trainer-state/1"
_Parsed = TypeVar("_Parsed")


class RunLockedError(RuntimeError):
    """Another trainer holds the run directory."""


class ResumeError(ValueError):
    """``--resume`` was asked with a config that differs from the run's saved one."""


_MAX_EMPTY_SCENES = 100  # scenes in a row with no object on the table before giving up


@dataclass(frozen=True)
class RunPaths:
    """Where a run keeps its files."""

    root: Path

    @property
    def config(self) -> Path:
        return self.root / "config.json"

    @property
    def csv(self) -> Path:
        return self.root / "log.csv"

    @property
    def tensorboard(self) -> Path:
        return self.root / "tensorboard"

    @property
    def checkpoints(self) -> Path:
        return self.root / "checkpoints"

    @property
    def lock(self) -> Path:
        return self.root / ".lock"

    def replay(self, config: TrainConfig) -> Path:
        return Path(config.replay.directory) if config.replay.directory else self.root / "replay"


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


@dataclass(frozen=True)
class EvalContext:
    """What an evaluation hook gets."""

    iteration: int
    agent: MEDQNAgent
    config: TrainConfig
    run_dir: Path


EvalHook = Callable[[EvalContext], Mapping[str, float]]
"""Called every ``training.eval_every`` iterations; returns scalars logged as ``eval/<name>``. It must not
touch the training state (the default one uses its own simulator and generator)."""


@dataclass(frozen=True)
class TrainResult:
    """What :func:`train` did."""

    run_dir: Path
    iterations: int
    episodes: int
    resumed_from: int | None
    last_checkpoint: Path | None
    mean_seconds_per_iteration: float
    evaluations: list[dict[str, float]]
    checkpoint_seconds: list[float]
    """Wall seconds of each checkpoint written."""


# -------------------------------------------------------------------------------------------- components


def episode_seed(seed: int, episode: int) -> int:
    """The scene seed of episode ``episode``: a pure function, so no state is needed to repeat it."""
    return int(np.random.SeedSequence([seed, 0x5CE7E, episode]).generate_state(1)[0])


def _streams(seed: int) -> dict[str, np.random.Generator | int]:
    """Independent random streams of a run, all from ``seed``."""
    agent_seq, act_seq, replay_seq, torch_seq = np.random.SeedSequence(seed).spawn(4)
    return {
        "agent_seed": int(agent_seq.generate_state(1)[0] & 0x7FFFFFFF),
        "act_rng": np.random.default_rng(act_seq),
        "replay_rng": np.random.default_rng(replay_seq),
        "torch_seed": int(torch_seq.generate_state(1)[0]),
    }


def _device(config: TrainConfig) -> str:
    device = config.training.device
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("training.device is 'cuda' but torch sees no CUDA device; use cpu or auto")
    return device


def build_agent(config: TrainConfig, device: str | None = None) -> MEDQNAgent:
    """The agent ``config`` describes, initialised from its seed."""
    seed = _streams(config.training.seed)["agent_seed"]
    return MEDQNAgent(
        config.agent,
        config.heightmap_shape,
        device=device or _device(config),
        seed=seed,
        run_steps=config.training.iterations,
    )


def load_agent(checkpoint: str | os.PathLike[str], device: str = "cpu") -> tuple[MEDQNAgent, TrainConfig]:
    """The agent stored in a training checkpoint directory (verified first), and the run's config — for
    evaluation code that reads checkpoints."""
    from pushgrasp.training.checkpoint import verify_checkpoint

    loaded = verify_checkpoint(checkpoint)
    config = config_from_dict(loaded.metadata["config"])
    agent = MEDQNAgent(config.agent, config.heightmap_shape, device=device)
    state = torch.load(loaded.path / "agent.pt", map_location=device, weights_only=True)
    agent.load_state_dict(state["agent"])
    return agent, config


def _check_init_from(source: str) -> None:
    from pushgrasp.agents.pretrained import PRETRAINED

    if not Path(source).exists() and source not in PRETRAINED:
        raise ValueError(
            f"training.init_from={source!r} does not exist; expected a pretrained file, a checkpoint or run "
            f"directory, or one of {sorted(PRETRAINED)}"
        )


def _initialise_from(agent: MEDQNAgent, source: str, device: str) -> None:
    """Load the online (and target) network weights of ``source`` into ``agent`` — a fine-tune's start."""
    from pushgrasp.evaluation.evaluate import load_policy

    donor = load_policy(source, device=device).agent
    if donor.heightmap_shape != agent.heightmap_shape:
        raise ValueError(
            f"training.init_from={source!r} was trained on {donor.heightmap_shape} heightmaps, this run has "
            f"{agent.heightmap_shape}"
        )
    try:
        agent.online.load_state_dict(donor.online.state_dict())
    except RuntimeError as error:  # another trunk, width or head: the state dicts do not match
        raise ValueError(f"training.init_from={source!r} holds another network: {error}") from error
    agent.sync_target()


def _replay(config: TrainConfig, directory: Path) -> PrioritizedReplay:
    h, w = config.heightmap_shape
    r = config.replay
    spec = StorageSpec(
        capacity=r.capacity,
        height=h,
        width=w,
        depth_dtype=r.depth_dtype,
        num_rotations=config.network.rotations,
        # scene_changed: the VPG variants' bootstrap_on_change reads it (1 byte per transition)
        extra_fields=(
            ("grasp_success", "bool"),
            ("push_changed_scene", "bool"),
            ("scene_changed", "bool"),
            ("objects_left", "int16"),  # in s′: the return bounds of its value
        ),
    )
    priorities = PriorityConfig(mode=r.mode, alpha=r.alpha, beta0=r.beta0, beta_steps=r.beta_steps, eps=r.eps)
    return PrioritizedReplay(directory, spec, priorities)


def _obs_hash(obs: Mapping[str, np.ndarray]) -> str:
    digest = hashlib.sha256(np.ascontiguousarray(obs["color"]).tobytes())
    digest.update(np.ascontiguousarray(obs["depth"]).tobytes())
    return digest.hexdigest()


def _rng_state(rng: np.random.Generator) -> dict[str, Any]:
    return rng.bit_generator.state


@contextmanager
def _run_lock(path: Path) -> Iterator[None]:
    """One trainer per run directory: a second one would interleave CSV rows and checkpoints."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise RunLockedError(f"another training process holds {str(path.parent)!r}") from None
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def greedy_evaluation(episodes: int, seed: int, max_actions: int) -> EvalHook:
    """The default evaluation: ``episodes`` greedy episodes on the scenes of seeds ``seed, seed+1, …``
    (the same every time), each in a fresh simulator, ``max_actions`` actions at most. Returns completion,
    grasp success and action efficiency (percent, as ``pushgrasp.evaluation.metrics``) and mean return."""

    def evaluate(ctx: EvalContext) -> dict[str, float]:
        stats, returns = [], []
        rng = np.random.default_rng(seed)  # greedy acting draws nothing; passed for the API
        with torch.random.fork_rng(devices=[]):  # whatever happens here, training's torch stream is untouched
            for index in range(episodes):
                # Random drops, as the docstring promises, whatever mix of scenes the run trains on.
                validation = replace(ctx.config, env=replace(ctx.config.env, arranged_fraction=0.0))
                env = make_env(validation, max_actions=max_actions)
                try:
                    obs, info = env.reset(seed=seed + index)
                    s = EpisodeStats(scene=ctx.config.env.scene, objects=info["objects_left"])
                    done, total = s.objects == 0, 0.0
                    while not done:
                        action, _ = ctx.agent.act(obs, rng, step=ctx.iteration, greedy=True)
                        obs, reward, terminated, truncated, info = env.step(action.as_array())
                        total += reward
                        s.actions += 1
                        if action.primitive == 1:
                            s.grasp_attempts += 1
                            s.grasp_successes += int(info["grasp_success"])
                        else:
                            s.pushes += 1
                        s.sim_faults += int(info["sim_fault"] is not None)
                        done = terminated or truncated
                    s.cleared = bool(info["objects_left"] == 0)
                finally:
                    env.close()
                stats.append(s)
                returns.append(total)
        return {**summarize(stats), "return": float(np.mean(returns)), "episodes": float(episodes)}

    return evaluate


# ------------------------------------------------------------------------------------------------- train


def train(
    config: TrainConfig,
    run_dir: str | os.PathLike[str],
    resume: bool = False,
    eval_hook: EvalHook | None = None,
    progress: bool = True,
    report: Callable[[str], None] | None = None,
) -> TrainResult:
    """Train ``config.training.iterations`` iterations in ``run_dir`` (or, with ``resume``, continue the run
    there from its newest usable checkpoint up to that count).

    ``eval_hook`` defaults to :func:`greedy_evaluation` (when ``training.eval_every`` > 0). ``report``
    receives notices (corrupt checkpoints, resume point; default: stderr)."""
    say = _reporter(report)
    paths = RunPaths(Path(run_dir))
    if config.training.init_from is not None and not resume:
        _check_init_from(config.training.init_from)  # before the run directory (and its lock) is made
    with _run_lock(paths.lock):
        return _train_locked(config, paths, resume, eval_hook, progress, say)


def _resolve_config(config: TrainConfig, paths: RunPaths, resume: bool) -> TrainConfig:
    """The run's config: ``config`` for a new run; on resume the saved one, with only the iteration count
    allowed to change."""
    if not resume:
        _refuse_existing_run(paths)
        return config
    if not paths.config.exists():
        return config  # nothing to resume: a new run
    return _resumed_config(load_config(paths.config), config, paths)


def _refuse_existing_run(paths: RunPaths) -> None:
    """A new run must not write over one already in ``paths``."""
    if paths.config.exists() or list_checkpoints(paths.checkpoints):
        raise FileExistsError(
            f"{str(paths.root)!r} already holds a run; pass --resume to continue it or choose another "
            "--run-dir"
        )


def _resumed_config(saved: TrainConfig, config: TrainConfig, paths: RunPaths) -> TrainConfig:
    """``saved`` with ``config``'s iteration count; :class:`ResumeError` if they differ in anything else."""
    have, want = config_to_dict(saved), config_to_dict(config)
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
    return replace(saved, training=replace(saved.training, iterations=config.training.iterations))


def _train_locked(
    config: TrainConfig,
    paths: RunPaths,
    resume: bool,
    eval_hook: EvalHook | None,
    progress: bool,
    say: Callable[[str], None],
) -> TrainResult:
    config = _resolve_config(config, paths, resume)
    config.check_names()
    cfg_t = config.training
    if cfg_t.torch_threads is not None:
        torch.set_num_threads(cfg_t.torch_threads)
    device = _device(config)
    if cfg_t.deterministic:
        if device == "cuda":  # cuBLAS is deterministic only with a fixed workspace (set before its first use)
            os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.use_deterministic_algorithms(True, warn_only=True)
    paths.root.mkdir(parents=True, exist_ok=True)
    save_config(config, paths.config)
    if eval_hook is None and cfg_t.eval_every:
        eval_hook = greedy_evaluation(cfg_t.eval_episodes, cfg_t.eval_seed, cfg_t.eval_max_actions)
    probe = probe_hook()

    # ---- set up: fresh, or from the newest checkpoint that verifies and parses
    streams = _streams(cfg_t.seed)
    act_rng: np.random.Generator = streams["act_rng"]  # type: ignore[assignment]
    replay_rng: np.random.Generator = streams["replay_rng"]  # type: ignore[assignment]
    agent = build_agent(config, device)
    state = LoopState()
    replay_dir = paths.replay(config)
    remove_stale_temporaries(paths.checkpoints)
    loaded = _load_latest(paths, device, say) if resume else None
    ckpt = None
    if loaded is not None:
        ckpt, agent_state, trainer = loaded
        agent.load_state_dict(agent_state["agent"])
        torch.set_rng_state(agent_state["torch_rng"])
        state = LoopState(**trainer["loop"])
        act_rng.bit_generator.state = trainer["rng"]["act"]
        shutil.rmtree(replay_dir, ignore_errors=True)  # the live files ran ahead of the checkpoint
        replay = PrioritizedReplay.load(ckpt.path / "replay", storage_dir=replay_dir, rng=replay_rng)
    else:
        torch.manual_seed(streams["torch_seed"])
        if cfg_t.init_from is not None:
            _initialise_from(agent, cfg_t.init_from, device)
            say(f"networks initialised from {cfg_t.init_from}")
        shutil.rmtree(replay_dir, ignore_errors=True)
        replay = _replay(config, replay_dir)
    if cfg_t.bound_targets and "objects_left" not in dict(replay.spec.extra_fields):
        raise ValueError(
            "training.bound_targets needs the replay's 'objects_left' field, which this run's replay (written "
            "before it existed) lacks; resume with --set training.bound_targets=false"
        )
    _align_csv(paths, state, ckpt, resume, say)
    resumed_from = state.iteration if ckpt is not None else None

    csv_log, tb = _open_logs(paths, config, state)
    env = None
    if state.episode_open:  # re-create the open episode's scene by re-executing its actions
        env, obs = _replay_episode(config, state, say)
    last_ckpt = _newest_checkpoint(paths)
    evaluations: list[dict[str, float]] = []
    checkpoint_seconds: list[float] = []
    recent: deque[tuple[float, int, int]] = deque(maxlen=100)  # (reward, grasp attempt, grasp success)
    seconds_total, start_iteration = 0.0, state.iteration
    bar = _progress_bar(config, state, config.agent_name, progress)
    try:
        while state.iteration < cfg_t.iterations:
            t0 = time.perf_counter()
            # 1. an episode: a fresh simulator and the episode's own seed
            if not state.episode_open:
                env, obs = _start_episode(config, state, env, replay)
            # 2. act, step, store
            t1 = time.perf_counter()
            action, act_info = agent.act(obs, act_rng, step=state.iteration)
            t2 = time.perf_counter()
            next_obs, reward, terminated, truncated, info = env.step(action.as_array())
            t3 = time.perf_counter()
            extras = {
                "grasp_success": bool(info["grasp_success"]),
                "push_changed_scene": bool(info["push_changed_scene"]),
                "scene_changed": bool(info["scene_changed"]),
                "objects_left": int(info["objects_left"]),
            }
            index = replay.add_step(
                action.as_array(),
                reward,
                next_obs["color"],
                next_obs["depth"],
                terminated,
                truncated,
                **extras,
            )
            current = single_transition(obs, action, reward, next_obs, terminated, truncated, extras, index)
            _count_step(state, action, reward, info)
            state.episode_q.append(float(act_info["action_q"]))
            state.episode_rewards.append(float(reward))
            obs = next_obs
            # 3. learn
            t4 = time.perf_counter()
            learn = _learn(config, agent, replay, replay_rng, state, say, current)
            t5 = time.perf_counter()
            seconds = t5 - t0
            seconds_total += seconds
            # 4. log
            row = _step_row(
                state,
                action,
                reward,
                terminated,
                truncated,
                info,
                explored=int(act_info["explored"]),
                agent_columns={
                    "epsilon": act_info["epsilon"],
                    "eta": act_info["eta"],
                    "policy_entropy": act_info["policy_entropy"],
                    "max_q": act_info["max_q"],
                    "action_q": act_info["action_q"],
                    "episode_value_error": _episode_value_error(state, config.agent.gamma)
                    if terminated or truncated
                    else None,
                    "replay_size": len(replay),
                },
                gradient_steps=state.gradient_steps,
                seconds=seconds,
                act_seconds=t2 - t1,
                env_seconds=(t3 - t2) + (t1 - t0),
                learn_seconds=t5 - t4,
            )
            _log_step({**row, **learn}, state, obs, action, terminated, truncated, info, csv_log, tb, recent)
            bar.update(1)
            bar.set_postfix(_postfix(state, recent, act_info, learn), refresh=False)
            # evaluation before the checkpoint, so a resume never skips an evaluation it owes
            if eval_hook is not None and cfg_t.eval_every and state.iteration % cfg_t.eval_every == 0:
                ctx = EvalContext(state.iteration, agent, config, paths.root)
                result = {k: float(v) for k, v in eval_hook(ctx).items()}
                evaluations.append({"iteration": float(state.iteration), **result})
                if tb is not None:
                    tb.scalars(result, state.iteration, "eval/")
                bar.write(
                    f"eval @ {state.iteration}: " + ", ".join(f"{k} {v:.3g}" for k, v in result.items())
                )
            if cfg_t.probe_every and state.iteration % cfg_t.probe_every == 0:
                probe(EvalContext(state.iteration, agent, config, paths.root))
            if _checkpoint_due(config, state):
                last_ckpt, saved_in = _timed_checkpoint(
                    csv_log, tb, lambda: _save(paths, config, agent, replay, act_rng, replay_rng, state)
                )
                checkpoint_seconds.append(saved_in)
                if tb is not None:
                    tb.scalars({"seconds": saved_in}, state.iteration, "checkpoint/")
    finally:
        _close_run(bar, csv_log, tb, env)
        replay.close()
    return _result(
        paths, state, resumed_from, last_ckpt, seconds_total, start_iteration, evaluations, checkpoint_seconds
    )


# ------------------------------------------------------------------- pieces shared with rule_loop's loop


def _reporter(report: Callable[[str], None] | None) -> Callable[[str], None]:
    """``report``, or one that prints notices to stderr."""
    return report or (lambda message: print(message, file=sys.stderr, flush=True))


def _align_csv(
    paths: RunPaths, state: LoopState, ckpt: LoadedCheckpoint | None, resume: bool, say: Callable[[str], None]
) -> None:
    """Cut the CSV back to the rows the checkpoint ``ckpt`` had written (to none when starting afresh)."""
    if ckpt is not None:
        truncate_csv(paths.csv, state.csv_rows, CSV_COLUMNS)
        say(f"pushgrasp train: resuming {paths.root} from {ckpt.path.name} (iteration {state.iteration})")
        return
    if resume:
        say(f"pushgrasp train: no usable checkpoint in {paths.checkpoints}; starting from iteration 0")
    if paths.csv.exists():
        truncate_csv(paths.csv, 0, CSV_COLUMNS)


def _open_logs(
    paths: RunPaths, config: TrainConfig, state: LoopState
) -> tuple[CsvLog, TensorBoardLog | None]:
    """The CSV log, and the TensorBoard log (dropping events past ``state.iteration``) if configured."""
    csv_log = CsvLog(paths.csv, CSV_COLUMNS)
    tb = (
        TensorBoardLog(paths.tensorboard, purge_step=state.iteration) if config.training.tensorboard else None
    )
    return csv_log, tb


def _newest_checkpoint(paths: RunPaths) -> Path | None:
    found = list_checkpoints(paths.checkpoints)
    return found[0][1] if found else None


def _progress_bar(config: TrainConfig, state: LoopState, agent_name: str, progress: bool) -> tqdm:
    return tqdm(
        total=config.training.iterations,
        initial=state.iteration,
        desc=f"train {config.preset}/{agent_name}",
        unit="it",
        file=sys.stderr,
        disable=not progress,
        dynamic_ncols=True,
    )


def _count_step(state: LoopState, action, reward: float, info: Mapping[str, Any]) -> None:
    """Add an executed action to the open episode's record."""
    state.episode_actions.append([int(v) for v in action.as_array()])
    state.episode_return += reward
    state.episode_grasps += int(action.primitive == 1)
    state.episode_grasp_successes += int(bool(info["grasp_success"]))


def _step_row(
    state: LoopState,
    action,
    reward: float,
    terminated: bool,
    truncated: bool,
    info: Mapping[str, Any],
    *,
    explored: int,
    agent_columns: Mapping[str, Any],
    gradient_steps: int,
    seconds: float,
    act_seconds: float,
    env_seconds: float,
    learn_seconds: float,
) -> dict[str, Any]:
    """One iteration's CSV row (after :func:`_count_step`); ``agent_columns`` are the learner's own."""
    return {
        "iteration": state.iteration,
        "episode": state.episode,
        "episode_step": len(state.episode_actions) - 1,
        "primitive": "grasp" if action.primitive == 1 else "push",
        "rotation": action.rotation,
        "row": action.row,
        "col": action.col,
        "explored": explored,
        "reward": float(reward),
        "grasp_success": bool(info["grasp_success"]),
        "push_changed_scene": bool(info["push_changed_scene"]),
        "objects_left": int(info["objects_left"]),
        "terminated": bool(terminated),
        "truncated": bool(truncated),
        "sim_fault": info["sim_fault"] or "",
        **agent_columns,
        "gradient_steps": gradient_steps,
        "seconds": seconds,
        "act_seconds": act_seconds,
        "env_seconds": env_seconds,
        "learn_seconds": learn_seconds,
        "sim_seconds": float(info["sim_seconds"]),
    }


def _log_step(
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
    csv_log.write(row)
    if tb is not None:
        tb.scalars(
            {k: v for k, v in row.items() if k not in ("iteration", "episode")}, state.iteration, "train/"
        )
    recent.append((float(row["reward"]), int(action.primitive == 1), int(bool(info["grasp_success"]))))
    state.iteration += 1
    state.csv_rows = csv_log.rows
    if terminated or truncated:
        if tb is not None:
            tb.scalars(
                {
                    "return": state.episode_return,
                    "length": len(state.episode_actions),
                    "cleared": int(terminated),
                    "grasp_success": state.episode_grasp_successes / max(state.episode_grasps, 1),
                },
                state.iteration,
                "episode/",
            )
        state.episode += 1
        state.episode_open = False
    else:
        state.obs_sha256 = _obs_hash(obs)


def _checkpoint_due(config: TrainConfig, state: LoopState) -> bool:
    """Every ``checkpoint_every`` iterations, and after the last one."""
    every = config.training.checkpoint_every
    return bool(every and state.iteration % every == 0) or state.iteration == config.training.iterations


def _timed_checkpoint(
    csv_log: CsvLog, tb: TensorBoardLog | None, save: Callable[[], Path]
) -> tuple[Path, float]:
    """Flush the logs (a checkpoint must not point past what is on disk), run ``save``; its path and seconds."""
    csv_log.sync()
    if tb is not None:
        tb.flush()
    t_save = time.perf_counter()
    path = save()
    return path, time.perf_counter() - t_save


def _close_run(bar: tqdm, csv_log: CsvLog, tb: TensorBoardLog | None, env) -> None:
    bar.close()
    csv_log.close()
    if tb is not None:
        tb.close()
    if env is not None:
        env.close()


def _result(
    paths: RunPaths,
    state: LoopState,
    resumed_from: int | None,
    last_ckpt: Path | None,
    seconds_total: float,
    start_iteration: int,
    evaluations: list[dict[str, float]],
    checkpoint_seconds: list[float],
) -> TrainResult:
    done = state.iteration - start_iteration
    return TrainResult(
        run_dir=paths.root,
        iterations=state.iteration,
        episodes=state.episode,
        resumed_from=resumed_from,
        last_checkpoint=last_ckpt,
        mean_seconds_per_iteration=seconds_total / done if done else float("nan"),
        evaluations=evaluations,
        checkpoint_seconds=checkpoint_seconds,
    )


def _start_episode(config: TrainConfig, state: LoopState, env, replay: PrioritizedReplay | None = None):
    """Open the next episode whose scene has an object on the table (its first frame into ``replay``, if
    given); returns (env, first observation)."""
    for _ in range(_MAX_EMPTY_SCENES):
        if env is None or config.env.fresh_sim_per_episode:
            if env is not None:
                env.close()
            env = make_env(config)
        obs, info = _reset_episode(env, config, state.episode)
        if info["objects_left"] > 0:
            if replay is not None:
                replay.start_episode(obs["color"], obs["depth"])
            state.episode_open = True
            state.episode_actions = []
            state.episode_return = 0.0
            state.episode_grasps = state.episode_grasp_successes = 0
            state.episode_q, state.episode_rewards = [], []
            return env, obs
        state.episode += 1  # every object fell off the table: nothing to learn from this scene
    raise RuntimeError(f"{_MAX_EMPTY_SCENES} scenes in a row had no object on the table; check env settings")


def _reset_episode(env, config: TrainConfig, episode: int):
    """``env.reset`` for training episode ``episode``: its seed and, with ``env.min_objects``, its object
    count (drawn from that seed, so a resumed run lays out the same scene)."""
    seed = episode_seed(config.training.seed, episode)
    low, high = config.env.min_objects, config.env.num_objects
    if low is None:
        return env.reset(seed=seed)
    count = int(np.random.default_rng([seed, 0x0B1EC7]).integers(low, high + 1))
    return env.reset(seed=seed, options={"num_objects": count})


def _replay_episode(
    config: TrainConfig, state: LoopState, say: Callable[[str], None], what: str = "training"
):
    """A fresh simulator in the state the open episode had reached: reset with its seed, actions re-run
    (``what`` goes on, the warning says, if that does not reproduce the observation)."""
    env = make_env(config)
    obs, _ = _reset_episode(env, config, state.episode)
    for action in state.episode_actions:
        obs, *_ = env.step(np.asarray(action, dtype=np.int64))
    if state.obs_sha256 and _obs_hash(obs) != state.obs_sha256:
        say(
            "pushgrasp train: warning: re-running the open episode did not reproduce its observation "
            f"(the simulator is not deterministic here); {what} goes on, but not bit-exactly"
        )
    return env, obs


def _learn(
    config: TrainConfig,
    agent: MEDQNAgent,
    replay: PrioritizedReplay,
    rng: np.random.Generator,
    state: LoopState,
    say: Callable[[str], None],
    current: ReplaySample,
) -> dict[str, float]:
    """Gradient steps of one iteration (none before ``learning_starts``): with ``train_on_current`` one on
    the just-executed transition, then ``gradient_steps`` replayed batches; their mean metrics for the log."""
    if len(replay) < max(config.training.learning_starts, 1):
        return {}
    metrics: dict[str, list[float]] = {}
    beta = replay.beta
    batches: list[ReplaySample | None] = [current] if config.training.train_on_current else []
    batches += [None] * config.training.gradient_steps
    for batch in batches:
        if batch is None:  # sampled here, not up front: each batch sees the priorities the last one set
            batch = replay.sample(config.agent.batch_size, rng, raw=True)
        if config.training.bound_targets:
            batch = with_value_bounds(batch, config)
        try:
            td_abs, step_metrics = agent.train_step(batch)
        except FloatingPointError as error:
            state.nonfinite_steps += 1
            say(f"pushgrasp train: iteration {state.iteration}: {error}")
            continue
        replay.update_priorities(batch.indices, td_abs)
        state.gradient_steps += 1
        for key in ("loss", "mean_q", "target_q", "grad_norm", "td_abs", "clamped", "lr"):
            metrics.setdefault(key, []).append(float(step_metrics[key]))
    result = {key: float(np.mean(values)) for key, values in metrics.items()}
    result["beta"] = beta
    return result


def with_value_bounds(batch: ReplaySample, config: TrainConfig) -> ReplaySample:
    """``batch`` with ``extras["value_low" / "value_high"]``: the least and most discounted return any
    policy can collect from each ``s′`` (its objects left, the run's reward function and γ), which the
    agent clamps ``V(s′)`` into."""
    extras = dict(batch.extras or {})
    if "objects_left" not in extras:
        raise ValueError("training.bound_targets needs the replay's 'objects_left' extra field")
    bounds = make_reward(config.env.reward).step_bounds()
    low, high = return_bounds(bounds, np.asarray(extras["objects_left"]), config.agent.gamma)
    extras["value_low"], extras["value_high"] = low, high
    return replace(batch, extras=extras)


def _episode_value_error(state: LoopState, gamma: float) -> float:
    """Mean over the open episode's steps of (Q of the executed action − the discounted return achieved
    from there), the training-time value diagnostic; a truncated episode's returns miss their tail."""
    returns = discounted_returns(state.episode_rewards, gamma)
    return float(np.mean(np.asarray(state.episode_q) - returns)) if len(returns) else math.nan


def probe_hook() -> Callable[[EvalContext], None]:
    """Run :func:`~pushgrasp.training.probe.probe_values` and write ``RUN_DIR/probe/iter-NNNNNN.json``
    (atomically; a resumed run that redoes an iteration rewrites it)."""

    def run(ctx: EvalContext) -> None:
        result = {"iteration": ctx.iteration, **probe_values(ctx.agent, ctx.config)}
        (ctx.run_dir / "probe").mkdir(exist_ok=True)
        atomic_write_json(ctx.run_dir / "probe" / f"iter-{ctx.iteration:06d}.json", result)

    return run


def _postfix(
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


# -------------------------------------------------------------------------------------------- checkpoints


def _save(
    paths: RunPaths,
    config: TrainConfig,
    agent: MEDQNAgent,
    replay: PrioritizedReplay,
    act_rng: np.random.Generator,
    replay_rng: np.random.Generator,
    state: LoopState,
) -> Path:
    def write_agent(directory: Path) -> None:
        payload = {"agent": agent.state_dict(), "torch_rng": torch.get_rng_state()}
        with open(directory / "agent.pt", "wb") as handle:
            torch.save(payload, handle)

    def write_replay(directory: Path) -> None:
        replay.save(directory / "replay", rng=replay_rng)

    return _write_trainer_checkpoint(
        paths,
        config,
        state,
        trainer_format=TRAINER_FORMAT,
        rngs={"act": _rng_state(act_rng), "replay": _rng_state(replay_rng)},
        metadata={"kind": "pushgrasp.training", "agent_name": config.agent_name},
        run={"config": config_to_dict(config)},
        parts={"agent": write_agent, "replay": write_replay},
    )


def _write_trainer_checkpoint(
    paths: RunPaths,
    config: TrainConfig,
    state: LoopState,
    *,
    trainer_format: str,
    rngs: Mapping[str, Any],
    metadata: Mapping[str, Any],
    run: Mapping[str, Any],
    parts: Mapping[str, Callable[[Path], None]],
) -> Path:
    """A checkpoint of ``parts`` plus ``trainer.json`` (the loop counters and the random ``rngs``); its
    metadata: ``kind`` and ``agent_name`` from ``metadata``, the counters, then ``run`` (the run's config)."""
    trainer = {"format": trainer_format, "loop": asdict(state), "rng": dict(rngs)}

    def write_trainer(directory: Path) -> None:
        (directory / "trainer.json").write_text(json.dumps(trainer, indent=1))

    return write_checkpoint(
        paths.checkpoints,
        state.iteration,
        {**parts, "trainer": write_trainer},
        metadata={
            "kind": metadata["kind"],
            "iteration": state.iteration,
            "episode": state.episode,
            "agent_name": metadata["agent_name"],
            "csv_rows": state.csv_rows,
            **run,
        },
        keep=config.training.keep_checkpoints,
    )


def _load_latest(
    paths: RunPaths, device: str, say: Callable[[str], None]
) -> tuple[LoadedCheckpoint, dict[str, Any], dict[str, Any]] | None:
    """The newest checkpoint that verifies and whose files parse, with its agent and trainer state."""

    def parse(directory: Path) -> tuple[dict[str, Any], dict[str, Any]]:
        trainer = _read_trainer(directory, TRAINER_FORMAT)
        agent_state = torch.load(directory / "agent.pt", map_location=device, weights_only=True)
        if not (directory / "replay" / "replay.json").is_file():
            raise ValueError("replay/replay.json is missing")
        return agent_state, trainer

    found = _latest_usable(paths, say, parse, (OSError, ValueError, KeyError, RuntimeError))
    if found is None:
        return None
    ckpt, (agent_state, trainer) = found
    return ckpt, agent_state, trainer


def _read_trainer(directory: Path, trainer_format: str) -> dict[str, Any]:
    """``trainer.json`` of a checkpoint; ``ValueError`` unless it has format ``trainer_format``."""
    trainer = json.loads((directory / "trainer.json").read_text())
    if trainer.get("format") != trainer_format:
        raise ValueError(f"trainer.json format {trainer.get('format')!r}, expected {trainer_format!r}")
    return trainer


def _latest_usable(
    paths: RunPaths,
    say: Callable[[str], None],
    parse: Callable[[Path], _Parsed],
    errors: tuple[type[Exception], ...],
) -> tuple[LoadedCheckpoint, _Parsed] | None:
    """The newest checkpoint that verifies and that ``parse`` reads without one of ``errors`` (or a JSON
    error), with what it read; the newer, unusable ones are moved aside."""
    parsed: dict[Path, _Parsed] = {}

    def usable(ckpt: LoadedCheckpoint) -> None:
        try:
            parsed[ckpt.path] = parse(ckpt.path)
        except (*errors, json.JSONDecodeError) as error:
            raise CheckpointError(ckpt.path, f"cannot be parsed ({error})") from error

    ckpt = latest_checkpoint(paths.checkpoints, report=say, usable=usable)
    # Newer checkpoints were unusable: move them aside, so this run can write those iterations again.
    for iteration, path in list_checkpoints(paths.checkpoints):
        if ckpt is None or iteration > ckpt.iteration:
            say(f"pushgrasp train: moved the unusable {path.name} aside to {set_aside(path).name}")
    if ckpt is None:
        return None
    return ckpt, parsed[ckpt.path]
