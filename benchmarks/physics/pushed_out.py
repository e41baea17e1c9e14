"""Where do the blocks a trial loses go? Every block an evaluation's actions leave outside the workspace.

    python -m benchmarks.physics.pushed_out --checkpoint CKPT | --agent heuristic
        [--objects 30 --object-set blocks --trials 10 --max-actions 90]    # the study's vpg-random-30
        [--seed 0] [--only 0,3] [--out benchmarks/results/pushed_out.json]
    python -m benchmarks.physics.pushed_out --summarize FILE...    # the summaries again (and of all), current definitions

Replays the ``clutter`` protocol of ``pushgrasp evaluate`` (same scenes, same policy and rule as the study's
evaluations: evaluation seed 0, the no-retry rule) and follows every block through every action, physics
step by physics step. For each block taken away as pushed out (``WorkCell.drop_objects_outside``): the trial,
the action (1-based), its primitive and whether the grasp succeeded, the block's shape, how far it started
from the action's point and from the workspace's edge, how high it rose during the action (a block lifted
with, or on, the grasped one), its top speed, and where it left. The summary counts them by primitive, by
how they left (rose ≥ 1 cm / thrown at ≥ 1 m/s / started within 1 cm of the edge / none of these), and by
shape class.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pybullet
import torch

from benchmarks.common import write_json, write_report
from pushgrasp.agents.policy import GRASP
from pushgrasp.evaluation.evaluate import EvaluationConfig, TrialRunner, make_setup, run_trial
from pushgrasp.evaluation.protocols import make_plan

ROSE = 0.01
"""A block that rose this much during the action went up with (or on) the grasped one."""
NEAR_EDGE = 0.01
"""A block that started this close to the workspace's edge was teetering there."""


FLUNG = 1.0
"""A block that reached this speed (m/s) without rising was thrown, not nudged: a pinch's contact impulse."""
DEFINITIONS = {"rose_m": ROSE, "flung_m_per_s": FLUNG, "near_edge_m": NEAR_EDGE}


def how_it_left(record: dict) -> str:
    """``rose`` (went up with or on the grasped block), else ``flung``, else ``near_edge``, else ``other``."""
    if record["rose_mm"] >= 1000 * ROSE:
        return "rose"
    if record["top_speed"] >= FLUNG:
        return "flung"
    return "near_edge" if record["from_edge_mm"] <= 1000 * NEAR_EDGE else "other"


def summarize(per_trial: list[dict], lost: list[dict]) -> dict:
    return {
        "trials": len(per_trial),
        "pushed_out": sum(t["pushed_out"] for t in per_trial),
        "traced": len(lost),
        "trials_losing_blocks": sum(t["pushed_out"] > 0 for t in per_trial),
        "by_primitive": dict(Counter(r["primitive"] for r in lost)),
        "by_how": dict(Counter(how_it_left(r) for r in lost)),
        "by_class": dict(Counter(r["class"] for r in lost)),
        "from_action_mm_median": float(np.median([r["from_action_mm"] for r in lost])) if lost else None,
    }


def resummarize(path: Path) -> dict:
    """The summary of a written file again, under this script's current definitions (nothing replayed)."""
    document = json.loads(path.read_text())
    document.update(definitions=DEFINITIONS, summary=summarize(document["trials"], document["lost"]))
    write_json(path, document)
    return document["summary"]


class Tracker:
    """Every block's start, highest point and top speed over one action, read after each physics step."""

    def __init__(self, cell: Any) -> None:
        self.cell = cell
        self.start: dict[int, tuple[float, ...]] = {}
        self.top: dict[int, float] = {}
        self.speed: dict[int, float] = {}
        step = cell.client.stepSimulation

        def stepped(*args: Any, **kwargs: Any) -> Any:
            out = step(*args, **kwargs)
            for body in list(self.start):
                try:
                    (_, _, z), _ = cell.client.getBasePositionAndOrientation(body)
                except pybullet.error:  # the grasped block, taken away by the work cell
                    del self.start[body]
                    continue
                self.top[body] = max(self.top[body], z)
                speed = float(np.linalg.norm(cell.client.getBaseVelocity(body)[0]))
                self.speed[body] = max(self.speed[body], speed)
            return out

        cell.client.stepSimulation = stepped  # this client's only: its BulletClient forwards the rest

    def begin(self) -> None:
        self.start = {o.body_id: self.position(o.body_id) for o in self.cell.objects}
        self.top = {body: p[2] for body, p in self.start.items()}
        self.speed = dict.fromkeys(self.start, 0.0)

    def position(self, body: int) -> tuple[float, ...]:
        return tuple(float(c) for c in self.cell.client.getBasePositionAndOrientation(body)[0])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    who = parser.add_mutually_exclusive_group(required=True)
    who.add_argument("--checkpoint")
    who.add_argument("--agent", help="a rule agent (heuristic, random)")
    who.add_argument("--summarize", type=Path, nargs="+", metavar="JSON",
                     help="only recompute the summaries of files this script wrote")  # fmt: skip
    parser.add_argument("--objects", type=int, default=30)
    parser.add_argument("--object-set", default="blocks")
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--max-actions", type=int, default=90)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", help="comma-separated trial indices (default: all)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    if args.summarize:
        trials, lost = [], []
        for path in args.summarize:
            print(path, resummarize(path))
            document = json.loads(path.read_text())
            trials += document["trials"]
            lost += document["lost"]
        if len(args.summarize) > 1:
            print("all", summarize(trials, lost))
        return 0
    torch.set_num_threads(1)
    config = EvaluationConfig(
        protocol="clutter",
        agent=args.agent,
        checkpoint=args.checkpoint,
        trials=args.trials,
        objects=args.objects,
        seed=args.seed,
        object_set=args.object_set,
        max_actions=args.max_actions,
        torch_threads=1,
        progress=False,
    )
    plan = make_plan(config.settings())
    runner = TrialRunner(plan, make_setup(config, None))
    env = runner.env
    cell = env.unwrapped.cell
    workspace = env.workspace
    tracker = Tracker(cell)
    take_away = cell.drop_objects_outside
    only = {int(i) for i in args.only.split(",")} if args.only else None
    lost: list[dict] = []
    per_trial = []
    for trial in plan.trials:
        if only is not None and trial.index not in only:
            continue
        now: dict[str, Any] = {"action": None, "step": 0}

        def taken_away(trial: Any = trial, now: dict[str, Any] = now) -> int:
            action = now["action"]
            for o in cell.objects:
                x, y, z = tracker.position(o.body_id)
                if action is None or workspace.contains(x, y):
                    continue  # at reset the drop takes strays away before the trial: not the policy's
                start = tracker.start[o.body_id]
                ax, ay = workspace.pixel_to_world(action.row, action.col)
                edge = min(
                    start[0] - workspace.x_min,
                    workspace.x_max - start[0],
                    start[1] - workspace.y_min,
                    workspace.y_max - start[1],
                )
                lost.append(
                    {
                        "trial": trial.index,
                        "action": now["step"],
                        "primitive": "grasp" if action.primitive == GRASP else "push",
                        "object": o.spec.name,
                        "class": o.spec.shape_class,
                        "from_action_mm": round(1000 * float(np.hypot(start[0] - ax, start[1] - ay)), 1),
                        "from_edge_mm": round(1000 * edge, 1),
                        "rose_mm": round(1000 * (tracker.top[o.body_id] - start[2]), 1),
                        "top_speed": round(tracker.speed[o.body_id], 3),
                        "start": [round(c, 4) for c in start],
                        "left_at": [round(x, 4), round(y, 4), round(z, 4)],
                    }
                )
            return take_away()

        def decided(step: int, obs: dict[str, np.ndarray], action: Any, now: dict[str, Any] = now) -> None:
            now["action"], now["step"] = action, step + 1
            tracker.begin()

        def stepped(
            action: Any, obs: Any, reward: float, info: dict[str, Any], trial: Any = trial, now: dict = now
        ) -> None:
            for record in lost:
                if record["trial"] == trial.index and record["action"] == now["step"]:
                    record["grasp_success"] = bool(info["grasp_success"])
            tracker.start = {}  # until the next decision (resets are not followed)

        cell.drop_objects_outside = taken_away  # the work cell calls it after every sound primitive
        stats = run_trial(env, runner.policy, trial, on_step=stepped, on_decision=decided)
        mine = [r for r in lost if r["trial"] == trial.index]
        per_trial.append(
            {
                "trial": trial.index,
                "actions": stats.actions,
                "grasp_successes": stats.grasp_successes,
                "pushed_out": stats.pushed_out,
                "traced": len(mine),
                "outcomes": stats.outcomes,
            }
        )
        print(
            f"trial {trial.index:>2}: {stats.actions} actions, {stats.grasp_successes} grasped, "
            f"{stats.pushed_out} pushed out",
            flush=True,
        )
        for r in mine:
            how = "grasp" if r["primitive"] == "grasp" else "push"
            if r["primitive"] == "grasp":
                how += " (succeeded)" if r.get("grasp_success") else " (failed)"
            print(
                f"    action {r['action']}, {how}: {r['object']} ({r['class']}) from {r['from_action_mm']} mm "
                f"of the action, {r['from_edge_mm']} mm of the edge, rose {r['rose_mm']} mm, top speed "
                f"{r['top_speed']} m/s",
                flush=True,
            )

    summary = summarize(per_trial, lost)
    print(summary)
    if args.out is not None:
        write_report(args.out, definitions=DEFINITIONS, summary=summary, trials=per_trial, lost=lost)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
