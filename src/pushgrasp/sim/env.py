"""The Gymnasium environment: one work cell, one discrete pixel-wise action per step.

Observation: ``{"color": uint8 H×W×3, "depth": float32 H×W}`` orthographic heightmaps (depth in metres
above the table). Action: ``MultiDiscrete([2, R, H, W])`` = (primitive 0 push | 1 grasp, rotation k,
row, col); rotation k means the angle k·360°/R along which the push moves and the fingers close.
An episode terminates when the table is clear and is truncated after ``max_actions`` actions. An object a
primitive leaves outside the workspace (off the heightmap, within the cell's ``off_table_margin``) is taken
away and counted in the step's ``info["pushed_out"]`` (``info["success"]``: the table cleared with none
pushed out); beyond the margin it is a fault, undone.
With ``arranged_fraction`` > 0 a drop scene is replaced, per reset and drawn from the reset's seeded rng,
by a generated arrangement (``scene="arranged"``), so the scene stays a function of the seed.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pushgrasp.checks import one_of
from pushgrasp.perception.depth_filter import NO_FILTER
from pushgrasp.sim.appearance import NOMINAL, get_appearance
from pushgrasp.sim.arranged import ARRANGED
from pushgrasp.sim.rewards import PUSH, RewardContext, make_reward, scene_changed
from pushgrasp.sim.workcell import DROP_SCENES, SCENES, WorkCell, WorkCellConfig


class PushGraspEnv(gym.Env):
    """Clear a cluttered table by pushing and grasping."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        robot: str = "floating",
        object_set: str = "blocks",
        scene: str = "random",
        num_objects: int = 10,
        case_file: str | None = None,
        mesh_dir: str | None = None,
        resolution: float = 0.002,
        num_rotations: int = 16,
        max_actions: int = 30,
        reward: str = "paper",
        heightmap_source: str = "ortho",
        gui: bool = False,
        render_mode: str | None = None,
        cell_config: WorkCellConfig | None = None,
        arranged_fraction: float = 0.0,
        appearance: str = NOMINAL,
        depth_filter: str = NO_FILTER,
    ) -> None:
        """``arranged_fraction``: the chance that a reset into a drop scene (``random``, ``same``,
        ``different``) lays out a generated arrangement instead; not applied when reset options name a
        scene or objects. ``appearance``: a name in :data:`pushgrasp.sim.appearance.APPEARANCES` — each reset
        draws the table, object colours, light, camera error, depth artefacts and physics from it (``none``:
        the simulator's own, nothing drawn). ``depth_filter``: what every observation's depth goes through
        before the policy and the primitives read it (:data:`pushgrasp.perception.depth_filter.DEPTH_FILTERS`)."""
        self.randomization = get_appearance(appearance)  # an unknown name fails before a simulator starts
        one_of("scene", scene, SCENES)
        if scene == "case" and not case_file:
            raise ValueError("scene='case' needs case_file=PATH (VPG's test-case format)")
        if not 1 <= num_objects <= 30:
            raise ValueError(f"num_objects must be in 1..30, got {num_objects}")
        if num_rotations < 1:
            raise ValueError(f"num_rotations must be ≥ 1, got {num_rotations}")
        if max_actions < 1:
            raise ValueError(f"max_actions must be ≥ 1, got {max_actions}")
        if not (isinstance(arranged_fraction, int | float) and math.isfinite(arranged_fraction)) or not (
            0.0 <= arranged_fraction <= 1.0
        ):
            raise ValueError(f"arranged_fraction must be in [0, 1], got {arranged_fraction!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        config = cell_config or WorkCellConfig()
        config = replace(
            config,
            robot=robot,
            object_set=object_set,
            mesh_dir=mesh_dir,
            resolution=resolution,
            heightmap_source=heightmap_source,
            depth_filter=depth_filter,
            gui=gui,
        )
        self.reward_fn = make_reward(reward)
        self.scene, self.num_objects, self.case_file = scene, num_objects, case_file
        self.num_rotations, self.max_actions = num_rotations, max_actions
        self.arranged_fraction = float(arranged_fraction)
        self.appearance = appearance
        self.render_mode = render_mode
        self.cell = WorkCell(config)
        height, width = self.cell.workspace.shape
        self.observation_space = spaces.Dict(
            {
                "color": spaces.Box(0, 255, (height, width, 3), np.uint8),
                "depth": spaces.Box(0.0, float(self.cell.workspace.z_max), (height, width), np.float32),
            }
        )
        self.action_space = spaces.MultiDiscrete([2, num_rotations, height, width])
        self._obs: dict[str, np.ndarray] | None = None
        self._actions = 0
        self._pushed_out = 0

    @property
    def workspace(self):
        return self.cell.workspace

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Lay out a new scene. ``options`` may override ``scene``, ``num_objects`` and ``case_file``,
        or give ``object_names`` (a list of names in the object set) to drop exactly those objects."""
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"scene", "num_objects", "case_file", "object_names"}
        if unknown:
            raise ValueError(
                f"unknown reset options {sorted(unknown)}; expected scene, num_objects, case_file, object_names"
            )
        scene = options.get("scene", self.scene)
        case_file = options.get("case_file", self.case_file)
        num_objects = int(options.get("num_objects", self.num_objects))
        object_names = options.get("object_names")
        # Drawn only when enabled, so arranged_fraction=0 leaves every seed's scene as it always was.
        if (
            self.arranged_fraction > 0
            and "scene" not in options
            and object_names is None
            and scene in DROP_SCENES
            and self.np_random.random() < self.arranged_fraction
        ):
            scene = ARRANGED
        self.cell.reset_scene(
            self.np_random,
            scene=scene,
            num_objects=num_objects,
            case_file=case_file,
            object_names=object_names,
        )
        if self.randomization is not None:  # drawn only when on: "none" leaves every seed's episode as it was
            rng = np.random.default_rng(int(self.np_random.integers(2**63)))
            cell = self.cell
            cell.set_look(self.randomization.draw(rng, cell.objects_left, cell.camera_range, cell.camera.fx))
        self.reward_fn.reset()
        self._actions = 0
        self._pushed_out = 0
        self._obs = self._observe()
        info = {
            "objects_left": self.cell.objects_left,
            "success": self.cell.objects_left == 0,
            "scene": self.cell.scene_name,
        }
        return self._obs, info

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        primitive, rotation, row, col = (int(v) for v in np.asarray(action).reshape(4))
        if not self.action_space.contains(np.array([primitive, rotation, row, col], dtype=np.int64)):
            raise ValueError(f"action {action!r} is outside {self.action_space}")
        centers_before = self.cell.object_centers()
        depth_before = self._obs["depth"]
        outcome = self.cell.execute(primitive, rotation, row, col, depth_before, self.num_rotations)
        self._actions += 1
        self._pushed_out += outcome.pushed_out
        obs = self._observe()
        changed = outcome.sim_fault is None and (
            outcome.grasp_success or scene_changed(depth_before, obs["depth"], self.workspace.resolution)
        )
        x, y = self.workspace.pixel_to_world(row, col)
        reward = self.reward_fn(
            RewardContext(
                primitive=primitive,
                grasp_success=outcome.grasp_success,
                push_changed_scene=bool(changed and primitive == PUSH),
                action_xy=(x, y),
                object_centers_before=centers_before,
                objects_left=self.cell.objects_left,
                sim_fault=outcome.sim_fault is not None,
            )
        )
        self._obs = obs
        terminated = self.cell.objects_left == 0
        truncated = not terminated and self._actions >= self.max_actions
        info = {
            "grasp_success": outcome.grasp_success,
            "push_changed_scene": bool(changed and primitive == PUSH),
            "scene_changed": bool(changed),
            "objects_left": self.cell.objects_left,
            "pushed_out": outcome.pushed_out,
            "sim_fault": outcome.sim_fault,
            "primitive": "grasp" if primitive == 1 else "push",
            "executed": outcome.executed,
            "reason": outcome.reason,
            "sim_seconds": outcome.sim_seconds,
            "success": terminated and self._pushed_out == 0,  # cleared by grasping
        }
        return obs, float(reward), terminated, truncated, info

    def _observe(self) -> dict[str, np.ndarray]:
        color, depth = self.cell.observe(self.np_random)
        return {
            "color": np.ascontiguousarray(color, np.uint8),
            "depth": np.ascontiguousarray(depth, np.float32),
        }

    def render(self):
        if self.render_mode == "rgb_array" and self._obs is not None:
            return self._obs["color"].copy()
        return None

    def close(self) -> None:
        self.cell.close()


class PushGraspImageEnv(PushGraspEnv):
    """The ``-v1`` environment: observations in the image convention image libraries expect — ``depth`` as an
    ``H×W×1`` uint8 image of millimetres above the table, clipped at 255 mm (taller than any tabletop pile here;
    Stable-Baselines3's ``check_env`` warns on an ``H×W`` box, and on a float or out-of-[0, 255] image), ``color``
    as it was. The simulator still plans on its metres; the agents of this package read the ``-v0`` form."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        height, width = self.cell.workspace.shape
        self.observation_space = spaces.Dict(
            {
                "color": self.observation_space["color"],
                "depth": spaces.Box(0, 255, (height, width, 1), np.uint8),
            }
        )

    @staticmethod
    def image(observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A ``-v0`` observation in the ``-v1`` form."""
        millimetres = np.clip(np.rint(observation["depth"] * 1000.0), 0, 255).astype(np.uint8)
        return {"color": observation["color"], "depth": millimetres[..., None]}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = super().reset(seed=seed, options=options)
        return self.image(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return self.image(obs), reward, terminated, truncated, info
