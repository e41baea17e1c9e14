"""What the one training loop drives: a :class:`Learner` — act, record, learn, checkpoint, restore.

:class:`AgentLearner` is a learning agent (ME-DQN and its variants) with its prioritized replay, optimiser
and random streams; :class:`RuleLearner` is a rule agent (``heuristic``, ``random``) that acts and learns
nothing, so that its grasp-success curve and Table 5 row can be overlaid with the learned agents'. A
remote actor or learner (Ray) plugs in by the same protocol.

**Exact resume.** Every random draw comes from a stream that is checkpointed: a learning agent's own torch
stream (in its ``state_dict``), ``act_rng`` (exploration), ``replay_rng`` (sampling), the global torch
generator; a rule agent's policy stream; and the episode seeds, a pure function of (seed, episode index).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from pushgrasp.agents.medqn import MEDQNAgent, single_transition
from pushgrasp.agents.policy import Action
from pushgrasp.agents.registry import make_rule_policy
from pushgrasp.config.schema import TrainConfig, config_to_dict, save_config
from pushgrasp.io import atomic_write_json
from pushgrasp.replay import PrioritizedReplay, PriorityConfig, ReplaySample, StorageSpec
from pushgrasp.runs.checkpoint import LoadedCheckpoint
from pushgrasp.runs.directory import RunPaths, rule_run_to_dict
from pushgrasp.runs.loading import initialise_from, load_torch_file
from pushgrasp.sim.rewards import make_reward, return_bounds
from pushgrasp.training.episodes import LoopState, Step, episode_value_error
from pushgrasp.training.resume import read_trainer, write_trainer_checkpoint

__all__ = [
    "RULE_TRAINER_FORMAT",
    "TRAINER_FORMAT",
    "AgentLearner",
    "Learner",
    "RuleLearner",
    "build_agent",
    "replay_extras",
    "with_value_bounds",
]

TRAINER_FORMAT = "pushgrasp.trainer-state/1"
RULE_TRAINER_FORMAT = "pushgrasp.rule-trainer-state/1"
_POLICY_STREAM = 0x2B1E  # spawn key of a rule policy's random stream (ties, random actions)


class Learner(Protocol):
    """The part of a training run that is the agent's: the loop owns episodes, logs and the run directory."""

    name: str
    """The agent's name (progress bar, checkpoint metadata)."""
    parse_errors: tuple[type[Exception], ...]
    """What :meth:`parse_checkpoint` raises for an unusable checkpoint (the loop then tries an older one)."""

    def write_run_config(self, paths: RunPaths) -> None:
        """The run's ``config.json``."""

    def parse_checkpoint(self, directory: Path) -> Any:
        """Read this learner's parts of a checkpoint (raising one of :attr:`parse_errors` if unusable)."""

    def restore(self, ckpt: LoadedCheckpoint, parsed: Any, paths: RunPaths) -> LoopState:
        """Continue from ``ckpt`` (what :meth:`parse_checkpoint` read); the loop's counters."""

    def start_fresh(self, paths: RunPaths, say: Callable[[str], None]) -> None:
        """Start a new run (no checkpoint)."""

    def begin_episode(self, obs: dict[str, np.ndarray]) -> None:
        """An episode starts with ``obs``."""

    def act(self, obs: dict[str, np.ndarray], iteration: int) -> tuple[Action, dict[str, Any] | None]:
        """The action, and the decision's figures (``None`` for a rule agent)."""

    def record(self, state: LoopState, step: Step) -> None:
        """The executed step (into the replay, for a learning agent)."""

    def learn(self, state: LoopState, say: Callable[[str], None]) -> dict[str, float]:
        """This iteration's gradient steps; their metrics for the log (``{}``: none)."""

    def columns(
        self, state: LoopState, act_info: dict[str, Any] | None, episode_over: bool
    ) -> dict[str, Any]:
        """The learner's own CSV columns of this iteration (after :meth:`record`)."""

    def save(self, paths: RunPaths, config: TrainConfig, state: LoopState) -> Path:
        """A checkpoint of everything an exact resume needs; its directory."""

    def close(self) -> None:
        """Release files (the replay's)."""


# ------------------------------------------------------------------------------------------ learning agent


def _streams(seed: int) -> dict[str, np.random.Generator | int]:
    """Independent random streams of a run, all from ``seed``."""
    agent_seq, act_seq, replay_seq, torch_seq = np.random.SeedSequence(seed).spawn(4)
    return {
        "agent_seed": int(agent_seq.generate_state(1)[0] & 0x7FFFFFFF),
        "act_rng": np.random.default_rng(act_seq),
        "replay_rng": np.random.default_rng(replay_seq),
        "torch_seed": int(torch_seq.generate_state(1)[0]),
    }


def training_device(config: TrainConfig) -> str:
    """``training.device`` resolved (``auto``: CUDA when torch sees it); ``ValueError`` for absent CUDA."""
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
        device=device or training_device(config),
        seed=seed,
        run_steps=config.training.iterations,
    )


def make_replay(config: TrainConfig, directory: Path) -> PrioritizedReplay:
    """An empty prioritized replay in ``directory`` for ``config``'s heightmaps."""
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


def replay_extras(info: Mapping[str, Any]) -> dict[str, Any]:
    """A step's replay extra fields (:func:`make_replay`) from the environment's ``info``."""
    return {
        "grasp_success": bool(info["grasp_success"]),
        "push_changed_scene": bool(info["push_changed_scene"]),
        "scene_changed": bool(info["scene_changed"]),
        "objects_left": int(info["objects_left"]),
    }


_LEARN_METRICS = ("loss", "mean_q", "target_q", "grad_norm", "td_abs", "clamped", "lr")


class AgentLearner:
    """A learning agent (``config.agent_name``, a variant of ``MEDQN_VARIANTS``) and its replay."""

    parse_errors = (OSError, ValueError, KeyError, RuntimeError)

    def __init__(self, config: TrainConfig) -> None:
        cfg_t = config.training
        if cfg_t.torch_threads is not None:
            torch.set_num_threads(cfg_t.torch_threads)
        self.device = training_device(config)
        if cfg_t.deterministic:
            if (
                self.device == "cuda"
            ):  # cuBLAS is deterministic only with a fixed workspace (before first use)
                os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
            torch.use_deterministic_algorithms(True, warn_only=True)
        self.config = config
        self.name = config.agent_name
        streams = _streams(cfg_t.seed)
        self._torch_seed = int(streams["torch_seed"])  # type: ignore[arg-type]
        self.act_rng: np.random.Generator = streams["act_rng"]  # type: ignore[assignment]
        self.replay_rng: np.random.Generator = streams["replay_rng"]  # type: ignore[assignment]
        self.agent = build_agent(config, self.device)
        self.replay: PrioritizedReplay | None = None
        self._current: ReplaySample | None = None

    # -- run directory and checkpoints
    def write_run_config(self, paths: RunPaths) -> None:
        save_config(self.config, paths.config)

    def parse_checkpoint(self, directory: Path) -> tuple[dict[str, Any], dict[str, Any]]:
        trainer = read_trainer(directory, TRAINER_FORMAT)
        agent_state = load_torch_file(directory / "agent.pt", self.device)
        if not (directory / "replay" / "replay.json").is_file():
            raise ValueError("replay/replay.json is missing")
        return agent_state, trainer

    def restore(
        self, ckpt: LoadedCheckpoint, parsed: tuple[dict[str, Any], dict[str, Any]], paths: RunPaths
    ) -> LoopState:
        agent_state, trainer = parsed
        self.agent.load_state_dict(agent_state["agent"])
        torch.set_rng_state(agent_state["torch_rng"])
        state = LoopState(**trainer["loop"])
        self.act_rng.bit_generator.state = trainer["rng"]["act"]
        replay_dir = paths.replay(self.config)
        shutil.rmtree(replay_dir, ignore_errors=True)  # the live files ran ahead of the checkpoint
        self.replay = PrioritizedReplay.load(
            ckpt.path / "replay", storage_dir=replay_dir, rng=self.replay_rng
        )
        self._check_replay()
        return state

    def start_fresh(self, paths: RunPaths, say: Callable[[str], None]) -> None:
        torch.manual_seed(self._torch_seed)
        init_from = self.config.training.init_from
        if init_from is not None:
            initialise_from(self.agent, init_from, self.device)
            say(f"networks initialised from {init_from}")
        replay_dir = paths.replay(self.config)
        shutil.rmtree(replay_dir, ignore_errors=True)
        self.replay = make_replay(self.config, replay_dir)
        self._check_replay()

    def _check_replay(self) -> None:
        if self.config.training.bound_targets and "objects_left" not in dict(self._replay.spec.extra_fields):
            raise ValueError(
                "training.bound_targets needs the replay's 'objects_left' field, which this run's replay "
                "(written before it existed) lacks; resume with --set training.bound_targets=false"
            )

    @property
    def _replay(self) -> PrioritizedReplay:
        if self.replay is None:
            raise RuntimeError("the learner has neither started nor been restored")
        return self.replay

    def save(self, paths: RunPaths, config: TrainConfig, state: LoopState) -> Path:
        replay, agent = self._replay, self.agent

        def write_agent(directory: Path) -> None:
            payload = {"agent": agent.state_dict(), "torch_rng": torch.get_rng_state()}
            with open(directory / "agent.pt", "wb") as handle:
                torch.save(payload, handle)

        def write_replay(directory: Path) -> None:
            replay.save(directory / "replay", rng=self.replay_rng)

        return write_trainer_checkpoint(
            paths,
            config,
            state,
            trainer_format=TRAINER_FORMAT,
            rngs={"act": self.act_rng.bit_generator.state, "replay": self.replay_rng.bit_generator.state},
            metadata={"kind": "pushgrasp.training", "agent_name": config.agent_name},
            run={"config": config_to_dict(config)},
            parts={"agent": write_agent, "replay": write_replay},
        )

    def close(self) -> None:
        if self.replay is not None:
            self.replay.close()

    # -- one iteration
    def begin_episode(self, obs: dict[str, np.ndarray]) -> None:
        self._replay.start_episode(obs["color"], obs["depth"])

    def act(self, obs: dict[str, np.ndarray], iteration: int) -> tuple[Action, dict[str, Any]]:
        return self.agent.act(obs, self.act_rng, step=iteration)

    def record(self, state: LoopState, step: Step) -> None:
        info, action, reward = step.info, step.action, step.reward
        extras = replay_extras(info)
        end = (step.terminated, step.truncated)
        color, depth = step.next_obs["color"], step.next_obs["depth"]
        index = self._replay.add_step(action.as_array(), reward, color, depth, *end, **extras)
        self._current = single_transition(step.obs, action, reward, step.next_obs, *end, extras, index)
        state.episode_q.append(
            float(step.act_info["action_q"]) if step.act_info is not None else float("nan")
        )
        state.episode_rewards.append(float(reward))

    def record_remote(self, step: Step, priority: float | None) -> None:
        """A step an actor executed (:mod:`pushgrasp.distributed.apex`), with the initial priority the actor
        computed (its ``|δ|``; ``None``: the replay's largest, as for a local step): stored as a whole
        transition — ``s`` is written again only when it does not continue the replay's latest stored
        observation (another actor's step came between)."""
        action = step.action
        extras = replay_extras(step.info)
        end = (step.terminated, step.truncated)
        replay = self._replay
        obs, next_obs = step.obs, step.next_obs
        index = replay.add(
            obs["color"], obs["depth"], action.as_array(), step.reward, next_obs["color"], next_obs["depth"],
            *end, **extras,
        )  # fmt: skip
        if priority is not None:
            replay.update_priorities(np.array([index]), np.array([priority]))
        self._current = single_transition(obs, action, step.reward, next_obs, *end, extras, index)

    def learn(self, state: LoopState, say: Callable[[str], None]) -> dict[str, float]:
        """Gradient steps of one iteration (none before ``learning_starts``): with ``train_on_current`` one
        on the just-executed transition, then ``gradient_steps`` replayed batches; their mean metrics."""
        config, replay = self.config, self._replay
        if len(replay) < max(config.training.learning_starts, 1):
            return {}
        metrics: dict[str, list[float]] = {}
        beta = replay.beta
        batches: list[ReplaySample | None] = [self._current] if config.training.train_on_current else []
        batches += [None] * config.training.gradient_steps
        for batch in batches:
            if batch is None:  # sampled here, not up front: each batch sees the priorities the last one set
                batch = replay.sample(config.agent.batch_size, self.replay_rng, raw=True)
            if config.training.bound_targets:
                batch = with_value_bounds(batch, config)
            try:
                td_abs, step_metrics = self.agent.train_step(batch)
            except FloatingPointError as error:
                state.nonfinite_steps += 1
                say(f"pushgrasp train: iteration {state.iteration}: {error}")
                continue
            replay.update_priorities(batch.indices, td_abs)
            state.gradient_steps += 1
            for key in _LEARN_METRICS:
                metrics.setdefault(key, []).append(float(step_metrics[key]))
        result = {key: float(np.mean(values)) for key, values in metrics.items()}
        result["beta"] = beta
        return result

    def columns(
        self, state: LoopState, act_info: dict[str, Any] | None, episode_over: bool
    ) -> dict[str, Any]:
        info = act_info or {}
        return {
            "explored": int(info["explored"]),
            "epsilon": info["epsilon"],
            "eta": info["eta"],
            "policy_entropy": info["policy_entropy"],
            "max_q": info["max_q"],
            "action_q": info["action_q"],
            "episode_value_error": episode_value_error(state, self.config.agent.gamma)
            if episode_over
            else None,
            "replay_size": len(self._replay),
        }


# ------------------------------------------------------------------------------------------------ rule agent


class RuleLearner:
    """A rule agent run like a training run: the same episodes, CSV columns and checkpoints, nothing learned
    (the learning columns stay empty, ``explored`` 0); no replay and no evaluation hook (a rule agent acts
    in evaluation as it acts here)."""

    parse_errors = (OSError, ValueError, KeyError, TypeError)

    def __init__(self, agent: str, config: TrainConfig) -> None:
        self.name = agent
        self.config = config
        self.policy = make_rule_policy(
            agent, resolution=config.env.resolution, num_rotations=config.network.rotations
        )
        self.rng = np.random.default_rng(np.random.SeedSequence([config.training.seed, _POLICY_STREAM]))

    def write_run_config(self, paths: RunPaths) -> None:
        atomic_write_json(paths.config, rule_run_to_dict(self.name, self.config))

    def parse_checkpoint(self, directory: Path) -> dict[str, Any]:
        trainer = read_trainer(directory, RULE_TRAINER_FORMAT)
        LoopState(**trainer["loop"])
        if not isinstance(trainer["rng"]["policy"], dict):
            raise ValueError("trainer.json has no policy random state")
        return trainer

    def restore(self, ckpt: LoadedCheckpoint, parsed: dict[str, Any], paths: RunPaths) -> LoopState:
        self.rng.bit_generator.state = parsed["rng"]["policy"]
        return LoopState(**parsed["loop"])

    def start_fresh(self, paths: RunPaths, say: Callable[[str], None]) -> None:
        pass

    def begin_episode(self, obs: dict[str, np.ndarray]) -> None:
        pass

    def act(self, obs: dict[str, np.ndarray], iteration: int) -> tuple[Action, None]:
        return self.policy.act(obs, self.rng), None

    def record(self, state: LoopState, step: Step) -> None:
        pass

    def learn(self, state: LoopState, say: Callable[[str], None]) -> dict[str, float]:
        return {}

    def columns(
        self, state: LoopState, act_info: dict[str, Any] | None, episode_over: bool
    ) -> dict[str, Any]:
        return {"explored": 0}

    def save(self, paths: RunPaths, config: TrainConfig, state: LoopState) -> Path:
        return write_trainer_checkpoint(
            paths,
            config,
            state,
            trainer_format=RULE_TRAINER_FORMAT,
            rngs={"policy": self.rng.bit_generator.state},
            metadata={"kind": "pushgrasp.rule-training", "agent_name": self.name},
            run={"rule_run": rule_run_to_dict(self.name, config)},
            parts={},
        )

    def close(self) -> None:
        pass
