"""Does a policy grasp a block that only depth shows, wherever it stands? :func:`bench_transfer.depth_only_block`
(a 5 cm block in the depth map only, on the grey table, grasped if the first action is a grasp within 2 cm of
it) at nine places, a 3 × 3 grid that holds the pretrained tests' place (rows ¼, columns ¾). One hand-made
scene is one decision; nine say whether a miss is the policy's or the place's.

    python -m benchmarks.transfer.depth_only_grid --checkpoint A.pt B.pt --out F
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import torch

from benchmarks.common import write_report
from benchmarks.transfer.bench_transfer import DEPTH_ONLY_AT, depth_only_block
from pushgrasp.runs.loading import load_policy

FRACTIONS = (0.25, 0.5, 0.75)
"""The block's top-right corner, as fractions of the rows and of the columns (the grid holds DEPTH_ONLY_AT)."""


def grid(policy: Any) -> dict[str, Any]:
    """The depth-only block at each place of the grid: the probes, and how many were grasped."""
    places = [(r, c) for r in FRACTIONS for c in FRACTIONS]
    probes = [{"at": list(at), **depth_only_block(policy, at)} for at in places]
    return {
        "places": probes,
        "grasped": sum(p["grasped"] for p in probes),
        "tests_place_grasped": probes[places.index(DEPTH_ONLY_AT)]["grasped"],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", nargs="+", required=True, help="checkpoints (default, run dirs, .pt)")
    parser.add_argument("--torch-threads", type=int, default=1)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.torch_threads)
    rows = {}
    for checkpoint in args.checkpoint:
        rows[checkpoint] = found = grid(load_policy(checkpoint))
        print(f"\n{checkpoint}: grasped at {found['grasped']} of {len(found['places'])} places")
        print("| row \\ column | " + " | ".join(f"{c:g}" for c in FRACTIONS) + " |")
        print("| --- |" + " --- |" * len(FRACTIONS))
        for r in FRACTIONS:
            cells = [p for p in found["places"] if p["at"][0] == r]
            marks = [
                f"{'grasped' if p['grasped'] else 'missed'} ({p['metres_from_centre'] * 100:.1f} cm)"
                for p in cells
            ]
            print(f"| {r:g} | " + " | ".join(marks) + " |")
    if args.out is not None:
        write_report(args.out, checkpoints=rows)
        print(f"\nwritten to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
