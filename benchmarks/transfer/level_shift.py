"""What the depth filter's levelling took off a heightmap before it counted a table seen at 0, per look.

Until the fix, ``median-level`` estimated the table from the cells in (0, 12 mm) only. Where the table reads
clean or clipped at 0, those are objects' low cells (edges, flat objects), and their median came off every
cell. This resets the work cell in each look (the ``fast`` preset's 4 mm cells, 10 or 3 unknown-test objects) and
compares that levelling, kept here only to measure it, with the package's ``median-level``:

    python -m benchmarks.transfer.level_shift --looks none camouflage wood dark bright-specular noisy-depth \
        camera-off --scenes 30 --out benchmarks/results/level-shift.json
"""

from __future__ import annotations

import argparse

import numpy as np

from benchmarks.common import write_json
from pushgrasp.perception.depth_filter import TABLE_BAND, filter_heightmap, seen_median
from pushgrasp.sim.appearance import APPEARANCES
from pushgrasp.sim.env import PushGraspEnv

SHIFTED = 0.002
"""Metres the flawed levelling takes off beyond the package's at which a scene counts as lowered."""


def flawed_level(height: np.ndarray) -> tuple[np.ndarray, float]:
    """The levelling as it was: the median of the cells in (0, ``TABLE_BAND``) off every cell."""
    low = height[(height > 0) & (height < TABLE_BAND)]
    if not low.size:
        return height.copy(), 0.0
    shift = float(np.median(low))
    return np.clip(height - np.float32(shift), 0.0, None), shift


def measure(look: str, scenes: int, objects: int, resolution: float, seed: int) -> dict[str, float]:
    """Over ``scenes`` resets in ``look``: how often and by how much the flawed levelling lowered the map,
    against the package's levelling, and how many object cells (over 12 mm) each kept."""
    env = PushGraspEnv(resolution=resolution, num_objects=objects, object_set="unknown-test", appearance=look)
    shifts, fixed_shifts, kept_flawed, kept_fixed = [], [], [], []
    try:
        for index in range(scenes):
            env.reset(seed=seed + index)
            color, height = env.cell.observe(env.np_random)  # unfiltered: the env's filter is none
            smooth = seen_median(color, height)
            old, shift = flawed_level(smooth)
            new = filter_heightmap("median-level", color, height)
            shifts.append(shift)
            tall = new > TABLE_BAND
            fixed_shifts.append(float(np.median((smooth - new)[tall])) if tall.any() else 0.0)
            objects_cells = max(int((smooth > TABLE_BAND).sum()), 1)
            kept_flawed.append(int((old > TABLE_BAND).sum()) / objects_cells)
            kept_fixed.append(int((new > TABLE_BAND).sum()) / objects_cells)
    finally:
        env.close()
    shifts_mm = 1000 * np.asarray(shifts)
    excess = shifts_mm - 1000 * np.asarray(fixed_shifts)
    return {
        "scenes": scenes,
        "objects": objects,
        "lowered_share": float(np.mean(excess >= 1000 * SHIFTED)),
        "excess_mm_max": float(excess.max()),
        "flawed_shift_mm_median": float(np.median(shifts_mm)),
        "flawed_shift_mm_max": float(shifts_mm.max()),
        "fixed_shift_mm_median": float(1000 * np.median(fixed_shifts)),
        "object_cells_kept_flawed": float(np.mean(kept_flawed)),
        "object_cells_kept_fixed": float(np.mean(kept_fixed)),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--looks", nargs="+", default=["none", "camouflage", "dark"], choices=sorted(APPEARANCES)
    )
    parser.add_argument("--scenes", type=int, default=30)
    parser.add_argument(
        "--objects",
        type=int,
        nargs="+",
        default=[10, 3],
        help="objects per scene (3: a table nearly cleared)",
    )
    parser.add_argument("--resolution", type=float, default=0.004)
    parser.add_argument(
        "--seed", type=int, default=3000, help="validation scenes, apart from the test tables"
    )
    parser.add_argument("--out", help="write the JSON here")
    args = parser.parse_args(argv)
    rows = [
        measure(look, args.scenes, objects, args.resolution, args.seed) | {"look": look}
        for look in args.looks
        for objects in args.objects
    ]
    print(
        "| look | objects | scenes lowered >= 2 mm more than the fix | most (mm) | flawed, median shift (mm) "
        "| fixed (mm) | object cells kept: flawed / fixed |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for row in rows:
        print(
            f"| {row['look']} | {row['objects']} | {100 * row['lowered_share']:.0f} % | {max(row['excess_mm_max'], 0.0):.1f} "
            f"| {row['flawed_shift_mm_median']:.1f} | {row['fixed_shift_mm_median']:.1f} | "
            f"{100 * row['object_cells_kept_flawed']:.0f} % / {100 * row['object_cells_kept_fixed']:.0f} % |"
        )
    if args.out:
        write_json(args.out, {"command": vars(args), "rows": rows})
        print(f"written to {args.out}")


if __name__ == "__main__":
    main()
