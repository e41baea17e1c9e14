"""An Ape-X actor: its own work cell, a CPU copy of the online network and its own ε; it acts a chunk of
environment steps at a time and gives each new transition its initial priority.

Actor *i* of N plays the run's episodes *i*, *i* + N, *i* + 2N, … (the scenes of
:func:`pushgrasp.training.episodes.reset_episode`, each in a fresh simulator), so one actor meets the
serial run's scenes in the serial run's order. It explores with the schedule's ε at the run's current
environment step (the learner says which) raised, for N > 1, to the power 1 + α·i/(N−1)
(``distributed.epsilon_spread``, Ape-X's α): actor 0 explores as a serial run does, the last one almost
never. The initial priority of a transition is ``|y − Q(s, a)|`` from the actor's own network: ``Q(s, a)``
is the value it acted on, ``y`` the learner's target (same reward, γ, return bounds, bootstrap rule) with
the actor's network bootstrapping itself (it holds no target network). The network runs once per step:
the Q-maps of ``s′`` that bootstrap the priority are the ones the next action is chosen on (unless new
weights came in between), so the priority costs no forward pass of its own.

An actor restarted after a crash (Ray replays its constructor) is told, with each chunk, the first episode
it may start (``episode_floor``), so it does not repeat the scenes it played before it died.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from pushgrasp.agents.medqn import single_transition
from pushgrasp.agents.policy import Action
from pushgrasp.config.schema import TrainConfig
from pushgrasp.numerics import discounted_returns
from pushgrasp.training.episodes import open_scene
from pushgrasp.training.learners import build_agent, replay_extras, with_value_bounds

__all__ = ["ActorChunk", "ActorStep", "ApexActor", "actor_epsilon"]

_ACTOR_STREAM = 0xAC7
INFO_KEYS = (
    "grasp_success",
    "push_changed_scene",
    "scene_changed",
    "objects_left",
    "pushed_out",
    "sim_fault",
    "sim_seconds",
    "success",
)
"""What of the environment's ``info`` a step carries to the learner (its replay extras and CSV columns)."""


def actor_epsilon(epsilon: float, index: int, actors: int, spread: float) -> float:
    """Ape-X's ε of actor ``index`` of ``actors``: ``epsilon^(1 + spread·index/(actors−1))``; the
    schedule's ``epsilon`` itself for a single actor or ``spread`` 0."""
    if actors < 2 or spread == 0:
        return float(epsilon)
    return float(epsilon ** (1.0 + spread * index / (actors - 1)))


@dataclass(frozen=True)
class ActorStep:
    """One environment step an actor executed, as the learner stores and logs it."""

    obs: dict[str, np.ndarray]
    action: Action
    act_info: dict[str, float]
    reward: float
    next_obs: dict[str, np.ndarray]
    terminated: bool
    truncated: bool
    info: dict[str, Any]
    """The environment's ``info``, :data:`INFO_KEYS` only."""
    priority: float | None
    """The initial ``|δ|`` (module docstring); ``None`` if not finite (the replay's largest is used)."""
    episode: int
    """The run's episode index."""
    episode_step: int
    episode_value_error: float | None
    """At an episode's last step: mean over its steps of Q of the executed action − the discounted return
    achieved (the serial loop's ``episode_value_error``)."""
    episode_summary: dict[str, float] | None
    """At an episode's last step: return, length, cleared, grasp success (TensorBoard's ``episode/``)."""
    act_seconds: float
    env_seconds: float


@dataclass(frozen=True)
class ActorChunk:
    """A chunk of steps and what the learner needs to know about the actor after it."""

    actor: int
    steps: tuple[ActorStep, ...]
    weights_version: int
    """The version of the weights the chunk was acted with."""
    next_episode: int
    """The episode the actor would start next (the learner keeps it for a resume or a restart)."""


class ApexActor:
    """The actor's body (``ray.remote`` wraps it when a run starts, so Ray stays optional)."""

    def __init__(self, config: TrainConfig, index: int, actors: int) -> None:
        # Small arguments only: Ray replays them on a restart, and the weights come with the first chunk.
        torch.set_num_threads(1)  # one CPU per actor; the learner's threads are training.torch_threads
        self.config, self.index, self.actors = config, index, actors
        self.agent = build_agent(config, "cpu")
        self.agent.target = None  # the actor's network bootstraps itself (initial priorities only)
        self.agent.online.eval()
        self.version = -1  # no weights yet
        self.rng = np.random.default_rng(np.random.SeedSequence([config.training.seed, _ACTOR_STREAM, index]))
        self.next_episode = index
        self.env: Any = None
        self.obs: dict[str, np.ndarray] | None = None
        self.episode = -1
        self.obs_q_maps: np.ndarray | None = None
        """The current weights' Q-maps of :attr:`obs`, when the last step computed them."""
        self._q: list[float] = []
        self._rewards: list[float] = []
        self._grasps = self._successes = 0

    def pid(self) -> int:
        """The actor's process id (tests kill it)."""
        return os.getpid()

    def node(self) -> str:
        """The id of the Ray node the actor runs on."""
        import ray  # only ever called inside a Ray actor

        return ray.get_runtime_context().get_node_id()

    def run(
        self,
        steps: int,
        iteration: int,
        episode_floor: int,
        weights: dict[str, Any] | None = None,
        version: int | None = None,
    ) -> ActorChunk:
        """Act ``steps`` environment steps (episodes continue across chunks), the run being at environment
        step ``iteration``; with ``weights`` first load them (publication ``version``)."""
        if weights is not None:
            self.agent.online.load_state_dict(weights)
            self.agent.online.eval()
            self.version = int(version if version is not None else self.version + 1)
            self.obs_q_maps = None  # computed with the old weights
        if self.version < 0:
            raise RuntimeError("the actor has no weights: the learner sends them with its first chunk")
        self.next_episode = max(self.next_episode, episode_floor)
        chunk = [self._step(iteration + k) for k in range(steps)]
        return ActorChunk(self.index, tuple(chunk), self.version, self.next_episode)

    # -- one step
    def _start_episode(self) -> None:
        self.env, self.obs, self.episode = open_scene(self.config, self.env, self.next_episode, self.actors)
        self.next_episode = self.episode + self.actors
        self._q, self._rewards, self._grasps, self._successes = [], [], 0, 0

    def _step(self, iteration: int) -> ActorStep:
        t0 = time.perf_counter()
        if self.obs is None:
            self._start_episode()
        obs = self.obs
        t1 = time.perf_counter()
        cfg = self.config
        epsilon = actor_epsilon(
            self.agent.epsilon(iteration), self.index, self.actors, cfg.distributed.epsilon_spread
        )
        action, act_info = self.agent.act(
            obs, self.rng, step=iteration, epsilon=epsilon, q_maps=self.obs_q_maps
        )
        t2 = time.perf_counter()
        next_obs, reward, terminated, truncated, info = self.env.step(action.as_array())
        t3 = time.perf_counter()
        info = {key: info[key] for key in INFO_KEYS}
        # s′'s maps: the priority's bootstrap and, if the episode goes on, the next decision's
        next_q_maps = None if terminated else self.agent.state_q_maps(next_obs)
        priority = self._priority(
            obs, action, act_info, reward, next_obs, terminated, truncated, info, next_q_maps
        )
        self.obs_q_maps = None if terminated or truncated else next_q_maps
        t4 = time.perf_counter()
        self._q.append(float(act_info["action_q"]))
        self._rewards.append(float(reward))
        self._grasps += int(action.primitive == 1)
        self._successes += int(bool(info["grasp_success"]))
        episode, episode_step = self.episode, len(self._rewards) - 1
        value_error = summary = None
        if terminated or truncated:
            returns = discounted_returns(self._rewards, cfg.agent.gamma)
            value_error = float(np.mean(np.asarray(self._q) - returns))
            summary = {
                "return": float(sum(self._rewards)),
                "length": float(len(self._rewards)),
                "cleared": float(bool(info["success"])),  # empty with every object grasped
                "grasp_success": self._successes / max(self._grasps, 1),
            }
            self.obs = None
        else:
            self.obs = next_obs
        return ActorStep(
            obs, action, act_info, float(reward), next_obs, bool(terminated), bool(truncated), info, priority,
            episode, episode_step, value_error, summary, act_seconds=(t2 - t1) + (t4 - t3),
            env_seconds=(t3 - t2) + (t1 - t0),
        )  # fmt: skip

    def _priority(
        self,
        obs: dict[str, np.ndarray],
        action: Action,
        act_info: dict[str, float],
        reward: float,
        next_obs: dict[str, np.ndarray],
        terminated: bool,
        truncated: bool,
        info: dict[str, Any],
        next_q_maps: np.ndarray | None,
    ) -> float | None:
        extras = replay_extras(info)
        batch = single_transition(obs, action, reward, next_obs, terminated, truncated, extras)
        if self.config.training.bound_targets:
            batch = with_value_bounds(batch, self.config)
        y, _ = self.agent.compute_targets(batch, None if next_q_maps is None else next_q_maps[None])
        priority = abs(float(y[0]) - float(act_info["action_q"]))
        return priority if math.isfinite(priority) else None  # the learner gives it the largest
