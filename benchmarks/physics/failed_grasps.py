"""Where does a greedy model's grasp fail? Every failed grasp of an evaluation, with what lay under it.

    python -m benchmarks.physics.failed_grasps --checkpoint RUN [--repeat-radius 0] [--action-mask occupied]
        [--trials 30] [--only 1,5,8] [--out benchmarks/results/failed_grasps.json]

The clutter protocol of ``pushgrasp evaluate`` (10 unknown-test objects, test seed 7 by default: the same
scenes). For each failed grasp: the trial, the action, whether its pixel was occupied in the heightmap the
model saw (height > 1 cm), the nearest object's name, class and centre distance, and whether it repeated the
previous action exactly (a greedy policy on an unchanged scene). Prints a summary per trial with a failure
and overall: failures, on bare table, repeats, by object class, and the trials where one grasp failed ≥ 5
times (the loops that leave a table uncleared under the plain argmax).
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from benchmarks.common import write_report
from pushgrasp.agents.policy import GRASP
from pushgrasp.evaluation.evaluate import make_policy_env, run_trial
from pushgrasp.evaluation.protocols import EvalSettings, make_plan
from pushgrasp.runs.loading import load_policy


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--repeat-radius", type=float, default=0.0)
    parser.add_argument("--action-mask", choices=("none", "occupied"))
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--objects", type=int, default=10)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--object-set", default=None)
    parser.add_argument("--only", help="comma-separated trial indices (default: all)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(1)
    policy = load_policy(args.checkpoint, repeat_radius=args.repeat_radius, action_mask=args.action_mask)
    plan = make_plan(
        EvalSettings(
            protocol="clutter",
            trials=args.trials,
            objects=args.objects,
            seed=args.seed,
            object_set=args.object_set,
        )
    )
    env = make_policy_env(plan, policy)
    occupied = policy.agent.config.occupied_height  # the agent's own threshold (1 cm by default)
    workspace = env.workspace
    only = {int(i) for i in args.only.split(",")} if args.only else None
    failures: list[dict] = []
    per_trial = []
    for trial in plan.trials:
        if only is not None and trial.index not in only:
            continue
        seen: dict[str, object] = {"previous": None}

        def decided(step: int, obs: dict[str, np.ndarray], action, seen=seen) -> None:
            seen["occupied"] = bool(obs["depth"][action.row, action.col] > occupied)

        def stepped(action, obs, reward, info, trial=trial, seen=seen) -> None:
            key = (action.primitive, action.rotation, action.row, action.col)
            if action.primitive == GRASP and not info["grasp_success"]:
                x, y = workspace.pixel_to_world(action.row, action.col)
                cell = env.unwrapped.cell
                nearest = min(
                    (
                        (float(np.hypot(p[0] - x, p[1] - y)), o.spec.name, o.spec.shape_class)
                        for o in cell.objects
                        for p in [cell.client.getBasePositionAndOrientation(o.body_id)[0]]
                    ),
                    default=(float("nan"), "", ""),
                )
                failures.append(
                    {
                        "trial": trial.index,
                        "action": list(key),
                        "occupied": seen["occupied"],
                        "nearest_object": nearest[1],
                        "nearest_class": nearest[2],
                        "nearest_distance_mm": round(nearest[0] * 1000, 1),
                        "repeat": key == seen["previous"],
                        "reason": info.get("reason"),
                    }
                )
            seen["previous"] = key

        stats = run_trial(env, policy, trial, on_step=stepped, on_decision=decided)
        mine = [f for f in failures if f["trial"] == trial.index]
        per_trial.append(
            {
                "trial": trial.index,
                "actions": stats.actions,
                "grasp_successes": stats.grasp_successes,
                "cleared": stats.cleared,
                "failures": len(mine),
                "on_bare_table": sum(not f["occupied"] for f in mine),
                "repeats": sum(f["repeat"] for f in mine),
            }
        )
        if mine:
            t = per_trial[-1]
            objects = Counter(f["nearest_object"] for f in mine).most_common(2)
            print(
                f"trial {trial.index:>2}: {t['actions']} actions, {t['grasp_successes']} grasped, "
                f"{t['failures']} failed grasps ({t['on_bare_table']} on bare table, {t['repeats']} repeats); "
                f"nearest objects {objects}",
                flush=True,
            )
    summary = {
        "trials": len(per_trial),
        "failed_grasps": len(failures),
        "on_bare_table": sum(not f["occupied"] for f in failures),
        "repeats": sum(f["repeat"] for f in failures),
        "by_class": dict(Counter(f["nearest_class"] for f in failures)),
        "trials_not_cleared": sum(not t["cleared"] for t in per_trial),
        "trials_with_one_grasp_failed_5_times": sum(
            max(Counter(tuple(f["action"]) for f in failures if f["trial"] == t["trial"]).values(), default=0)
            >= 5
            for t in per_trial
        ),
    }
    print(summary)
    if args.out is not None:
        write_report(args.out, summary=summary, trials=per_trial, failures=failures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
