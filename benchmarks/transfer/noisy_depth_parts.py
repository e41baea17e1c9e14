"""Which part of ``noisy-depth`` costs a policy, and what a depth filter gives back: :mod:`bench_transfer` with
three more settings — each part of ``noisy-depth`` alone on top of training's draws (``nd-noise``: 3 × the
D435's noise; ``nd-bias``: +5 mm; ``nd-holes``: 90 % of edge and dark pixels lost) — and, with ``--filter``,
every observation changed before the policy and the primitives see it:

* ``plan``: the primitives plan on a 3 × 3 median of the heightmap (the policy sees it raw);
* ``median``: the observation's depth through a 3 × 3 median, holes (height 0) counted as cells;
* ``seen``: a 3 × 3 median over the cells depth reached only (a hole — black, height 0 — counts for nothing):
  ``network.depth_median``'s filter, but numpy's (an even count of seen cells takes the mean of the two middle
  ones, where the network's takes the lower), as the stored results were made.

    python -m benchmarks.transfer.noisy_depth_parts --filter seen --checkpoint M --appearances none noisy-depth \\
        --no-brown --trials 8 --seed 1000 --out F

The filters patch the work cell's ``observe`` or the primitives' planners in this process: a diagnostic, not
the package's behaviour.
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import replace

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.ndimage import median_filter

from benchmarks.transfer import bench_transfer
from pushgrasp.sim import appearance, primitives, workcell

PARTS = {
    "nd-noise": {"depth_noise": (3.0, 3.0)},
    "nd-bias": {"depth_bias": (0.005, 0.005)},
    "nd-holes": {"edge_hole_rate": (0.9, 0.9), "dark_hole_rate": (0.9, 0.9), "dark_below": 60.0},
}
FILTERS = ("none", "plan", "median", "seen")


def seen_median(color: np.ndarray, height: np.ndarray) -> np.ndarray:
    """The 3 × 3 median of the cells depth reached (colour or height non-zero); 0 where none did."""
    seen = (color.max(axis=-1) > 0) | (height > 0)
    windows = sliding_window_view(np.pad(np.where(seen, height, np.nan), 1, mode="edge"), (3, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-hole window: NaN, then 0
        out = np.nanmedian(windows.reshape(*height.shape, 9), axis=-1)
    return np.nan_to_num(out, nan=0.0).astype(np.float32)


def install(kind: str) -> None:
    """Register the parts as appearances and patch in filter ``kind``."""
    appearance.APPEARANCES.update({name: replace(appearance.RANDOMIZED, **p) for name, p in PARTS.items()})
    if kind == "plan":
        for name in ("plan_grasp", "plan_push"):
            plan = getattr(primitives, name)
            setattr(
                primitives,
                name,
                lambda ws, hm, *a, _plan=plan, **k: _plan(
                    ws, median_filter(np.asarray(hm), size=3, mode="nearest"), *a, **k
                ),
            )
    elif kind in ("median", "seen"):
        observe = workcell.WorkCell.observe

        def filtered(self, rng=None):
            color, height = observe(self, rng)
            if kind == "median":
                return color, median_filter(height, size=3, mode="nearest")
            return color, seen_median(color, height)

        workcell.WorkCell.observe = filtered


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    kind = "none"
    if "--filter" in argv:
        at = argv.index("--filter")
        kind = argv[at + 1] if at + 1 < len(argv) else ""
        del argv[at : at + 2]
    if kind not in FILTERS:
        raise SystemExit(f"--filter must be one of {', '.join(FILTERS)}, got {kind!r}")
    install(kind)
    return bench_transfer.main(argv)


if __name__ == "__main__":
    raise SystemExit(main())
