"""A trained agent acting greedily in evaluation, the demo and on a real robot, with the no-retry rule."""

from __future__ import annotations

from typing import Any

import numpy as np

from pushgrasp.agents.policy import Action
from pushgrasp.geometry.workspace import resolution_for_shape
from pushgrasp.sim.rewards import scene_changed

__all__ = ["GreedyAgentPolicy"]


class GreedyAgentPolicy:
    """A trained :class:`~pushgrasp.agents.medqn.MEDQNAgent` acting greedily (argmax of its Q-maps), that
    does not try again where it has just failed.

    A greedy Markov policy that meets the same heightmap again makes the same choice again: after a grasp
    that missed without moving anything (or a fault the simulator undid) it would repeat that grasp until
    the action budget runs out — without this rule the shipped model left 4 of its 30 test tables
    uncleared (BENCHMARKS.md). So, while the scene stays unchanged (VPG's change detector, :func:`~pushgrasp.sim.rewards.scene_changed`,
    between consecutive observations), the pixels within ``repeat_radius`` metres of the actions already
    tried are taken out of the argmax (for that primitive, every rotation); any change of the scene, or a
    new trial (:meth:`reset`), forgets them. ``repeat_radius=0`` gives the plain argmax.
    """

    def __init__(
        self,
        agent: Any,
        name: str = "medqn",
        source: str | None = None,
        env_defaults: dict[str, Any] | None = None,
        repeat_radius: float = 0.02,
    ) -> None:
        if not repeat_radius >= 0:
            raise ValueError(f"repeat_radius must be >= 0 metres, got {repeat_radius!r}")
        self.agent = agent
        self.name = name
        self.source = source
        self.env_defaults: dict[str, Any] = dict(env_defaults or {})
        """The training run's ``robot``, ``resolution``, ``heightmap`` and ``object_set`` (when the checkpoint
        says); evaluation takes the first three as defaults, the demo the object set too."""
        self.heightmap_shape: tuple[int, int] = tuple(agent.heightmap_shape)
        self.num_rotations: int = int(agent.num_rotations)
        self.repeat_radius = float(repeat_radius)
        self._last_obs: dict[str, np.ndarray] | None = None
        """The observation of the latest ``act`` (identity: :meth:`q_maps` reuses its maps)."""
        self._last_q: np.ndarray | None = None
        self._last_depth: np.ndarray | None = None
        self._tried: list[Action] = []
        """Actions taken since the scene last changed."""

    def reset(self) -> None:
        """Forget the tried actions (called at the start of every trial)."""
        self._last_obs, self._last_q, self._last_depth, self._tried = None, None, None, []

    def _resolution(self) -> float:
        return float(self.env_defaults.get("resolution") or resolution_for_shape(self.heightmap_shape))

    def act(self, obs: dict[str, np.ndarray], rng: np.random.Generator) -> Action:
        if self.repeat_radius == 0:
            action, _info = self.agent.act(obs, rng, step=0, greedy=True)
            self._last_obs, self._last_q = obs, self.agent.last_q_maps
            return action
        depth = np.array(obs["depth"], dtype=np.float32)  # a copy: the next observation is compared with it
        if self._last_depth is None or scene_changed(self._last_depth, depth, self._resolution()):
            self._tried = []
        q = self.agent.online.q_maps(obs["color"], depth)
        if not np.isfinite(q).all():
            raise FloatingPointError("the network's Q-maps are not finite; cannot choose an action")
        raw = q  # what q_maps (and the Q-map pictures) show: MASKED_Q would flatten their colour scale
        masked = getattr(self.agent, "masked", None)  # the agent's action set (MEDQNConfig.action_mask)
        if masked is not None:
            q = masked(q, depth)
        choice = np.full_like(q, -np.inf)
        allowed = list(self.agent.primitives)
        choice[allowed] = q[allowed]
        radius = round(self.repeat_radius / self._resolution())
        for tried in self._tried:
            rows = slice(max(0, tried.row - radius), tried.row + radius + 1)
            cols = slice(max(0, tried.col - radius), tried.col + radius + 1)
            choice[tried.primitive, :, rows, cols] = -np.inf
        if not np.isfinite(choice).any():  # everything tried: start over rather than fail
            self._tried = []
            choice[allowed] = q[allowed]
        action = Action(*(int(v) for v in np.unravel_index(int(np.argmax(choice)), choice.shape)))
        self._tried.append(action)
        self._last_obs, self._last_q, self._last_depth = obs, raw, depth
        return action

    def q_maps(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """``[2, R, H, W]`` Q-maps of ``obs`` (those of the last ``act`` when it was for this ``obs``)."""
        if obs is self._last_obs and self._last_q is not None:
            return self._last_q
        return self.agent.online.q_maps(obs["color"], obs["depth"])
