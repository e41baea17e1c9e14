"""The real work cell behind the simulator's environment contract (``reset`` / ``step``, the same
observations, actions and ``info`` keys as :class:`pushgrasp.sim.env.PushGraspEnv`), so the evaluation's
trial loop (``run_trial``: per-trial counts, GIFs, Q-map pictures) runs a policy on the real arm unchanged.

A real table is not laid out by ``reset``: a person puts ``num_objects`` objects on it, and ``reset``
looks. An episode ends when the gripper has taken that many out, or the heightmap shows nothing above
``empty_height`` (VPG's real robot ends a trial on an empty table too; objects still counted then are taken
as pushed out of view — inferred from the count the person gave — in ``info["pushed_out"]``, and the table is
not cleared), or after ``max_actions``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from pushgrasp.real.cell import RealWorkCell
from pushgrasp.sim.rewards import RewardContext, VPGReward, scene_changed

__all__ = ["RealPushGraspEnv"]


class RealPushGraspEnv:
    """``run_episode``'s environment on hardware (no Gymnasium spaces: nothing here samples actions)."""

    def __init__(
        self,
        cell: RealWorkCell,
        num_objects: int,
        max_actions: int = 30,
        num_rotations: int = 16,
        empty_height: float = 0.01,
    ) -> None:
        if num_objects < 1 or max_actions < 1 or num_rotations < 1:
            raise ValueError(
                f"num_objects, max_actions and num_rotations must be >= 1, got {num_objects}, {max_actions}, "
                f"{num_rotations}"
            )
        self.cell, self.num_objects, self.max_actions = cell, num_objects, max_actions
        self.num_rotations, self.empty_height = num_rotations, empty_height
        self.workspace = cell.workspace
        self.reward_fn = (
            VPGReward()
        )  # the real table knows no object centres, which the paper's shaping needs
        self._obs: dict[str, np.ndarray] | None = None
        self._left = num_objects
        self._actions = 0

    def _observe(self) -> dict[str, np.ndarray]:
        color, depth = self.cell.observe()
        return {
            "color": np.ascontiguousarray(color, np.uint8),
            "depth": np.ascontiguousarray(depth, np.float32),
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Look at the table as the person left it (``seed`` and ``options`` lay out nothing here)."""
        self._obs = self._observe()
        self._left, self._actions = self.num_objects, 0
        return self._obs, {"objects_left": self._left, "success": self._left == 0}

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        primitive, rotation, row, col = (int(v) for v in np.asarray(action).reshape(4))
        depth_before = self._obs["depth"]
        start = time.perf_counter()
        outcome = self.cell.execute(primitive, rotation, row, col, depth_before, self.num_rotations)
        seconds = time.perf_counter() - start  # the arm's time: the simulator's sim_seconds, here real
        self._actions += 1
        self._left -= int(outcome.grasp_success)
        obs = self._observe()
        changed = outcome.grasp_success or scene_changed(
            depth_before, obs["depth"], self.workspace.resolution
        )
        empty = not bool((obs["depth"] > self.empty_height).any())
        # an empty view with objects still counted: they were pushed out of it, not grasped
        pushed_out = max(self._left, 0) if empty else 0
        self._left -= pushed_out
        terminated = self._left <= 0 or empty
        truncated = not terminated and self._actions >= self.max_actions
        self._obs = obs
        reward = self.reward_fn(
            RewardContext(
                primitive=primitive,
                grasp_success=outcome.grasp_success,
                push_changed_scene=bool(changed and primitive == 0),
                action_xy=self.workspace.pixel_to_world(row, col),
                object_centers_before=np.empty((0, 3)),
                objects_left=max(self._left, 0),
            )
        )
        info = {
            "grasp_success": bool(outcome.grasp_success),
            "push_changed_scene": bool(changed and primitive == 0),
            "scene_changed": bool(changed),
            "objects_left": max(self._left, 0),
            "pushed_out": pushed_out,
            "sim_fault": None,
            "primitive": "grasp" if primitive == 1 else "push",
            "executed": outcome.executed,
            "reason": outcome.reason,
            "sim_seconds": seconds,
            "success": terminated and pushed_out == 0,
        }
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        pass
