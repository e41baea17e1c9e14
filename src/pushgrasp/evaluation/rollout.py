"""Run a policy in the environment for whole episodes and count what happened."""

from __future__ import annotations

import time

import numpy as np
from PIL import Image

from pushgrasp.agents.policy import Policy
from pushgrasp.evaluation.metrics import EpisodeStats
from pushgrasp.evaluation.pictures import draw_action
from pushgrasp.sim.env import PushGraspEnv


def run_episode(
    env: PushGraspEnv,
    policy: Policy,
    seed: int,
    rng: np.random.Generator,
    frames: list[Image.Image] | None = None,
    reset_options: dict | None = None,
    on_step=None,
) -> EpisodeStats:
    """One episode from ``env.reset(seed=seed)``; appends a picture per action to ``frames`` if given."""
    wall_start = time.perf_counter()
    obs, info = env.reset(seed=seed, options=reset_options)
    stats = EpisodeStats(scene=env.scene if not reset_options else str(reset_options.get("scene", env.scene)))
    stats.objects = info["objects_left"]
    if reset_options and "case_file" in reset_options:
        stats.scene = f"case:{reset_options['case_file']}"
    elif env.scene == "case":
        stats.scene = f"case:{env.case_file}"
    terminated = truncated = stats.objects == 0
    while not (terminated or truncated):
        action = policy.act(obs, rng)
        if frames is not None:
            frames.append(
                draw_action(
                    obs["color"],
                    action.primitive,
                    action.rotation,
                    action.row,
                    action.col,
                    env.workspace.resolution,
                    env.num_rotations,
                )
            )
        obs, _reward, terminated, truncated, info = env.step(action.as_array())
        stats.actions += 1
        if action.primitive == 1:
            stats.grasp_attempts += 1
            stats.grasp_successes += int(info["grasp_success"])
        else:
            stats.pushes += 1
        stats.sim_faults += int(info["sim_fault"] is not None)
        stats.sim_seconds += info["sim_seconds"]
        if on_step is not None:
            on_step(info)
    if frames is not None:
        frames.append(
            Image.fromarray(obs["color"]).resize((obs["color"].shape[1] * 2, obs["color"].shape[0] * 2))
        )
    stats.cleared = bool(terminated)
    stats.wall_seconds = time.perf_counter() - wall_start
    return stats
