"""A comparison's store: what the tables need of each finished unit, kept whole in ``STORE/<unit>/`` so the
tables can be rebuilt, and seeds added, after the runs themselves (checkpoints with their replay: large) are
gone. :mod:`pushgrasp.study.units` reads it back.

A unit's folder holds ``unit.json`` (agent, seed, trunk, the evaluations' settings, the machine; for a learned
run its iterations, checkpoint, preset and overrides), and for a learned run its ``config.json``, its training
log (``log.csv.gz``) and that log as a VPG session (``vpg/train``); then each evaluation's result
(``results/<evaluation>.json``) and VPG session (``vpg/<evaluation>``), and the value probe (``values.json``)
where one was made. It is written into a temporary folder renamed at the end, so a unit is stored whole or
not at all.
"""

from __future__ import annotations

import gzip
import os
import shutil
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from pushgrasp.io import atomic_write_json, machine
from pushgrasp.runs.vpg_session import session_from_training_log, write_vpg_session
from pushgrasp.sim.workcell import SIMULATOR_VERSION
from pushgrasp.study.plan import ComparePlan, EvalJob, RunJob, vpg_logs_of

__all__ = ["VALUES", "store_unit"]

VALUES = "values.json"
"""A learned unit's value probe, as ``pushgrasp diagnose --out`` writes it."""


def store_unit(
    plan: ComparePlan,
    run: RunJob | None,
    evals: Sequence[EvalJob],
    store: Path,
    iterations: int | None = None,
    values: Path | None = None,
) -> Path | None:
    """Copy what the tables need of one finished unit — a learned ``run`` (its checkpoint after
    ``iterations`` evaluated) with its ``evals``, or a rule agent's ``evals`` (``run`` ``None``) — into
    ``store/<unit>/``; its folder (``None`` for a rule agent's run alone, which has no evaluation to keep).
    ``values``: the run's probe file, where it exists."""
    if not evals:
        return None
    name = evals[0].name
    final, tmp = store / name, store / f".{name}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "results").mkdir(parents=True)
    about = {
        "agent": evals[0].agent,
        "seed": None if run is None else run.seed,
        "trunk": None if run is None else run.trunk,
        "evaluations": {job.evaluation: asdict(job.settings) for job in evals},
        "simulator": SIMULATOR_VERSION,  # units of another work cell are tabulated apart, not beside these
        "machine": machine(),
    }
    if run is not None:
        config = plan.config
        shutil.copy(run.run_dir / "config.json", tmp / "config.json")
        with (
            open(run.run_dir / "log.csv", "rb") as source,
            gzip.GzipFile(tmp / "log.csv.gz", "wb", mtime=0) as target,  # mtime 0: same log, same bytes
        ):
            shutil.copyfileobj(source, target)
        session = session_from_training_log(run.run_dir / "log.csv")
        write_vpg_session(tmp / "vpg" / "train", session, {"what": "pushgrasp train", "agent": run.agent})
        about.update(
            iterations=iterations,
            checkpoint=str(run.run_dir / "checkpoints" / f"ckpt-{iterations:08d}"),
            preset=config.preset,
            overrides=list(config.overrides),
        )
    if values is not None and values.is_file():
        shutil.copy(values, tmp / VALUES)
    for job in evals:
        shutil.copy(job.result_path, tmp / "results" / f"{job.evaluation}.json")
        vpg = vpg_logs_of(plan, job)
        if vpg.exists():
            shutil.copytree(vpg, tmp / "vpg" / job.evaluation)
    atomic_write_json(tmp / "unit.json", about)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return final
