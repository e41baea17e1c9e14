"""The paper's study: every method trained on one budget and seeds, evaluated on the same scenes, kept small.

    python -m benchmarks.study.paper_study --agents vpg,medqn,heuristic --seeds 1,2,3 [--jobs 2]
        [--iterations 2500] [--work-dir runs/paper] [--store docs/results/study] [--ray-address auto]
    python -m benchmarks.study.paper_study --agents medqn --trunks densenet121,densenet169,densenet201,fast \
        --seeds 1 [--iterations 500]                   # Table 2: the trunks, on single objects only
    python -m benchmarks.study.paper_study --tables-only      # rebuild docs/results/*.md from the store

A *unit* is one learned agent and seed (train, then evaluate its final checkpoint under every evaluation of
:data:`EVALUATIONS`), or one rule agent (evaluated once: its scenes and random streams come from the
evaluation seed alone). Each unit runs as ``pushgrasp train`` / ``pushgrasp evaluate`` subprocesses on one
torch thread, ``--jobs`` units at a time: on this machine, or with ``--ray-address`` as Ray actors of one CPU
each on a cluster whose nodes share the work and store directories. Training happens in ``--work-dir`` (checkpoints with the replay:
large, so not kept); a finished unit is *stored* in ``--store/<unit>/`` — its config, its training log
(gzip), every result JSON, the VPG session logs of its training and of each evaluation, and the value probe of
its final checkpoint (``values.json``, ``pushgrasp diagnose``: greedy max Q against the return then achieved,
by objects on the table) — so the tables can be rebuilt, and more seeds added, in later sessions. Resumable: a stored unit is skipped, a killed training is
resumed from its newest checkpoint, a result already written is reused when it was made from the same
checkpoint, arguments and simulator version (kept beside it in ``<result>.args.json``). The final checkpoint is evaluated
(no choice of iteration), on evaluation seed 0, which training never draws.

With ``--trunks`` the units are Table 2's instead: the study's preset with another trunk (the ``cpu``
preset's network — DenseNet settings — with that trunk; ``fast`` keeps the study's own), one change from the
study's units, trained ``TRUNK_ITERATIONS`` by default (what one core of this machine affords a DenseNet-121
unit in a session) and evaluated on ``single`` only.

At the end :mod:`paper_tables` writes the tables and plots from everything stored.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

from benchmarks.common import machine
from benchmarks.study.paper_tables import DEFAULT_STORE, write_tables
from pushgrasp.agents.registry import RULE, get_agent, parse_agent_list
from pushgrasp.config.presets import preset
from pushgrasp.config.schema import save_config
from pushgrasp.distributed.pool import map_ordered
from pushgrasp.distributed.runtime import RayOptions, import_ray
from pushgrasp.evaluation.report import RESULT_FORMAT
from pushgrasp.io import atomic_write_json
from pushgrasp.models.trunks import TRUNKS
from pushgrasp.runs.checkpoint import latest_checkpoint
from pushgrasp.runs.vpg_session import session_from_training_log, write_vpg_session
from pushgrasp.sim.workcell import SIMULATOR_VERSION

PRESET = "fast"
ITERATIONS = 2500
"""The study's training budget: the paper trains 4,000; two runs of 2,500 fit a 3-hour session on 2 cores."""
OVERRIDES = ("training.torch_threads=1", "training.eval_every=0")

EVALUATIONS: dict[str, tuple[str, ...]] = {
    # VPG's simulated random arrangements: 30 of its blocks dropped at random. VPG's test had no action
    # budget (its no-change rule ends a trial); ours stops at 3 actions per object.
    "vpg-random-30": ("--protocol", "clutter", "--objects", "30", "--object-set", "blocks", "--trials", "10",
                      "--max-actions", "90"),
    # VPG's 11 hard cases (the package's copies), once each: VPG ran each three times, but here the simulator
    # and a greedy policy are deterministic, so a second and third run only repeat the first.
    "vpg-cases": ("--protocol", "cases", "--trials", "1"),
    # Table 4: 20 trials of 10 unknown objects, at most 30 actions (the paper's protocol).
    "clutter": ("--protocol", "clutter"),
    # Generated arranged scenes (packs, grids, rows against the edge, ...), never drawn in training.
    "arranged": ("--protocol", "arranged"),
    # Table 3: 10 blocks of one shape / of mixed shapes, alternating, 20 trials, at most 30 actions.
    "structure": ("--protocol", "structure"),
    # Table 2: one unknown object a trial, cube / cylinder / other in turn, 48 trials, at most 3 attempts.
    "single": ("--protocol", "single"),
}  # fmt: skip
"""Evaluations of every unit by name → ``pushgrasp evaluate`` arguments (evaluation seed 0)."""
TRUNK_ITERATIONS = 500
"""Table 2 units' default budget: a DenseNet-121 unit's training fits one core of a 3-hour session here."""
TRUNK_EVALUATIONS = {"single": EVALUATIONS["single"]}
"""Table 2 units are evaluated on single objects only (their decisions are several times the fast trunk's)."""
VALUES = "values.json"
"""A learned unit's value probe, as ``pushgrasp diagnose --out`` writes it."""


@dataclass(frozen=True)
class Unit:
    agent: str
    seed: int | None
    """``None`` for a rule agent."""
    trunk: str | None = None
    """A Table 2 unit's trunk (:func:`trunk_config`); ``None``: a unit of the study's own preset."""

    @property
    def name(self) -> str:
        base = self.agent if self.trunk is None else f"{self.agent}-{self.trunk}"
        return base if self.seed is None else f"{base}-s{self.seed}"


def trunk_config(trunk: str, path: Path) -> Path:
    """The starting config of a Table 2 unit, written to ``path`` (one per unit: units run side by side):
    the study's preset with the ``cpu`` preset's network given ``trunk`` (its DenseNet settings: no
    ``trunk_kwargs``), so the trunk is the one change from the study's units; for the study's own trunk, the
    study's preset as it is."""
    if trunk not in TRUNKS:
        raise ValueError(f"unknown trunk {trunk!r}; expected one of {', '.join(TRUNKS)}")
    config = preset(PRESET)
    if trunk != config.network.trunk:
        # TrainConfig keeps agent.network equal to the network section itself
        config = replace(config, network=replace(preset("cpu").network, trunk=trunk))
    path.parent.mkdir(parents=True, exist_ok=True)
    save_config(config, path)
    return path


def _say(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def _run(command: list[str], log: Path) -> None:
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a") as handle:
        handle.write(f"$ {' '.join(command)}\n")
        handle.flush()
        done = subprocess.run(command, stdout=handle, stderr=subprocess.STDOUT, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed ({done.returncode}); see {log}")


def _pushgrasp() -> list[str]:
    return [sys.executable, "-m", "pushgrasp"]


def checkpoint_of(run_dir: Path, iterations: int) -> Path:
    """The run's checkpoint after ``iterations`` (``pushgrasp.runs.checkpoint`` names them so)."""
    return run_dir / "checkpoints" / f"ckpt-{iterations:08d}"


def train_unit(unit: Unit, iterations: int, work: Path, log: Path) -> Path:
    """Train (or resume) the unit's run up to ``iterations``; its final checkpoint. A run already past the
    budget is refused: its checkpoint at the budget is gone (only the newest few are kept)."""
    run_dir = work / "runs" / unit.name
    newest = latest_checkpoint(run_dir / "checkpoints", report=_say) if run_dir.exists() else None
    if newest is not None and newest.iteration > iterations:
        raise RuntimeError(
            f"{unit.name}: {run_dir} has {newest.iteration} iterations, the study's budget is {iterations}: "
            "use another --work-dir"
        )
    if newest is None or newest.iteration < iterations:
        if (run_dir / "config.json").exists():
            command = [*_pushgrasp(), "train", "--run-dir", str(run_dir), "--resume", "--from-scratch"]
        else:
            start = (
                PRESET
                if unit.trunk is None
                else str(trunk_config(unit.trunk, work / "configs" / f"{unit.name}.json"))
            )
            command = [*_pushgrasp(), "train", "--preset", start, "--agent", unit.agent, "--seed",
                       str(unit.seed), "--run-dir", str(run_dir), "--set", *OVERRIDES]  # fmt: skip
        _say(f"{unit.name}: training to {iterations} iterations in {run_dir}")
        _run([*command, "--iterations", str(iterations), "--no-progress"], log)
    return checkpoint_of(run_dir, iterations)


def _arguments_file(out: Path) -> Path:
    """Where the ``pushgrasp evaluate`` arguments and the simulator that made the result ``out`` are kept,
    beside it (:func:`_sidecar`)."""
    return out.with_name(f"{out.stem}.args.json")


LIST_SIDECAR_SIMULATOR = 2
"""The simulator version behind a sidecar that is only the argument list: such sidecars were written before
the sidecar recorded the version, all beside ``pushgrasp.result/3`` results, played on simulator 2."""


def _sidecar(arguments: tuple[str, ...]) -> dict[str, Any]:
    """What is kept beside a result: the ``pushgrasp evaluate`` arguments and the simulator that played it."""
    return {"arguments": list(arguments), "simulator": SIMULATOR_VERSION}


def _reusable(out: Path, checkpoint: Path | None, arguments: tuple[str, ...]) -> bool:
    """Whether the result at ``out`` was made from ``checkpoint`` under exactly ``arguments``, in the current
    result format and on the current simulator (a result played on an older one is played again)."""
    if not out.exists() or not _arguments_file(out).exists():
        return False
    document = json.loads(out.read_text())
    kept = json.loads(_arguments_file(out).read_text())
    if isinstance(kept, list):
        kept = {"arguments": kept, "simulator": LIST_SIDECAR_SIMULATOR}
    return (
        document.get("format") == RESULT_FORMAT
        and kept == _sidecar(arguments)
        and _same_checkpoint(document.get("checkpoint"), checkpoint)
    )


def _same_checkpoint(recorded: str | None, checkpoint: Path | None) -> bool:
    """Whether a result's or probe's recorded checkpoint is ``checkpoint``, however either path was written
    (relative to the working directory, or absolute)."""
    if recorded is None or checkpoint is None:
        return recorded is None and checkpoint is None
    return Path(recorded).resolve() == checkpoint.resolve()


def evaluate_unit(
    unit: Unit,
    checkpoint: Path | None,
    work: Path,
    log: Path,
    evaluations: dict[str, tuple[str, ...]] = EVALUATIONS,
) -> dict[str, Path]:
    """Every evaluation of the unit (a rule agent's when ``checkpoint`` is ``None``), reusing the results
    already made from the same checkpoint and protocol; result path by evaluation."""
    results = {}
    for name, arguments in evaluations.items():
        out = work / "results" / name / f"{unit.name}.json"
        if not _reusable(out, checkpoint, arguments):
            who = ["--agent", unit.agent] if checkpoint is None else ["--checkpoint", str(checkpoint)]
            _say(f"{unit.name}: evaluating {name}")
            vpg = work / "vpg" / name / unit.name
            shutil.rmtree(vpg, ignore_errors=True)  # the logs of an older evaluation are not this one's
            _run([*_pushgrasp(), "evaluate", *who, *arguments, "--torch-threads", "1", "--no-progress",
                  "--out", str(out), "--vpg-logs", str(vpg)], log)  # fmt: skip
            atomic_write_json(_arguments_file(out), _sidecar(arguments))
        results[name] = out
    return results


def probe_unit(unit: Unit, checkpoint: Path, work: Path, log: Path) -> Path:
    """The value probe of the unit's final checkpoint (reused when made from it already)."""
    out = work / "values" / f"{unit.name}.json"
    if not out.exists() or not _same_checkpoint(json.loads(out.read_text()).get("checkpoint"), checkpoint):
        _say(f"{unit.name}: probing its values")
        _run([*_pushgrasp(), "diagnose", "--checkpoint", str(checkpoint), "--torch-threads", "1",
              "--out", str(out)], log)  # fmt: skip
    return out


def store_unit(
    unit: Unit,
    checkpoint: Path | None,
    results: dict[str, Path],
    values: Path | None,
    work: Path,
    store: Path,
    evaluations: dict[str, tuple[str, ...]] = EVALUATIONS,
) -> None:
    """Copy what the tables need into ``store/<unit>/`` (a temporary directory renamed at the end, so a
    unit is stored whole or not at all)."""
    final = store / unit.name
    tmp = store / f".{unit.name}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "results").mkdir(parents=True)
    about = {"agent": unit.agent, "seed": unit.seed, "trunk": unit.trunk,
             "evaluations": {k: list(v) for k, v in evaluations.items()}, "machine": machine()}  # fmt: skip
    if checkpoint is not None:
        run_dir = checkpoint.parent.parent
        shutil.copy(run_dir / "config.json", tmp / "config.json")
        with (
            open(run_dir / "log.csv", "rb") as source,
            gzip.GzipFile(tmp / "log.csv.gz", "wb", mtime=0) as target,  # mtime 0: same log, same bytes
        ):
            shutil.copyfileobj(source, target)
        session = session_from_training_log(run_dir / "log.csv")
        write_vpg_session(tmp / "vpg" / "train", session, {"what": "pushgrasp train", "agent": unit.agent})
        iterations = int(checkpoint.name.split("-")[1])
        about.update(
            iterations=iterations, checkpoint=str(checkpoint), preset=PRESET, overrides=list(OVERRIDES)
        )
    if values is not None:
        shutil.copy(values, tmp / VALUES)
    for name, path in results.items():
        shutil.copy(path, tmp / "results" / f"{name}.json")
        vpg = work / "vpg" / name / unit.name
        if vpg.exists():
            shutil.copytree(vpg, tmp / "vpg" / name)
    atomic_write_json(tmp / "unit.json", about)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)


def complete_stored(
    unit: Unit, work: Path, store: Path, evaluations: dict[str, tuple[str, ...]] = EVALUATIONS
) -> str:
    """A stored unit that lacks an evaluation of ``evaluations`` or (learned) its value probe, both added
    to the study later, gets them when its policy is still at hand: a rule agent always, a learned one while
    its stored checkpoint is."""
    root = store / unit.name
    missing = [name for name in evaluations if not (root / "results" / f"{name}.json").exists()]
    if unit.seed is not None and not (root / VALUES).exists():
        missing.append(VALUES)
    if not missing:
        return f"{unit.name}: stored already"
    about = json.loads((root / "unit.json").read_text())
    checkpoint = None if unit.seed is None else checkpoint_of(work / "runs" / unit.name, about["iterations"])
    if checkpoint is not None and not checkpoint.exists():
        return f"{unit.name}: stored without {', '.join(missing)}, and {checkpoint} is gone: train it again"
    log, added = work / "logs" / f"{unit.name}.log", list(missing)
    if VALUES in missing:
        shutil.copy(probe_unit(unit, checkpoint, work, log), root / VALUES)
        missing.remove(VALUES)
        if not missing:
            return f"{unit.name}: added its value probe to {root}"
    results = evaluate_unit(unit, checkpoint, work, log, {name: evaluations[name] for name in missing})
    for name in missing:
        shutil.copy(results[name], root / "results" / f"{name}.json")
        vpg = work / "vpg" / name / unit.name
        if vpg.exists():
            shutil.copytree(vpg, root / "vpg" / name, dirs_exist_ok=True)
    about["evaluations"] = {**about["evaluations"], **{name: list(evaluations[name]) for name in missing}}
    atomic_write_json(root / "unit.json", about)
    return f"{unit.name}: added {', '.join(added)} to {root}"


def do_unit(
    unit: Unit,
    iterations: int,
    work: Path,
    store: Path,
    evaluations: dict[str, tuple[str, ...]] = EVALUATIONS,
) -> str:
    """The unit trained (learned), evaluated under ``evaluations``, probed and stored; what was done."""
    if (store / unit.name / "unit.json").exists():
        return complete_stored(unit, work, store, evaluations)
    log = work / "logs" / f"{unit.name}.log"
    checkpoint = None if unit.seed is None else train_unit(unit, iterations, work, log)
    results = evaluate_unit(unit, checkpoint, work, log, evaluations)
    values = None if checkpoint is None else probe_unit(unit, checkpoint, work, log)
    store_unit(unit, checkpoint, results, values, work, store, evaluations)
    return f"{unit.name}: stored in {store / unit.name}"


@dataclass(frozen=True)
class UnitWorker:
    """One unit end to end (:func:`do_unit`) with its failure caught, so one unit's failure does not lose the
    others': what a local thread or a Ray actor runs. Paths are absolute (a Ray worker has its own cwd)."""

    iterations: int
    work: Path
    store: Path
    evaluations: dict[str, tuple[str, ...]]

    def __call__(self, unit: Unit) -> tuple[bool, str]:
        try:
            return True, do_unit(unit, self.iterations, self.work, self.store, self.evaluations)
        except Exception as error:
            return False, f"{unit.name} failed: {type(error).__name__}: {error}"


def _same(worker: UnitWorker) -> UnitWorker:
    return worker


def run_units(units: list[Unit], worker: UnitWorker, jobs: int, ray_address: str | None = None) -> int:
    """Every unit through ``worker``, ``jobs`` at a time: local threads (each unit's work is subprocesses), or
    with ``ray_address`` Ray actors of one CPU each on that cluster, whose nodes must all see ``worker``'s
    work and store directories at the same paths (a shared filesystem) and have pushgrasp installed.
    Says each unit's outcome as it finishes; how many failed."""
    outcomes: list[tuple[bool, str]] = []

    def finished(index: int, outcome: tuple[bool, str]) -> None:
        outcomes.append(outcome)
        _say(outcome[1])

    if ray_address is None:
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            for index, outcome in enumerate(pool.map(worker, units)):
                finished(index, outcome)
    else:
        cloudpickle = import_ray().cloudpickle
        # This script and its helper module are not installed on the workers: ship them by value.
        for module in {sys.modules[UnitWorker.__module__], sys.modules[machine.__module__]}:
            if module.__name__ != "__main__":
                cloudpickle.register_pickle_by_value(module)
        map_ordered(partial(_same, worker), units, RayOptions(workers=jobs, address=ray_address), finished)
    return sum(not ok for ok, _ in outcomes)


def plan_units(
    agents: tuple[str, ...], seeds: tuple[int, ...], trunks: tuple[str, ...] | None = None
) -> list[Unit]:
    """The study's units (a rule agent once, a learned one per seed), or with ``trunks`` Table 2's: each
    learned agent per trunk and seed (a rule agent has no trunk: ``ValueError``)."""
    units = []
    for agent in agents:
        if get_agent(agent).kind == RULE:
            if trunks is not None:
                raise ValueError(f"--trunks: {agent} is a rule agent, it has no trunk to change")
            units.append(Unit(agent, None))
        else:
            units += [Unit(agent, seed, trunk) for trunk in trunks or (None,) for seed in seeds]
    return units


def _seeds(text: str) -> tuple[int, ...]:
    seeds = tuple(int(part) for part in text.split(",") if part.strip())
    if not seeds or any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"expected distinct seeds >= 0 like 1,2,3, got {text!r}")
    return seeds


def _trunks(text: str) -> tuple[str, ...]:
    trunks = tuple(part.strip() for part in text.split(",") if part.strip())
    unknown = [t for t in trunks if t not in TRUNKS]
    if not trunks or unknown or len(set(trunks)) != len(trunks):
        what = f"unknown {', '.join(map(repr, unknown))}" if unknown else f"got {text!r}"
        raise argparse.ArgumentTypeError(
            f"expected distinct trunks of {', '.join(TRUNKS)} like densenet121,fast; {what}"
        )
    return trunks


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", type=parse_agent_list, help="comma-separated agents of the registry")
    parser.add_argument("--seeds", type=_seeds, default=(1, 2, 3))
    parser.add_argument(
        "--trunks",
        type=_trunks,
        help="Table 2's units instead: the learned agents with each of these trunks, evaluated on single only",
    )
    parser.add_argument(
        "--iterations", type=int, help=f"default {ITERATIONS}, or {TRUNK_ITERATIONS} with --trunks"
    )
    parser.add_argument("--jobs", type=int, default=2, help="units at a time (one CPU each)")
    parser.add_argument(
        "--ray-address",
        metavar="ADDRESS",
        help="run the units as Ray actors on this cluster (auto or HOST:PORT of `ray start --head`; its nodes "
        "share the work and store directories): --jobs actors of one CPU each",
    )
    parser.add_argument("--work-dir", type=Path, default=Path("runs/paper"))
    parser.add_argument("--store", type=Path, default=DEFAULT_STORE)
    parser.add_argument("--tables-only", action="store_true", help="only rebuild the tables from --store")
    args = parser.parse_args(argv)
    failed = 0
    if args.tables_only and args.trunks is not None:
        parser.error(
            "--trunks plans units to train; --tables-only builds every table from the store (drop one)"
        )
    if not args.tables_only:
        if args.agents is None:
            parser.error("give --agents (or --tables-only)")
        default = ITERATIONS if args.trunks is None else TRUNK_ITERATIONS
        iterations = default if args.iterations is None else args.iterations
        if iterations < 1 or args.jobs < 1:
            parser.error(f"--iterations and --jobs must be >= 1, got {iterations} and {args.jobs}")
        try:
            units = plan_units(args.agents, args.seeds, args.trunks)
        except ValueError as error:
            parser.error(str(error))
        _say(f"{len(units)} units: {', '.join(u.name for u in units)}")
        evaluations = EVALUATIONS if args.trunks is None else TRUNK_EVALUATIONS
        worker = UnitWorker(iterations, args.work_dir.resolve(), args.store.resolve(), evaluations)
        failed = run_units(units, worker, args.jobs, args.ray_address)
        if failed:
            _say(f"{failed} unit(s) failed; the others are stored")
    for path in write_tables(args.store):
        print(path)
    return 1 if not args.tables_only and failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
