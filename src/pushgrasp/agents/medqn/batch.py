"""Replay batches as the ME-DQN agent reads them: colour and depth decoded from the replay's raw storage
(uint8 colour, uint16 depth in 0.1 mm units) or taken as decoded, and the just-executed transition as a
batch of one (:func:`single_transition`, for ``train_on_current``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from pushgrasp.agents.policy import Action
from pushgrasp.replay.prioritized import ReplaySample
from pushgrasp.replay.storage import DEPTH_UNIT_M

__all__ = ["color_uint8", "depth_metres", "single_transition"]


def color_uint8(color: np.ndarray) -> np.ndarray:
    """Replay colour (uint8 raw, or decoded float in [0, 1]) → uint8 for the network."""
    color = np.asarray(color)
    if color.dtype == np.uint8:
        return color
    if np.issubdtype(color.dtype, np.floating):
        return np.rint(np.clip(color, 0.0, 1.0) * 255.0).astype(np.uint8)
    raise ValueError(f"colour must be uint8 or float in [0, 1], got {color.dtype}")


def depth_metres(depth: np.ndarray) -> np.ndarray:
    """Replay depth (raw uint16 0.1 mm units, float16 or float32 metres) → float32 metres."""
    depth = np.asarray(depth)
    if depth.dtype == np.uint16:
        return depth.astype(np.float32) * np.float32(DEPTH_UNIT_M)
    if np.issubdtype(depth.dtype, np.floating):
        return depth.astype(np.float32, copy=False)
    raise ValueError(f"depth must be uint16 (0.1 mm units) or float metres, got {depth.dtype}")


def single_transition(
    obs: dict[str, np.ndarray],
    action: Action | np.ndarray | Sequence[int],
    reward: float,
    next_obs: dict[str, np.ndarray],
    terminated: bool,
    truncated: bool = False,
    extras: dict[str, Any] | None = None,
    index: int = -1,
) -> ReplaySample:
    """One just-executed transition as a batch of one (``train_on_current``): env observations (``color``
    uint8 H×W×3, ``depth`` float32 metres), importance weight 1, ``indices = [index]`` (the replay index
    ``add_step`` returned, for ``update_priorities``; −1 if none). ``extras``: scalars by name, e.g.
    ``{"scene_changed": info["scene_changed"], "grasp_success": info["grasp_success"]}``."""
    a = np.asarray(action.as_array() if isinstance(action, Action) else action, dtype=np.int64).reshape(-1)
    if a.shape != (4,):
        raise ValueError(f"action must be (primitive, rotation, row, col), got {a.tolist()}")
    for name, o in (("obs", obs), ("next_obs", next_obs)):
        if "color" not in o or "depth" not in o:
            raise ValueError(f"{name} must have 'color' and 'depth', got keys {sorted(o)}")
    return ReplaySample(
        obs_color=np.asarray(obs["color"])[None],
        obs_depth=np.asarray(obs["depth"], dtype=np.float32)[None],
        actions=a[None],
        rewards=np.array([reward], dtype=np.float32),
        next_obs_color=np.asarray(next_obs["color"])[None],
        next_obs_depth=np.asarray(next_obs["depth"], dtype=np.float32)[None],
        terminated=np.array([bool(terminated)]),
        truncated=np.array([bool(truncated)]),
        indices=np.array([int(index)], dtype=np.int64),
        weights=np.ones(1, dtype=np.float32),
        extras={k: np.asarray([v]) for k, v in (extras or {}).items()},
    )
