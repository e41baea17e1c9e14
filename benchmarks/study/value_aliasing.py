"""Can a model tell the last block from one of several? Its value at a lone block, then with a copy of that
block moved ``d`` away — the same pixels apart from the copy.

    python -m benchmarks.study.value_aliasing --models RUN_OR_MODEL [...] [--scenes 12] [--seed 2001000]
        [--out benchmarks/results/value-aliasing.json]

Each scene is a random drop of one object in the model's training simulator (the value probe's settings,
``pushgrasp diagnose``). The value at the block: the largest grasp Q over the block's bounding box (± 3 cells),
all rotations. Then the block's cells of the depth and colour heightmaps are copied ``d`` = 9, 12, 16 and 20
cm away along each axis direction where the copy fits inside the map and clear of the block's bounding box
(mean over those), nothing else changed; reported as the change from the lone block's value, scene by scene.
With one object the most any policy collects is the 1-object bound, with two the 2-object bound
(``sim.rewards.return_bounds``): a model whose values know how many objects are left moves its value at the
block towards the 2-object figure when the copy appears far away; one that judges the block by its
surroundings alone gives the lone block the value of a block among others.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from benchmarks.common import write_report
from pushgrasp.checks import positive_int_arg, seed_arg

DISTANCES = (0.09, 0.12, 0.16, 0.20)
"""Metres between the block and its copy."""
MARGIN = 3
"""Cells around the block's bounding box that count as grasps of it."""


def block_value(agent, color: np.ndarray, depth: np.ndarray, box: tuple[int, int, int, int]) -> float:
    """Largest grasp Q (all rotations) over ``box`` = (r0, r1, c0, c1) widened by :data:`MARGIN`."""
    r0, r1, c0, c1 = box
    q = agent.state_q_maps({"color": color, "depth": depth})
    return float(q[1][:, max(r0 - MARGIN, 0) : r1 + MARGIN, max(c0 - MARGIN, 0) : c1 + MARGIN].max())


def with_copy(color: np.ndarray, depth: np.ndarray, box, occupied: np.ndarray, shift: tuple[int, int]):
    """The heightmaps with the block's occupied cells of ``box`` copied ``shift`` cells away, or ``None``
    where the copy would leave the map or touch the block."""
    r0, r1, c0, c1 = box
    dr, dc = shift
    height, width = depth.shape
    if r0 + dr < 0 or c0 + dc < 0 or r1 + dr > height or c1 + dc > width:
        return None
    cells = occupied[r0:r1, c0:c1]
    target = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
    if occupied[target].any():
        return None
    color, depth = color.copy(), depth.copy()
    color[target][cells] = color[r0:r1, c0:c1][cells]
    depth[target][cells] = depth[r0:r1, c0:c1][cells]
    return color, depth


def measure(source: str, policy, scenes: int, seed: int) -> dict:
    """The lone-block values of ``policy`` (loaded from ``source``) on ``scenes`` one-object tables."""
    from pushgrasp.agents.probe import probe_env
    from pushgrasp.evaluation.diagnose import probe_env_config
    from pushgrasp.sim.rewards import make_reward, return_bounds

    agent = policy.agent
    config = probe_env_config(policy)
    rows = []
    for i in range(scenes):
        env = probe_env(config, agent.num_rotations, 1, max_actions=7)
        try:
            obs, _ = env.reset(seed=seed + i)
        finally:
            env.close()
        color, depth = np.asarray(obs["color"]), np.asarray(obs["depth"], np.float32)
        occupied = depth > agent.config.occupied_height
        rr, cc = np.nonzero(occupied)
        box = (int(rr.min()), int(rr.max()) + 1, int(cc.min()), int(cc.max()) + 1)
        size = [
            round((box[1] - box[0]) * config.resolution * 100, 1),
            round((box[3] - box[2]) * config.resolution * 100, 1),
        ]
        row = {"seed": seed + i, "box_cm": size, "alone": block_value(agent, color, depth, box)}
        for distance in DISTANCES:
            cells = round(distance / config.resolution)
            values = []
            for shift in ((cells, 0), (-cells, 0), (0, cells), (0, -cells)):
                copied = with_copy(color, depth, box, occupied, shift)
                if copied is not None:
                    values.append(block_value(agent, *copied, box))
            row[f"copy_{distance * 100:g}cm"] = float(np.mean(values)) if values else None
        rows.append(row)
        print(f"  {source} scene {i + 1}/{scenes}: " + ", ".join(f"{k} {v:.2f}" for k, v in row.items()
              if k not in ("seed", "box_cm") and v is not None), file=sys.stderr, flush=True)  # fmt: skip
    bounds = make_reward(config.reward).step_bounds()
    gamma = agent.config.gamma
    mean = {"alone": float(np.mean([r["alone"] for r in rows]))}
    for key in (k for k in rows[0] if k.startswith("copy_")):  # paired: each scene against its lone value
        mean[f"{key}_change"] = float(np.mean([r[key] - r["alone"] for r in rows if r[key] is not None]))
    return {
        "source": source,
        "policy": policy.name,
        "gamma": gamma,
        "reward": config.reward,
        "bound_1_object": float(return_bounds(bounds, 1, gamma)[1]),
        "bound_2_objects": float(return_bounds(bounds, 2, gamma)[1]),
        "mean": mean,
        "scenes": rows,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--models", nargs="+", required=True, help="run directories, checkpoints or .pt files"
    )
    parser.add_argument(
        "--scenes", type=positive_int_arg, default=12, help="one-object scenes per model (default 12)"
    )
    parser.add_argument("--seed", type=seed_arg, default=2_001_000, help="first scene seed (default 2001000)")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/value-aliasing.json"))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    from pushgrasp.runs.loading import load_policy

    policies = {}
    for source in args.models:  # every model loads before any is measured: a bad one stops nothing half done
        try:
            policies[source] = load_policy(source, precision="fp32")
        except (ValueError, KeyError, FileNotFoundError) as error:
            parser.error(f"--models {source!r}: {error}")
    models = [measure(source, policy, args.scenes, args.seed) for source, policy in policies.items()]
    columns = [
        "model",
        "policy",
        "bound 1 / 2 objects",
        "lone block",
        *(f"copy {d * 100:g} cm away: change" for d in DISTANCES),
    ]
    print("| " + " | ".join(columns) + " |")
    print("|" + " --- |" * len(columns))
    for m in models:
        values = " | ".join(f"{v:+.2f}" if key != "alone" else f"{v:.2f}" for key, v in m["mean"].items())
        bounds = f"{m['bound_1_object']:.2f} / {m['bound_2_objects']:.2f}"
        print(f"| {m['source']} | {m['policy']} | {bounds} | {values} |")
    print(
        write_report(args.out, scenes=args.scenes, seed=args.seed, distances=list(DISTANCES), models=models)
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
