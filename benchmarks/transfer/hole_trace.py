"""Where a depth filter's grasps fail on tables that lost their depth, and how much a filter widens objects.

``grasps``: a checkpoint plays ``bench_transfer``'s clutter tables in one look through one filter; each grasp
is kept with what the raw heightmap showed — whether its cell had no depth, and how much of the table (cells
under 5 mm) had none — and the grasps' failures are counted by that share of the table lost. ``--plan-raw``
lets the primitives plan on the raw depth while the policy sees the filtered one (which of the two a filter
costs). ``widening``: per reset in the look, the cells over 1 cm raw and through each filter.

    python -m benchmarks.transfer.hole_trace grasps --checkpoint M --filter median-level --look bright-specular \
        --trials 20 --seed 3000 [--plan-raw] --out F
    python -m benchmarks.transfer.hole_trace widening --look bright-specular --scenes 10 --seed 3000 --out F

A diagnostic: ``--plan-raw`` patches the work cell's ``execute`` in this process.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from benchmarks.common import write_report
from pushgrasp.evaluation.evaluate import EvaluationConfig, evaluate
from pushgrasp.perception.depth_filter import DEPTH_FILTERS, filter_heightmap, seen_cells
from pushgrasp.runs.loading import load_policy
from pushgrasp.sim import workcell
from pushgrasp.sim.env import PushGraspEnv

TABLE_BELOW = 0.005
"""Metres: a raw cell this low is the table's (or a hole's)."""
LOST_BINS = ((0.0, 0.1), (0.1, 0.5), (0.5, 1.01))
"""Shares of the table without depth by which grasps are counted."""
OBJECT_ABOVE = 0.01
"""Metres: a cell this high counts as an object's for the widening."""


class _RawFrames:
    """Keeps the latest raw render of every work cell (before its filter); with ``plan_raw`` the primitives
    plan on it."""

    def __init__(self, plan_raw: bool) -> None:
        self.last: tuple[np.ndarray, np.ndarray] | None = None
        render, execute = workcell.WorkCell._render, workcell.WorkCell.execute
        frames = self

        def rendered(cell, rng):
            color, height = render(cell, rng)
            frames.last = (color.copy(), height.copy())
            return color, height

        def executed(cell, primitive, rotation, row, col, depth, num_rotations=16):
            return execute(cell, primitive, rotation, row, col, frames.last[1], num_rotations)

        workcell.WorkCell._render = rendered
        if plan_raw:
            workcell.WorkCell.execute = executed


class _Recording:
    """The policy, recording per action what the raw heightmap showed at its cell."""

    def __init__(self, policy: Any, frames: _RawFrames) -> None:
        self.policy, self.frames, self.actions = policy, frames, []

    def __getattr__(self, key: str) -> Any:
        return getattr(self.policy, key)

    def reset(self) -> None:
        reset = getattr(self.policy, "reset", None)
        if reset is not None:
            reset()

    def act(self, obs: dict[str, np.ndarray], rng: np.random.Generator):
        action = self.policy.act(obs, rng)
        color, height = self.frames.last
        hole = ~seen_cells(color, height)
        self.actions.append(
            {
                "primitive": action.primitive,
                "on_hole": bool(hole[action.row, action.col]),
                "table_lost": float(hole[height < TABLE_BELOW].mean()),
            }
        )
        return action


def grasps(args: argparse.Namespace) -> dict[str, Any]:
    frames = _RawFrames(args.plan_raw)
    policy = _Recording(load_policy(args.checkpoint), frames)
    config = EvaluationConfig(
        protocol="clutter", checkpoint=args.checkpoint, trials=args.trials, objects=10, seed=args.seed,
        object_set="unknown-test", appearance=args.look, depth_filter=args.filter, torch_threads=1, progress=False,
    )  # fmt: skip
    result = evaluate(config, policy=policy)
    outcomes = "".join(trial["outcomes"] for trial in result["trials"])
    if len(outcomes) != len(policy.actions):
        raise RuntimeError(f"{len(outcomes)} outcomes for {len(policy.actions)} recorded actions")
    tried = [
        dict(a, failed=o in "Ff")
        for a, o in zip(policy.actions, outcomes, strict=True)
        if a["primitive"] == 1
    ]
    rows = []
    for low, high in LOST_BINS:
        group = [g for g in tried if low <= g["table_lost"] < high]
        rows.append({
            "table_lost": [low, min(high, 1.0)], "grasps": len(group),
            "failed_pct": 100 * sum(g["failed"] for g in group) / len(group) if group else None,
            "on_hole_pct": 100 * sum(g["on_hole"] for g in group) / len(group) if group else None,
        })  # fmt: skip
    print(f"{args.checkpoint} {args.look} {args.filter}{' (primitives on raw depth)' if args.plan_raw else ''}: "
          f"GS {result['grasp_success']:.1f}, {len(tried)} grasps")  # fmt: skip
    for row in rows:
        if row["grasps"]:
            low, high = row["table_lost"]
            print(f"  table {100 * low:.0f}-{100 * high:.0f} % lost: {row['grasps']} grasps, "
                  f"{row['failed_pct']:.1f} % failed, {row['on_hole_pct']:.1f} % aimed at a cell without depth")  # fmt: skip
    return {"grasp_success": result["grasp_success"], "grasps": len(tried), "by_table_lost": rows}


def widening(args: argparse.Namespace) -> dict[str, Any]:
    env = PushGraspEnv(object_set="unknown-test", num_objects=10, resolution=0.004, appearance=args.look)
    scenes = []
    try:
        for index in range(args.scenes):
            obs, _ = env.reset(seed=args.seed + index)
            color, height = obs["color"], obs["depth"]
            row = {"seed": args.seed + index, "raw": int((height > OBJECT_ABOVE).sum())}
            for name in DEPTH_FILTERS[1:]:
                row[name] = int((filter_heightmap(name, color, height) > OBJECT_ABOVE).sum())
            scenes.append(row)
    finally:
        env.close()
    keys = ["raw", *DEPTH_FILTERS[1:]]
    mean = {key: float(np.mean([s[key] for s in scenes])) for key in keys}
    print(
        f"{args.look}, {args.scenes} scenes: cells over 1 cm, mean: "
        + ", ".join(f"{k} {v:.0f}" for k, v in mean.items())
    )
    return {"scenes": scenes, "mean": mean}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="part", required=True)
    trace = sub.add_parser("grasps")
    trace.add_argument("--checkpoint", required=True)
    trace.add_argument("--filter", choices=DEPTH_FILTERS, default="none")
    trace.add_argument("--trials", type=int, default=20)
    trace.add_argument("--plan-raw", action="store_true", help="the primitives plan on the raw depth")
    wide = sub.add_parser("widening")
    wide.add_argument("--scenes", type=int, default=10)
    for part in (trace, wide):
        part.add_argument("--look", default="bright-specular")
        part.add_argument("--seed", type=int, default=3000)
        part.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    found = grasps(args) if args.part == "grasps" else widening(args)
    write_report(args.out, **found)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
