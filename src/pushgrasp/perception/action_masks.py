"""Which pixels of a Q-map are actions at all (``MEDQNConfig.action_mask``): pure numpy on heightmaps.

With ``"none"`` (VPG) every primitive × rotation × pixel is an action, empty table included. With
``"occupied"`` a grasp must be centred on a cell whose height exceeds ``occupied_height`` (something to
close on), and a push must start within ``push_mask_radius`` of such a cell (something to move). The greedy
choice, the Boltzmann policy and ``V(s′)`` in the targets all range over the same set, so no target is a
maximum over tens of thousands of empty-table pixels the network never learns about — under the plain argmax
those were where it got stuck: 4 of 5 tables a seed failed to clear ended in 15–24 identical grasps 11–13 cm
from every object (BENCHMARKS.md, "The action set"). A heightmap with nothing above ``occupied_height`` allows
everything (an empty-looking table must still get an action)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from pushgrasp.checks import one_of

__all__ = ["ACTION_MASKS", "MASKED_Q", "check_action_mask", "mask_q", "valid_actions"]

ACTION_MASKS = ("none", "occupied")
"""The action sets :func:`valid_actions` knows (``MEDQNConfig.action_mask``)."""

MASKED_Q = -1.0e6
"""Q given to pixels outside the action set: finite (the Boltzmann maths stays free of ``inf − inf``) and far
below any return (``exp((MASKED_Q − max)/η)`` is exactly 0 in float64 for any η ≤ 10)."""


def check_action_mask(value: object) -> str:
    """``value`` if it names an action set (:data:`ACTION_MASKS`), else ``ValueError`` naming it."""
    one_of("action_mask", value, ACTION_MASKS)
    return value  # type: ignore[return-value]


def valid_actions(depth: np.ndarray, occupied_height: float, push_radius_cells: int) -> np.ndarray:
    """``[2, H, W]`` bool (push, grasp) for a heightmap ``depth [H, W]``, or ``[B, 2, H, W]`` for ``[B, H, W]``.

    Grasp: the cell is occupied (height > ``occupied_height``). Push: an occupied cell lies within
    ``push_radius_cells`` (Chebyshev distance, cells). All true where nothing is occupied."""
    depth = np.asarray(depth)
    if depth.ndim == 3:
        return np.stack([valid_actions(d, occupied_height, push_radius_cells) for d in depth])
    if depth.ndim != 2:
        raise ValueError(f"depth must be [H, W] or [B, H, W], got shape {depth.shape}")
    if (
        isinstance(push_radius_cells, bool)
        or int(push_radius_cells) != push_radius_cells
        or push_radius_cells < 0
    ):
        raise ValueError(f"push_radius_cells must be an integer >= 0, got {push_radius_cells!r}")
    occupied = depth > occupied_height
    if not occupied.any():
        return np.ones((2, *depth.shape), dtype=bool)
    size = 2 * int(push_radius_cells) + 1
    push = ndimage.maximum_filter(occupied, size=size, mode="constant", cval=False) if size > 1 else occupied
    return np.stack([push, occupied])


def mask_q(q: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``q [2, R, H, W]`` (or ``[B, 2, R, H, W]``) with every pixel outside ``valid [2, H, W]`` (or
    ``[B, 2, H, W]``) set to :data:`MASKED_Q`; a new array."""
    q = np.asarray(q)
    valid = np.asarray(valid, dtype=bool)
    if valid.shape != q.shape[:-3] + q.shape[-2:]:
        raise ValueError(
            f"valid {valid.shape} does not match q {q.shape} (expected {q.shape[:-3] + q.shape[-2:]})"
        )
    return np.where(np.expand_dims(valid, -3), q, np.asarray(MASKED_Q, dtype=q.dtype))
