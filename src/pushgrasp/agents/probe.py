"""The value probe: are the learned Q-values honest?

A learner can look fine on a learning curve while its values are nonsense (a BatchNorm trunk valued
one-object scenes at 28–60 where no return above 10 exists). The probe runs the greedy policy on a fixed
set of sparse and cluttered scenes (the same every time: seeds from ``seed``) and compares, at every
step, the greedy ``max Q(s, ·)`` with the discounted return the episode then actually achieved from
``s`` (``G_t = Σ_k γ^k r_{t+k}``, cut at the episode's end), grouped by the objects on the table before
the step, beside the largest return any policy could collect from there (:func:`sim.rewards.return_bounds`).
``error = max Q − G``: ≈ 0 for honest values of a policy that meets its own estimates; > 0 is
over-estimation (or a policy that fails where it expected to succeed), < 0 under-estimation. An episode
cut by the action budget has a ``G`` that misses its tail (it biases ``error`` up by at most
``γ^(T−t)·bound``); such steps are counted in ``truncated_steps``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import torch

from pushgrasp.agents.medqn import MEDQNAgent
from pushgrasp.numerics import discounted_returns
from pushgrasp.sim.env import PushGraspEnv
from pushgrasp.sim.rewards import make_reward, return_bounds
from pushgrasp.sim.settings import EnvConfig, env_from

__all__ = ["PROBE_OBJECTS", "format_probe", "probe_env", "probe_values"]

PROBE_OBJECTS: tuple[int, ...] = (1, 2, 3, 5, 10)
"""Objects per probe scene: sparse scenes, where over-estimation showed first, and clutter."""


def probe_env(env: EnvConfig, rotations: int, objects: int, max_actions: int) -> PushGraspEnv:
    """A probe scene's environment: random drops of ``objects`` objects in ``env``'s simulator, whatever its
    training scenes are, so the probe set stays fixed."""
    probe = replace(env, num_objects=objects, scene="random", arranged_fraction=0.0)
    return env_from(probe, rotations, max_actions=max_actions)


def probe_values(
    agent: MEDQNAgent,
    env_config: EnvConfig,
    *,
    objects: Sequence[int] = PROBE_OBJECTS,
    scenes_per_size: int = 2,
    seed: int = 2_000_000,
    on_scene: Callable[[int, int, int, int], None] | None = None,
) -> dict[str, Any]:
    """Greedy episodes on ``scenes_per_size`` scenes of each size in ``objects`` (scene seeds
    ``seed + 1000·n + i``; each at most ``2n + 5`` actions, ≤ 30), and the value table by objects left.

    Returns ``rows`` (one per objects-on-table count: ``steps``, ``mean_max_q``, ``mean_return``,
    ``mean_error``, ``max_max_q``, ``bound`` — the most return possible —, ``above_bound`` — steps whose max Q
    exceeds it —, ``truncated_steps``) and the totals ``steps``, ``mean_error``, ``mean_abs_error``,
    ``above_bound``. ``on_scene(done, total, objects, actions)`` is called after each probe scene (progress)."""
    if scenes_per_size < 1:
        raise ValueError(f"scenes_per_size must be >= 1, got {scenes_per_size}")
    bad = [n for n in objects if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 30]
    if bad or not objects:
        raise ValueError(f"objects must be a non-empty list of integers in 1..30, got {list(objects)}")
    gamma = agent.config.gamma
    bounds = make_reward(env_config.reward).step_bounds()
    records: list[tuple[int, float, float, bool]] = []  # (objects before, max Q, G, truncated episode)
    scenes_done = 0
    rng = np.random.default_rng(seed)  # greedy acting draws nothing; passed for the API
    with torch.random.fork_rng(devices=[]):  # training's torch stream stays untouched
        for n in objects:
            for i in range(scenes_per_size):
                env = probe_env(env_config, agent.num_rotations, n, min(2 * n + 5, 30))
                try:
                    obs, info = env.reset(seed=seed + 1000 * n + i)
                    left = int(info["objects_left"])
                    done = left == 0
                    before, max_q, rewards = [], [], []
                    truncated = False
                    while not done:
                        action, act_info = agent.act(obs, rng, step=0, greedy=True)
                        obs, reward, terminated, truncated, info = env.step(action.as_array())
                        before.append(left)
                        max_q.append(float(act_info["max_q"]))
                        rewards.append(float(reward))
                        left = int(info["objects_left"])
                        done = terminated or truncated
                finally:
                    env.close()
                returns = discounted_returns(rewards, gamma)
                records += [
                    (b, q, g, bool(truncated)) for b, q, g in zip(before, max_q, returns, strict=True)
                ]
                scenes_done += 1
                if on_scene is not None:
                    on_scene(scenes_done, len(objects) * scenes_per_size, n, len(rewards))
    return _summarise(records, bounds, gamma)


def _summarise(records: list[tuple[int, float, float, bool]], bounds, gamma: float) -> dict[str, Any]:
    rows = []
    for n in sorted({r[0] for r in records}):
        group = [r for r in records if r[0] == n]
        q = np.array([r[1] for r in group])
        g = np.array([r[2] for r in group])
        _, high = return_bounds(bounds, n, gamma)
        bound = float(high)
        rows.append(
            {
                "objects": n,
                "steps": len(group),
                "mean_max_q": float(q.mean()),
                "mean_return": float(g.mean()),
                "mean_error": float((q - g).mean()),
                "max_max_q": float(q.max()),
                "bound": bound,
                "above_bound": int((q > bound + 1e-6).sum()),
                "truncated_steps": int(sum(r[3] for r in group)),
            }
        )
    errors = np.array([r[1] - r[2] for r in records]) if records else np.zeros(0)
    return {
        "rows": rows,
        "steps": len(records),
        "mean_error": float(errors.mean()) if errors.size else math.nan,
        "mean_abs_error": float(np.abs(errors).mean()) if errors.size else math.nan,
        "above_bound": int(sum(row["above_bound"] for row in rows)),
    }


def format_probe(result: dict[str, Any]) -> str:
    """The probe's table as text."""
    lines = [
        "objects  steps  mean max Q  mean return  max Q − return  largest max Q  bound  above bound",
    ]
    for r in result["rows"]:
        lines.append(
            f"{r['objects']:>7}  {r['steps']:>5}  {r['mean_max_q']:>10.2f}  {r['mean_return']:>11.2f}  "
            f"{r['mean_error']:>+14.2f}  {r['max_max_q']:>13.2f}  {r['bound']:>5.2f}  {r['above_bound']:>11}"
        )
    lines.append(
        f"all: {result['steps']} steps, mean max Q − return {result['mean_error']:+.2f} "
        f"(mean |·| {result['mean_abs_error']:.2f}), {result['above_bound']} above the bound"
    )
    return "\n".join(lines)
