"""The paper's study as a comparison (``pushgrasp study``): every method trained on one budget and seeds,
evaluated on the same scenes under every evaluation below, value-probed and kept in a store.

    pushgrasp study --agents vpg,medqn,heuristic --seeds 1,2,3 [--jobs 2] [--iterations 4000]
        [--work-dir runs/study] [--store docs/results/sim3/study] [--ray-address auto]
    pushgrasp study --agents medqn --trunks densenet121,densenet169,densenet201,fast --seeds 1 [--iterations 500]
    pushgrasp study --tables-only      # rebuild docs/results/sim3/tables.md from the store

A *unit* is one learned agent and seed (trained, then its final checkpoint evaluated under every evaluation of
:data:`EVALUATIONS` and probed for honest values), or one rule agent (evaluated once: its scenes and random
streams come from the evaluation seed alone; at the preset's heightmap resolution, as the learned agents).
The units run through the one study runner (:mod:`pushgrasp.study.compare`) in ``--work-dir``: one at a time,
in ``--jobs`` local processes, or as Ray actors with ``--ray-address`` (a cluster whose nodes share the work
and store directories). Each finished unit is kept in ``--store/<unit>/`` (:mod:`pushgrasp.study.store`), so
the tables can be rebuilt, and more seeds added, in later sessions; a unit stored whole is skipped, a killed
training is resumed from its newest checkpoint, a result is reused when made from the same checkpoint,
settings and simulator version. The final checkpoint is evaluated (no choice of iteration), on evaluation
seed 0, which training never draws.

With ``--trunks`` the units are Table 2's instead: the study's preset with another trunk
(:func:`~pushgrasp.config.presets.with_trunk`), one change from the study's units, trained
:data:`TRUNK_ITERATIONS` by default and evaluated on ``single`` only. At the end
:func:`pushgrasp.study.tables.write_tables` writes the tables and plots from everything stored.
"""

from __future__ import annotations

from pathlib import Path

from pushgrasp.evaluation.protocols import EvalSettings
from pushgrasp.sim.appearance import HELD_OUT, NOMINAL
from pushgrasp.study.plan import CompareConfig, LookSettings
from pushgrasp.study.transfer_table import TRANSFER_PREFIX

__all__ = [
    "EVALUATIONS",
    "ITERATIONS",
    "OVERRIDES",
    "PRESET",
    "TRANSFER_FILTER",
    "TRANSFER_PREFIX",
    "TRANSFER_SEED",
    "TRUNK_EVALUATIONS",
    "TRUNK_ITERATIONS",
    "study_config",
]

PRESET = "fast"
ITERATIONS = 4000
"""The study's training budget, the paper's: with the `fast` preset's narrower trunks a ME-DQN iteration takes
0.62 s on one core here, so two units of 4,000 train side by side in 41 min (2,500 on simulator 2, where it
took 1.6 s)."""
OVERRIDES = ("training.torch_threads=1", "training.eval_every=0")

TRANSFER_SEED = 1000
"""The transfer benchmark's test tables (its validation tables, seed 3000, chose the filter)."""
TRANSFER_FILTER = "median-level-far"

EVALUATIONS: dict[str, EvalSettings] = {
    # VPG's simulated random arrangements: 30 of its blocks dropped at random. VPG's test had no action
    # budget (its no-change rule ends a trial); ours stops at 3 actions per object.
    "vpg-random-30": EvalSettings("clutter", trials=10, objects=30, object_set="blocks", max_actions=90),
    # VPG's 11 hard cases (the package's copies), once each: VPG ran each three times, but here the simulator
    # and a greedy policy are deterministic, so a second and third run only repeat the first.
    "vpg-cases": EvalSettings("cases", trials=1),
    # Table 4: 20 trials of 10 unknown objects, at most 30 actions (the paper's protocol).
    "clutter": EvalSettings("clutter"),
    # Generated arranged scenes (packs, grids, rows against the edge, ...), never drawn in training.
    "arranged": EvalSettings("arranged"),
    # Tight packs: complete grids wider than the stroke, opened by a push or a corner pinch, 20 trials.
    "tight": EvalSettings("tight", trials=20),
    # Table 3: 10 blocks of one shape / of mixed shapes, alternating, 20 trials, at most 30 actions.
    "structure": EvalSettings("structure"),
    # Table 2: one unknown object a trial, cube / cylinder / other in turn, 48 trials, at most 3 attempts.
    "single": EvalSettings("single"),
    # The transfer table: the same 20 clutter tables (the transfer benchmark's test seed) in the nominal look
    # and each look training never draws, depth through the filter these networks are deployed with.
    **{
        f"{TRANSFER_PREFIX}{look}": LookSettings(
            "clutter", trials=20, seed=TRANSFER_SEED, appearance=look, depth_filter=TRANSFER_FILTER
        )
        for look in (NOMINAL, *HELD_OUT)
    },
}
"""Evaluations of every unit by name (evaluation seed 0, the transfer rows' :data:`TRANSFER_SEED`)."""
TRUNK_ITERATIONS = 500
"""Table 2 units' default budget: a DenseNet-121 unit's training fits one core of a 3-hour session here."""
TRUNK_EVALUATIONS = {"single": EVALUATIONS["single"]}
"""Table 2 units are evaluated on single objects only (their decisions are several times the fast trunk's)."""


def study_config(
    agents: tuple[str, ...],
    seeds: tuple[int, ...],
    store: str | Path,
    work_dir: str | Path,
    trunks: tuple[str, ...] | None = None,
    iterations: int | None = None,
) -> CompareConfig:
    """The comparison that is the paper's study (or, with ``trunks``, its Table 2) of ``agents`` at ``seeds``."""
    default = ITERATIONS if trunks is None else TRUNK_ITERATIONS
    return CompareConfig(
        agents=tuple(agents),
        iterations=default if iterations is None else iterations,
        out=str(work_dir),
        seeds=tuple(seeds),
        preset=PRESET,
        overrides=OVERRIDES,
        evaluations=EVALUATIONS if trunks is None else TRUNK_EVALUATIONS,
        trunks=None if trunks is None else tuple(trunks),
        probe=True,
        rule_runs=False,
        store=str(store),
        progress=False,
    )
