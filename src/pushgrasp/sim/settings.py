"""The work cell's settings and the one place a simulator is built from them: an :class:`EnvConfig` (the
``env`` section of a training config, and what evaluation, the demo and ``pushgrasp run`` ask for) and the
network's rotation count → :class:`~pushgrasp.sim.env.PushGraspEnv` (:func:`env_from`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from pushgrasp.checks import int_at_least, one_of
from pushgrasp.geometry.workspace import Workspace
from pushgrasp.perception.depth_filter import DEPTH_FILTERS, NO_FILTER
from pushgrasp.sim.appearance import NOMINAL

if TYPE_CHECKING:
    from pushgrasp.sim.env import PushGraspEnv

__all__ = ["EnvConfig", "env_from"]


@dataclass(frozen=True)
class EnvConfig:
    """The simulated work cell the agent trains in (``pushgrasp.sim.env.PushGraspEnv`` arguments)."""

    robot: str = "floating"
    """Robot by name (``floating`` gripper, fast; or ``ur5``)."""
    object_set: str = "blocks"
    """Object set by name (``blocks``: VPG's toy blocks)."""
    scene: str = "random"
    """Scene kind: ``random`` clutter of mixed shapes (``same``: one shape; ``different``); ``arranged``
    (or ``arranged-<kind>``, ``pushgrasp.sim.arranged.ARRANGEMENTS``) generated arrangements only."""
    num_objects: int = 10
    """Objects dropped per scene (paper: 10)."""
    resolution: float = 0.002
    """Heightmap cell in metres: 0.002 → 224×224 (paper), 0.004 → 112×112."""
    max_actions: int = 10
    """Actions before a training episode is cut off (truncated, still bootstrapped). The paper performs
    "a maximum of 10 operations in each scenario" in training; VPG instead resets only when the table is
    clear (or nothing changes for a while). Here an episode ends when the table is clear (terminated) or
    after ``max_actions`` actions, whichever comes first."""
    reward: str = "paper"
    """Reward function by name (``paper``: Eq. 7 + 8; ``paper-multi``: −2 per step; ``paper-sparse``;
    ``paper-push``: + 5 for a push that changes the scene; ``vpg``)."""
    heightmap_source: str = "ortho"
    """``ortho``: one orthographic render (fast); ``camera``: the simulated RGB-D camera."""
    fresh_sim_per_episode: bool = True
    """Build a new simulator for every episode. PyBullet carries state across scene resets (measured: the
    same seed lays out a different scene depending on the episodes before it), so only a fresh build makes
    an episode a function of its seed — which exact resume needs. Costs ≈ 0.3 s per episode."""
    min_objects: int | None = None
    """If set, each training episode drops a number of objects drawn uniformly from ``min_objects`` …
    ``num_objects`` (a function of the episode's seed). Episodes that start at 10 objects and stop after
    ``max_actions`` rarely reach a sparse table, so a network of local features values one last block like
    a grasp in clutter (≈ 20 where at most 10 is possible); sparse scenes, and the exact targets of their
    final grasps, teach it the difference. ``None``: always ``num_objects``."""
    appearance: str = NOMINAL
    """The work cell's look and physics, drawn per episode (``pushgrasp.sim.appearance.APPEARANCES``):
    ``none`` the simulator's own (VPG's grey table and palette, nothing drawn); ``randomized`` the table's
    colour and texture, object colours, light, camera error, RealSense-like depth and the objects' mass
    and friction, each from its range (the module says where each comes from)."""
    depth_filter: str = NO_FILTER
    """What each observation's depth goes through before the policy and the primitives read it
    (``pushgrasp.perception.depth_filter.DEPTH_FILTERS``): ``none`` the camera's as it is (VPG's);
    ``median`` a 3 × 3 median of the cells depth reached; ``median-level`` that with the table put back at
    height 0; ``median-level-far`` that with each hole filled from the lowest reached cell beside it (the
    RealSense SDK's hole filling)."""
    arranged_fraction: float = 0.0
    """Fraction of training episodes that are generated arranged scenes (tight packs, rows against the
    edge, blocks side by side: ``pushgrasp.sim.arranged``) instead of random drops, chosen per episode from
    the env's seeded RNG (so a scene stays a function of its episode seed). 0 keeps VPG's drops only."""

    def __post_init__(self) -> None:
        int_at_least("env.num_objects", self.num_objects, 1)
        if self.min_objects is not None:
            int_at_least("env.min_objects", self.min_objects, 1)
            if self.min_objects > self.num_objects:
                raise ValueError(
                    f"env.min_objects ({self.min_objects}) must not exceed env.num_objects ({self.num_objects})"
                )
        if not (
            isinstance(self.arranged_fraction, int | float)
            and not isinstance(self.arranged_fraction, bool)
            and 0.0 <= self.arranged_fraction <= 1.0
        ):
            raise ValueError(f"env.arranged_fraction must be in [0, 1], got {self.arranged_fraction!r}")
        if self.num_objects > 30:
            raise ValueError(f"env.num_objects must be in 1..30, got {self.num_objects}")
        int_at_least("env.max_actions", self.max_actions, 1)
        one_of("env.depth_filter", self.depth_filter, DEPTH_FILTERS)
        if not (isinstance(self.resolution, int | float) and 0 < self.resolution <= 0.05):
            raise ValueError(f"env.resolution must be in (0, 0.05] metres, got {self.resolution!r}")

    @property
    def heightmap_shape(self) -> tuple[int, int]:
        """(H, W) of the heightmaps at this resolution."""
        return Workspace(resolution=self.resolution).shape


def env_from(
    env: EnvConfig,
    num_rotations: int,
    *,
    max_actions: int | None = None,
    mesh_dir: str | None = None,
    case_file: str | None = None,
    gui: bool = False,
) -> PushGraspEnv:
    """A simulator built from ``env`` (``max_actions`` overrides its action budget; ``mesh_dir`` and
    ``case_file``: the meshes and VPG test case a scene names; ``gui``: PyBullet's window)."""
    from pushgrasp.sim.env import PushGraspEnv  # here: reading a config does not start PyBullet

    return PushGraspEnv(
        robot=env.robot,
        object_set=env.object_set,
        scene=env.scene,
        num_objects=env.num_objects,
        case_file=case_file,
        mesh_dir=mesh_dir,
        resolution=env.resolution,
        num_rotations=num_rotations,
        max_actions=max_actions or env.max_actions,
        reward=env.reward,
        heightmap_source=env.heightmap_source,
        depth_filter=env.depth_filter,
        gui=gui,
        arranged_fraction=env.arranged_fraction,
        appearance=env.appearance,
    )
