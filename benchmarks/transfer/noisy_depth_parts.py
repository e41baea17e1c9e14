"""Which part of ``noisy-depth``, ``camera-off`` or ``bright-specular`` costs a policy, and what a depth filter
gives back: :mod:`bench_transfer` with more settings — each part alone on top of training's draws
(``nd-noise``: 3 × the D435's noise; ``nd-bias``: +5 mm; ``nd-holes``: 90 % of edge and dark pixels lost;
``nd-noise-bias``, ``nd-noise-holes``: the noise with one other part; ``co-shift``: the camera 5 mm off its
calibration; ``co-turn``: 1° off; ``bs-light``: 1.6 × the light; ``bs-specular``: specular 0.9; ``bs-shine``:
both, the saturated pixels' depth lost as in training; ``bs-holes``: 90 % of the pixels brighter than 230
lost, in training's light) — and, with ``--filter``, the observations changed before the policy or the
primitives see them:

* ``plan``: the primitives plan on a 3 × 3 median of the heightmap (the policy sees it raw);
* ``median``: the observation's depth through a 3 × 3 median, holes (height 0) counted as cells;
* ``seen``: a 3 × 3 median over the cells depth reached only (``env.depth_filter=median``);
* ``level``: that, then the table put back at height 0 (``env.depth_filter=median-level``, the package's
  filter, which ``bench_transfer --depth-filter`` applies without a patch);
* ``plan-seen``, ``plan-level``: ``seen`` or ``level`` for the primitives only (the policy sees it raw);
* ``level-band``: ``level`` with every cell under 4 mm set to the table;
* ``level-far``: ``level`` with each hole filled from the lowest cell of its window depth reached
  (``env.depth_filter=median-level-far``);
* ``level-keep``: ``level`` but a hole stays a hole (only the cells depth reached are smoothed);
* ``level-fill``: ``level``, and each hole the median filled given the per-channel median colour of the same
  cells (the colour imager sees where depth was lost; the heightmap leaves such a cell black).

    python -m benchmarks.transfer.noisy_depth_parts --filter level --checkpoint M \
        --appearances none nd-noise noisy-depth camera-off --no-brown --trials 20 --seed 3000 --out F

The filters patch the work cell's ``observe`` or ``execute`` in this process: a diagnostic.
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import replace

import numpy as np
from scipy.ndimage import median_filter

from benchmarks.transfer import bench_transfer
from pushgrasp.perception.depth_filter import (
    filter_heightmap,
    level_table,
    seen_cells,
    seen_median,
    seen_windows,
)
from pushgrasp.sim import appearance, primitives, workcell

PARTS = {
    "nd-noise": {"depth_noise": (3.0, 3.0)},
    "nd-bias": {"depth_bias": (0.005, 0.005)},
    "nd-holes": {"edge_hole_rate": (0.9, 0.9), "dark_hole_rate": (0.9, 0.9), "dark_below": 60.0},
    "co-shift": {"camera_shift": (0.005, 0.005), "camera_turn_deg": (0.0, 0.0)},
    "co-turn": {"camera_shift": (0.0, 0.0), "camera_turn_deg": (1.0, 1.0)},
    "bs-light": {"light_intensity": (1.6, 1.6)},
    "bs-specular": {"specular": (0.9, 0.9)},
    "bs-holes": {"bright_hole_rate": (0.9, 0.9), "bright_above": 230.0},
}
PARTS["bs-shine"] = PARTS["bs-light"] | PARTS["bs-specular"]
PARTS |= {f"nd-noise-{part}": PARTS["nd-noise"] | PARTS[f"nd-{part}"] for part in ("bias", "holes")}
FILTERS = (
    "none",
    "plan",
    "median",
    "seen",
    "level",
    "plan-seen",
    "plan-level",
    "level-band",
    "level-far",
    "level-keep",
    "level-fill",
)
BAND = 0.004
"""``level-band``: metres under which a levelled cell is set to the table."""


PACKAGE_FILTER = {
    "seen": "median",
    "plan-seen": "median",
    "level": "median-level",
    "plan-level": "median-level",
    "level-far": "median-level-far",
    "level-fill": "median-level",
}
"""The diagnostic's filters that are the package's (``env.depth_filter``), by the package's name."""


def _kept(color: np.ndarray, height: np.ndarray) -> np.ndarray:
    seen = seen_cells(color, height)
    return level_table(np.where(seen, seen_median(color, height), 0.0).astype(np.float32), seen=seen)


def _fill_color(color: np.ndarray, height: np.ndarray) -> np.ndarray:
    seen = seen_cells(color, height)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-hole window
        median = np.nanmedian(seen_windows(color.astype(np.float32), seen, np.nan), axis=-1)
    out = color.copy()
    fill = ~seen & np.isfinite(median).all(axis=-1)
    out[fill] = np.round(median[fill]).astype(np.uint8)
    return out


def _filtered(kind: str, color: np.ndarray, height: np.ndarray) -> np.ndarray:
    if kind == "level-keep":
        return _kept(color, height)
    if kind == "median":
        return median_filter(height, size=3, mode="nearest")
    if kind == "level-band":
        out = filter_heightmap("median-level", color, height)
        out[out < BAND] = 0.0
        return out
    return filter_heightmap(PACKAGE_FILTER[kind], color, height)


def install(kind: str) -> None:
    """Register the parts as appearances and patch in filter ``kind``."""
    appearance.APPEARANCES.update({name: replace(appearance.RANDOMIZED, **p) for name, p in PARTS.items()})
    if kind == "none":
        return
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
        return
    observe, execute = workcell.WorkCell.observe, workcell.WorkCell.execute
    if not kind.startswith("plan-"):

        def filtered(self, rng=None):
            color, height = observe(self, rng)
            if kind == "level-fill":
                return _fill_color(color, height), _filtered(kind, color, height)
            return color, _filtered(kind, color, height)

        workcell.WorkCell.observe = filtered
        return
    planned: dict[int, np.ndarray] = {}  # per cell: the latest observation, filtered for the primitives

    def observed(self, rng=None):
        color, height = observe(self, rng)
        planned[id(self)] = _filtered(kind, color, height)
        return color, height

    def executed(self, primitive, rotation, row, col, depth, num_rotations=16):
        return execute(self, primitive, rotation, row, col, planned.get(id(self), depth), num_rotations)

    workcell.WorkCell.observe, workcell.WorkCell.execute = observed, executed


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
