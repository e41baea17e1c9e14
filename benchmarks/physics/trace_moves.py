"""What each action of an evaluation trial moved: replay trials of ``pushgrasp evaluate`` and print, per action,
its primitive, success, closing angle relative to the nearest block's faces (0°: along them, 45°: across a
corner), its distance to that block's centre, every block it shifted by > 3 mm or turned by > 5°, and the top
speed of the blocks it did not carry away, overall and across the table (>= 1 m/s: ``contact_cases.THROWN_SPEED``;
a block falling 5 cm off a stack lands at 1 m/s, so a throw shows in the sideways speed).

    python -m benchmarks.physics.trace_moves --checkpoint RUN --protocol tight --trials 20 --trace 13
    python -m benchmarks.physics.trace_moves --checkpoint RUN --protocol cases --trace 2,6
    python -m benchmarks.physics.trace_moves --checkpoint RUN --protocol clutter --objects 30 --object-set blocks \
        --trials 10 --max-actions 90 --trace all --quiet --out benchmarks/results/throws-random-30.json

The trial's scene and seeds are the evaluation's (``--seed``, the trial index), so the actions are the ones
its result JSON records. Yaw is read about the world z axis, meaningful for blocks resting upright.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from benchmarks.common import write_report
from pushgrasp.evaluation.evaluate import EvaluationConfig, make_env, make_setup, run_trial
from pushgrasp.evaluation.protocols import PROTOCOLS, make_plan
from pushgrasp.sim.contact_cases import THROWN_SPEED, StepWatch


def _poses(cell) -> dict[int, tuple[np.ndarray, float, str]]:
    out = {}
    for o in cell.objects:
        p, q = cell.client.getBasePositionAndOrientation(o.body_id)
        yaw = math.atan2(2 * (q[3] * q[2] + q[0] * q[1]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))
        out[o.body_id] = (np.array(p), yaw, o.spec.name)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--protocol", default="tight", choices=sorted(PROTOCOLS))
    parser.add_argument("--trials", type=int, help="the evaluation's trial count (default the protocol's)")
    parser.add_argument("--objects", type=int, help="objects per scene (default the protocol's)")
    parser.add_argument("--object-set", help="object set (default the protocol's)")
    parser.add_argument("--max-actions", type=int, help="actions per trial (default the protocol's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--trace", required=True, help="comma-separated trial indices, or all")
    parser.add_argument("--quiet", action="store_true", help="no line per action: the trials' summaries only")
    parser.add_argument("--out", type=Path, help="write every action's moves and top speeds here (JSON)")
    args = parser.parse_args()
    config = EvaluationConfig(
        protocol=args.protocol,
        checkpoint=args.checkpoint,
        trials=args.trials,
        objects=args.objects,
        object_set=args.object_set,
        max_actions=args.max_actions,
        seed=args.seed,
        torch_threads=1,
    )
    try:
        wanted = None if args.trace == "all" else [int(v) for v in args.trace.split(",")]
    except ValueError:
        parser.error(f"--trace must be comma-separated trial indices or all, got {args.trace!r}")
    plan = make_plan(config.settings())
    indices = list(range(len(plan.trials))) if wanted is None else wanted
    if any(not 0 <= i < len(plan.trials) for i in indices):
        parser.error(f"--trace indices must lie in [0, {len(plan.trials)}), got {args.trace!r}")
    setup = make_setup(config, None)
    env = make_env(plan, setup.robot, setup.resolution, setup.num_rotations, setup.heightmap)
    cell, before = env.cell, {}
    records: list[dict] = []

    def decided(_step, _obs, _action) -> None:
        before.update(poses=_poses(cell))
        before["watch"] = StepWatch(cell.client, cell.robot, list(before["poses"])).__enter__()

    def stepped(action, _obs, _reward, info) -> None:
        watch = before.pop("watch")
        watch.__exit__()
        b, after = before["poses"], _poses(cell)
        # What a successful grasp took away moved at the lift's speed: not thrown. Anything else counts,
        # blocks pushed off the table included.
        carried = set(b) - set(after) if info["grasp_success"] else set()
        left = {k: v for k, v in watch.speed.items() if k not in carried}
        top_id = max(left, key=left.get, default=None)
        top = left[top_id] if top_id is not None else 0.0
        x, y = cell.workspace.pixel_to_world(action.row, action.col)
        angle = action.rotation * 360 / setup.num_rotations
        near = min(b, key=lambda k: math.hypot(b[k][0][0] - x, b[k][0][1] - y))
        rel = (angle - math.degrees(b[near][1])) % 90
        moved = []
        for k in after.keys() & b.keys():
            shift = float(np.linalg.norm(after[k][0][:2] - b[k][0][:2])) * 1000
            turn = math.degrees(abs((after[k][1] - b[k][1] + math.pi) % (2 * math.pi) - math.pi))
            if shift > 3 or turn > 5:
                moved.append(f"{b[k][2]}#{k} {shift:.0f} mm {turn:.0f}°")
        records.append({
            "trial": before["trial"], "primitive": "PG"[action.primitive], "success": bool(info["grasp_success"]),
            "moved": moved, "top_speed": top, "top_speed_block": None if top_id is None else b[top_id][2],
            "top_sideways": max((watch.sideways[k] for k in left), default=0.0),
            "top_fall": max((watch.fall[k] for k in left), default=0.0),
        })  # fmt: skip
        if not args.quiet:
            print(
                f"  {'PG'[action.primitive]} success {int(bool(info['grasp_success']))}  angle to faces "
                f"{min(rel, 90 - rel):4.1f}°  {1000 * math.hypot(b[near][0][0] - x, b[near][0][1] - y):3.0f} mm "
                f"from the nearest centre  top speed {top:.2f} m/s  moved: {', '.join(moved) or '-'}"
            )

    try:
        for i in indices:
            before["trial"] = i
            if not args.quiet:
                print(f"trial {i} ({plan.trials[i].scene})")
            run_trial(env, setup.policy, plan.trials[i], on_decision=decided, on_step=stepped)
            mine = [r for r in records if r["trial"] == i]
            print(
                f"trial {i}: {len(mine)} actions, top speed of a block not carried "
                f"{max((r['top_speed'] for r in mine), default=0.0):.2f} m/s"
            )
    finally:
        env.close()
    # A block falls 5 cm off a stack at 1 m/s (a carried support): the sideways speed is what a throw adds.
    thrown = sum(r["top_speed"] >= THROWN_SPEED for r in records)
    sideways = sum(r["top_sideways"] >= THROWN_SPEED for r in records)
    top = max((r["top_speed"] for r in records), default=0.0)
    print(
        f"{len(records)} actions in {len(indices)} trial(s): {thrown} moved a block not carried at >= "
        f"{THROWN_SPEED} m/s, {sideways} at >= {THROWN_SPEED} m/s across the table (top speed {top:.2f} m/s)"
    )
    if args.out:
        write_report(
            args.out, actions=records, thrown=thrown, thrown_sideways=sideways, top_speed=top, trials=indices
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
