"""Where and how a model grasps a lone block or bar on a hand-made table: the geometry a policy must get right
before any score means anything.

    python -m benchmarks.physics.orientation_probe CHECKPOINT [CHECKPOINT ...] [--out FILE]

Each model (any ``--checkpoint`` source) acts greedily (plain argmax, fp32) on 112² observations of the bare
table with a 4.8 cm block at 4 places and a 4.8 × 9.6 cm bar at 4 placements (along world x and y), drawn in
the simulator's colours. Printed per model: the primitive chosen, the distance of the grasp from the object's
centre and, for the bars, how many rotation steps (22.5° each) the closing axis is from across the narrow
side (0: across it; 4: along the bar).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from benchmarks.common import write_report
from pushgrasp.runs.loading import load_policy

TABLE, BLOCK = (71, 71, 76), (73, 113, 156)
"""The table's and a blue VPG block's colours in the simulator's orthographic heightmaps."""
CELL = 0.004
BLOCKS = ((32, 80, 6, 6), (80, 32, 6, 6), (44, 68, 6, 6), (24, 56, 6, 6))
"""(row, col, half rows, half cols) in 4 mm cells."""
BARS = (
    ((40, 72, 6, 12), (4, 12)),
    ((72, 40, 6, 12), (4, 12)),
    ((40, 72, 12, 6), (0, 8)),
    ((72, 40, 12, 6), (0, 8)),
)
"""A bar and the rotations that close across its narrow side (k closes along (cos k·22.5°, sin k·22.5°))."""


def tabletop(row: int, col: int, half_rows: int, half_cols: int) -> dict[str, np.ndarray]:
    color = np.empty((112, 112, 3), np.uint8)
    color[:] = TABLE
    depth = np.zeros((112, 112), np.float32)
    cells = np.s_[row - half_rows : row + half_rows, col - half_cols : col + half_cols]
    color[cells], depth[cells] = BLOCK, 0.05
    return {"color": color, "depth": depth}


def probe(checkpoint: str) -> dict:
    policy = load_policy(checkpoint, repeat_radius=0.0, precision="fp32")
    if policy.heightmap_shape != (112, 112):
        raise SystemExit(
            f"{checkpoint}: the probe is drawn at 112² (4 mm), the model takes {policy.heightmap_shape}"
        )
    rows = []
    for obj, across in [*((b, None) for b in BLOCKS), *BARS]:
        policy.reset()
        action = policy.act(tabletop(*obj), np.random.default_rng(0))
        distance = CELL * float(np.hypot(action.row - (obj[0] - 0.5), action.col - (obj[1] - 0.5)))
        steps = None
        if across is not None:
            steps = min(min((action.rotation - k) % 16, (k - action.rotation) % 16) for k in across)
        rows.append({"object": "bar" if across else "block", "at": list(obj), "primitive": action.primitive,
                     "rotation": action.rotation, "distance_m": distance, "steps_from_across": steps})  # fmt: skip
    bars = [r for r in rows if r["object"] == "bar"]
    return {
        "checkpoint": checkpoint,
        "grasps": sum(r["primitive"] == 1 for r in rows),
        "median_distance_m": float(np.median([r["distance_m"] for r in rows])),
        "bars_across": sum(r["steps_from_across"] == 0 for r in bars),
        "actions": rows,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("checkpoints", nargs="+")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/orientation_probe.json"))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    results = [probe(c) for c in args.checkpoints]
    print(
        "| model | grasps (of 8) | median distance from centre | bars closed across (of 4) | bar steps from across |"
    )
    print("|---|---|---|---|---|")
    for r in results:
        steps = ", ".join(str(a["steps_from_across"]) for a in r["actions"] if a["object"] == "bar")
        print(
            f"| {r['checkpoint']} | {r['grasps']} | {100 * r['median_distance_m']:.1f} cm | {r['bars_across']} | {steps} |"
        )
    print(f"wrote {write_report(args.out, models=results)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
