"""What a training run does besides learning, every so many iterations: greedy evaluation and the value probe.

Both get an :class:`EvalContext` and must not touch the training state: each uses its own simulators and
generators and runs inside a forked torch random stream.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from pushgrasp.agents.greedy import GreedyAgentPolicy
from pushgrasp.agents.medqn import MEDQNAgent
from pushgrasp.agents.probe import probe_values
from pushgrasp.agents.rollout import run_episode, summarize
from pushgrasp.config.schema import TrainConfig
from pushgrasp.io import atomic_write_json
from pushgrasp.sim.settings import env_from

__all__ = ["EvalContext", "EvalHook", "greedy_evaluation", "probe_hook"]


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


def greedy_evaluation(episodes: int, seed: int, max_actions: int) -> EvalHook:
    """The default evaluation: ``episodes`` greedy episodes on the scenes of seeds ``seed, seed+1, …``
    (the same every time), each in a fresh simulator, ``max_actions`` actions at most. Returns completion,
    grasp success and action efficiency (percent, :mod:`pushgrasp.agents.rollout`'s formulas) and mean return."""

    def evaluate(ctx: EvalContext) -> dict[str, float]:
        policy = GreedyAgentPolicy(ctx.agent, repeat_radius=0)  # the plain argmax: what training learns
        # Random drops, as the docstring promises, whatever mix of scenes the run trains on.
        validation = replace(ctx.config, env=replace(ctx.config.env, arranged_fraction=0.0))
        stats, returns = [], []
        with torch.random.fork_rng(devices=[]):  # whatever happens here, training's torch stream is untouched
            for index in range(episodes):
                env = env_from(validation.env, validation.network.rotations, max_actions=max_actions)
                rewards: list[float] = []
                try:
                    episode, _ = run_episode(
                        env,
                        policy,
                        seed=seed + index,
                        policy_seed=seed,  # greedy acting draws nothing from it
                        scene=ctx.config.env.scene,
                        on_step=lambda _a, _o, reward, _i, out=rewards: out.append(reward),
                    )
                finally:
                    env.close()
                stats.append(episode)
                returns.append(sum(rewards))
        return {**summarize(stats), "return": float(np.mean(returns)), "episodes": float(episodes)}

    return evaluate


def probe_hook() -> Callable[[EvalContext], None]:
    """Run :func:`~pushgrasp.agents.probe.probe_values` and write ``RUN_DIR/probe/iter-NNNNNN.json``
    (atomically; a resumed run that redoes an iteration rewrites it)."""

    def run(ctx: EvalContext) -> None:
        result = {"iteration": ctx.iteration, **probe_values(ctx.agent, ctx.config.env)}
        (ctx.run_dir / "probe").mkdir(exist_ok=True)
        atomic_write_json(ctx.run_dir / "probe" / f"iter-{ctx.iteration:06d}.json", result)

    return run
