"""How a policy survives tables it was not trained on: each checkpoint on the same clutter tables under the
held-out appearances (``pushgrasp evaluate --appearance NAME``), plus the perturbation that found the gap
(the table's pixels painted brown, a wooden table, on the simulator's own render) and the depth-only block
(a 5 cm block present in the depth map only, on a grey table: does the policy grasp it?).

    python -m benchmarks.transfer.bench_transfer --checkpoint default RUN ... --out benchmarks/results/transfer.json
    python -m benchmarks.transfer.bench_transfer --summarize randomized=A.json,B.json,C.json nominal=D.json ... --out F

The second form puts runs' reports side by side: per group and setting, the tables cleared over its runs and
the mean ± sd over runs of completion, grasp success and its gap to each run's own ``none`` row.

Per checkpoint and setting: tables cleared, completion, grasp success, and the grasp-success gap to its own
``none`` row. Every row plays the same tables (``--seed``, ``--trials``; 10 unknown-test objects each).
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path
from typing import Any

import numpy as np
import torch

from benchmarks.common import time_calls, write_report
from pushgrasp.agents import POLICIES, make_policy
from pushgrasp.agents.policy import Action
from pushgrasp.evaluation.evaluate import EvaluationConfig, evaluate
from pushgrasp.perception.depth_filter import DEPTH_FILTERS
from pushgrasp.runs.loading import load_policy
from pushgrasp.sim.appearance import HELD_OUT, NOMINAL

WOOD = (150, 110, 70)
"""The brown of a wooden table (RGB), on which the model shipped before clears nothing."""
TABLE_BELOW = 0.005
"""Metres: a cell this low is the table's (what the brown paint covers)."""
DEPTH_ONLY_AT = (0.25, 0.75)
"""Where the pretrained tests' depth-only block stands: its top-right corner at a quarter of the rows and three
quarters of the columns."""


class BrownTable:
    """A policy that sees the table's cells of every observation painted brown (the rest as rendered)."""

    name = "brown-table"

    def __init__(self, policy: Any) -> None:
        self.policy = policy

    def __getattr__(self, key: str) -> Any:
        return getattr(self.policy, key)

    def act(self, obs: dict[str, np.ndarray], rng: np.random.Generator) -> Action:
        color = obs["color"].copy()
        color[obs["depth"] < TABLE_BELOW] = WOOD
        return self.policy.act({"color": color, "depth": obs["depth"]}, rng)

    def reset(self) -> None:
        reset = getattr(self.policy, "reset", None)
        if reset is not None:
            reset()


def depth_only_block(policy: Any, at: tuple[float, float] = DEPTH_ONLY_AT) -> dict[str, Any]:
    """The pretrained tests' hand-made table with a 5 cm block in the depth map only (its cells keep the
    grey table's colour): the policy's first action, and whether it is a grasp within 2 cm of the block.
    ``at``: the block's top-right corner as fractions of the rows and columns (:data:`DEPTH_ONLY_AT` by
    default)."""
    h, w = policy.heightmap_shape
    cell = float(policy.env_defaults.get("resolution") or 0.448 / w)
    color = np.empty((h, w, 3), np.uint8)
    color[:] = (71, 71, 76)
    depth = np.zeros((h, w), np.float32)
    half = max(round(0.024 / cell), 1)
    row, col = int(h * at[0]) + half, int(w * at[1]) - half
    depth[row - half : row + half, col - half : col + half] = 0.05
    if hasattr(policy, "reset"):
        policy.reset()
    action = policy.act({"color": color, "depth": depth}, np.random.default_rng(0))
    off = cell * float(np.hypot(action.row - (row - 0.5), action.col - (col - 0.5)))
    return {
        "action": [action.primitive, action.rotation, action.row, action.col],
        "metres_from_centre": off,
        "grasped": bool(action.primitive == 1 and off <= 0.02),
    }


def look_cost(resets: int = 10, frames: int = 20) -> dict[str, dict[str, float]]:
    """Wall seconds of a reset (10 blocks) and of one observation, with nothing drawn, with training's draws and
    with the wooden table: what randomisation costs a training step, as ratios measured in one run."""
    from pushgrasp.sim.env import PushGraspEnv

    cost = {}
    for name in (NOMINAL, "randomized", "wood"):
        env = PushGraspEnv(resolution=0.004, appearance=name)
        seeds = iter(range(resets))
        try:
            reset = time_calls(lambda e=env, s=seeds: e.reset(seed=next(s)), resets)
            observe = time_calls(lambda e=env: e.cell.observe(e.np_random), frames)
        finally:
            env.close()
        cost[name] = {"reset_s": reset["median_s"], "observe_s": observe["median_s"]}
    for row in cost.values():
        row["reset_ratio"] = row["reset_s"] / cost[NOMINAL]["reset_s"]
        row["observe_ratio"] = row["observe_s"] / cost[NOMINAL]["observe_s"]
    return cost


def run_setting(who: str, policy: Any, appearance: str, brown: bool, args: argparse.Namespace) -> dict:
    rule = who in POLICIES
    config = EvaluationConfig(
        protocol="clutter",
        agent=who if rule else None,
        checkpoint=None if rule else who,
        trials=args.trials,
        objects=args.objects,
        seed=args.seed,
        object_set="unknown-test",
        appearance=appearance,
        depth_filter=args.depth_filter,
        action_mask=None if rule else args.action_mask,
        torch_threads=args.torch_threads,
        progress=False,
    )
    if rule:
        policy = make_policy(who, resolution=args.resolution)
    result = evaluate(config, policy=BrownTable(policy) if brown else policy)
    return {
        "tables_cleared": sum(1 for t in result["trials"] if t["cleared"]),
        "trials": len(result["trials"]),
        "completion": result["completion"],
        "grasp_success": result["grasp_success"],
        "action_efficiency": result["action_efficiency"],
        "pushes": sum(t["pushes"] for t in result["trials"]),
    }


def _mean_sd(values: list[float]) -> str:
    if not values:
        return "–"
    if len(values) == 1:
        return f"{values[0]:.1f}"
    return f"{statistics.fmean(values):.1f} ± {statistics.stdev(values):.1f}"


def summarize(groups: list[str]) -> dict[str, Any]:
    """``NAME=REPORT,REPORT,...`` groups of this script's reports → per group and setting, the figures over runs,
    and the GS gap per table (each run's gap weighted by its tables: a 20- and a 50-table run pooled)."""
    out: dict[str, Any] = {}
    for spec in groups:
        name, _, paths = spec.partition("=")
        if not name or not paths:
            raise SystemExit(f"--summarize takes NAME=REPORT[,REPORT...], got {spec!r}")
        runs = []
        for path in paths.split(","):
            runs.extend(json.loads(Path(path).read_text())["checkpoints"].items())
        settings: dict[str, dict[str, Any]] = {}
        for _, run in runs:
            for setting, row in run["settings"].items():
                into = settings.setdefault(
                    setting,
                    {
                        "cleared": 0,
                        "trials": 0,
                        "completion": [],
                        "gs": [],
                        "gap": [],
                        "gap_tables": [0.0, 0],
                    },
                )
                into["cleared"] += row["tables_cleared"]
                into["trials"] += row["trials"]
                if row["gs_gap"] is not None:
                    into["gap_tables"][0] += row["gs_gap"] * row["trials"]
                    into["gap_tables"][1] += row["trials"]
                into["completion"].append(row["completion"])
                for key, value in (("gs", row["grasp_success"]), ("gap", row["gs_gap"])):
                    if value is not None:
                        into[key].append(value)
        blocks = [
            run["depth_only_block"]["grasped"] for _, run in runs if run["depth_only_block"] is not None
        ]
        out[name] = {
            "runs": [who for who, _ in runs],
            "settings": settings,
            "depth_only_block_grasped": blocks,
        }
        print(f"\n{name} ({len(runs)} runs; depth-only block grasped by {sum(blocks)} of {len(blocks)})")
        print(
            "| setting | tables cleared | completion | grasp success | GS − own | GS − own, per table |\n"
            "| --- | --- | --- | --- | --- | --- |"
        )
        for setting, row in settings.items():
            total, tables = row.pop("gap_tables")
            row["gap_per_table"] = total / tables if tables else None
            per_table = "–" if row["gap_per_table"] is None else f"{row['gap_per_table']:.1f}"
            print(
                f"| {setting} | {row['cleared']} / {row['trials']} | {_mean_sd(row['completion'])} | "
                f"{_mean_sd(row['gs'])} | {_mean_sd(row['gap'])} | {per_table} |"
            )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    who = parser.add_mutually_exclusive_group(required=True)
    who.add_argument(
        "--checkpoint", nargs="+", help="checkpoints (default, run dirs, .pt) or rule agents by name"
    )
    who.add_argument("--summarize", nargs="+", metavar="NAME=REPORT,...", help="put reports side by side")
    parser.add_argument("--resolution", type=float, default=0.004, help="a rule agent's heightmap cell (m)")
    parser.add_argument("--appearances", nargs="+", default=[NOMINAL, *HELD_OUT], help="rendered settings")
    parser.add_argument("--no-brown", action="store_true", help="skip the painted brown table row")
    parser.add_argument(
        "--depth-filter", choices=DEPTH_FILTERS, help="observations' depth filter (default: the checkpoint's)"
    )
    parser.add_argument(
        "--action-mask", help="a checkpoint's action set (default: the one it was trained with)"
    )
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--objects", type=int, default=10, help="unknown-test objects per table")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--torch-threads", type=int, default=1)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--timing", action="store_true", help="also time a reset and an observation per look")
    args = parser.parse_args(argv)
    if args.summarize:
        groups = summarize(args.summarize)
        if args.out is not None:
            write_report(args.out, groups=groups)
            print(f"\nwritten to {args.out}")
        return 0
    torch.set_num_threads(args.torch_threads)
    rows: dict[str, dict[str, Any]] = {}
    cost = look_cost() if args.timing else None
    if cost is not None:
        print(
            "| look | reset (10 blocks, 112²) | × none | observation | × none |\n| --- | --- | --- | --- | --- |"
        )
        for name, row in cost.items():
            print(
                f"| {name} | {row['reset_s'] * 1000:.0f} ms | {row['reset_ratio']:.2f} | "
                f"{row['observe_s'] * 1000:.1f} ms | {row['observe_ratio']:.2f} |"
            )
    for checkpoint in args.checkpoint:
        policy = None if checkpoint in POLICIES else load_policy(checkpoint, action_mask=args.action_mask)
        settings = {name: run_setting(checkpoint, policy, name, False, args) for name in args.appearances}
        if not args.no_brown:
            settings["brown table pixels"] = run_setting(checkpoint, policy, NOMINAL, True, args)
        own = settings.get(NOMINAL, {}).get("grasp_success")
        for row in settings.values():
            gs = row["grasp_success"]
            row["gs_gap"] = None if own is None or gs is None else gs - own
        block = None if policy is None else depth_only_block(policy)
        rows[checkpoint] = {"settings": settings, "depth_only_block": block}
        print(f"\n{checkpoint}")
        print("| setting | tables cleared | completion | grasp success | GS − own | pushes |")
        print("| --- | --- | --- | --- | --- | --- |")
        for name, row in settings.items():
            gap = "–" if row["gs_gap"] is None else f"{row['gs_gap']:+.1f}"
            gs = "–" if row["grasp_success"] is None else f"{row['grasp_success']:.1f}"
            print(
                f"| {name} | {row['tables_cleared']} / {row['trials']} | {row['completion']:.1f} | {gs} | {gap} "
                f"| {row['pushes']} |"
            )
        if block is not None:
            off = block["metres_from_centre"] * 100
            print(f"depth-only block: grasped={block['grasped']} ({off:.1f} cm off)")
    if args.out is not None:
        write_report(
            args.out,
            trials=args.trials,
            objects=args.objects,
            seed=args.seed,
            checkpoints=rows,
            look_cost=cost,
        )
        print(f"\nwritten to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
