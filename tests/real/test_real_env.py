"""RealPushGraspEnv's counting on a scripted cell: grasps take objects out, an emptied view ends the trial,
and objects still counted then were pushed out of view (not grasped, so the table is not cleared)."""

from __future__ import annotations

import numpy as np

from pushgrasp.agents.policy import Action
from pushgrasp.agents.rollout import run_episode
from pushgrasp.geometry.workspace import Workspace
from pushgrasp.real.env import RealPushGraspEnv
from pushgrasp.sim.workcell import PrimitiveOutcome


class ScriptedCell:
    """A real cell's ``observe``/``execute`` contract: each primitive's outcome and the view after it."""

    def __init__(self, script: list[tuple[bool, bool]]):
        self.workspace = Workspace(resolution=0.008)
        self.script = list(script)
        """(grasped, view empty afterwards) per primitive."""
        self.empty = False

    def observe(self):
        height, width = self.workspace.shape
        depth = np.zeros((height, width), np.float32)
        if not self.empty:
            depth[10:14, 10:14] = 0.03
        return np.zeros((height, width, 3), np.uint8), depth

    def execute(self, primitive, rotation, row, col, depth, num_rotations=16):
        grasped, self.empty = self.script.pop(0)
        return PrimitiveOutcome(primitive, True, grasp_success=grasped, reason="ok")


class Scripted:
    def __init__(self, actions: list[Action]):
        self.actions = list(actions)

    def act(self, obs, rng):
        return self.actions.pop(0)


GRASP, PUSH = Action(1, 0, 12, 12), Action(0, 0, 12, 12)


def test_every_object_grasped_clears_the_table():
    env = RealPushGraspEnv(ScriptedCell([(True, False), (True, True)]), num_objects=2)
    stats, _ = run_episode(env, Scripted([GRASP, GRASP]), seed=0)
    assert (stats.actions, stats.grasp_successes, stats.pushed_out, stats.cleared) == (2, 2, 0, True)


def test_an_emptied_view_with_objects_counted_is_pushed_out_not_cleared():
    env = RealPushGraspEnv(ScriptedCell([(True, False), (False, True)]), num_objects=3)
    stats, _ = run_episode(env, Scripted([GRASP, PUSH]), seed=0)
    assert (stats.actions, stats.grasp_successes, stats.pushed_out, stats.cleared) == (2, 1, 2, False)
