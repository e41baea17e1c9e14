"""The one study runner (``pushgrasp compare``, and ``pushgrasp study`` on the paper's settings): train every
agent on the same budget and seeds, evaluate all on the same scenes, tabulate as the paper's Tables 4 and 5.

For each agent of the registry (:mod:`pushgrasp.agents.registry`) and each seed, a run is trained into
``OUT/runs/<agent>-s<seed>`` from the same preset and overrides with ``--iterations N`` and
``training.seed = seed`` (a rule agent's run logs the same columns without learning, so its curve can be
overlaid). Every learned run's newest checkpoint is then evaluated under one protocol and one evaluation
seed — so every agent meets the same scenes — into ``OUT/results/<agent>-s<seed>.json``. A rule agent is
evaluated once, into ``OUT/results/<agent>.json``: its evaluation depends on no training seed (the
scenes and the policy's random streams come from the evaluation seed alone), so one result per seed
would be the same numbers repeated. Then ``OUT/compare.md`` (Table 4's form: completion, grasp success,
action efficiency, grasp-to-push, then completion, grasp success and action efficiency under VPG's
rules, mean over seeds with the per-seed range; Table 5's iterations to reach 60/70/80/90 % rolling grasp
success from the training logs, cut at N iterations, once the window is full), ``OUT/compare.json``
(the same figures, plus what was evaluated how) and ``OUT/plots/`` (:func:`~pushgrasp.evaluation.plots.plot_all`).

**Idempotent and resumable.** A run whose newest usable checkpoint has reached N iterations is reused
as it is (one with more iterations too: its newest checkpoint is evaluated, and the table says how many
iterations each run has); a shorter or killed one is resumed up to N (exact resume, from its newest
checkpoint). A run directory trained with another config (other preset, overrides, agent) is refused
before any work starts. A result is reused when ``compare.json`` records that it was made from the same
checkpoint under the same evaluation settings on the same simulator version
(:data:`~pushgrasp.sim.workcell.SIMULATOR_VERSION`; a result file of the older format too:
:func:`~pushgrasp.evaluation.report.load_result` converts it). So the same command twice does the work
once, and a killed compare continues where it stopped. Progress goes to stderr.

**Jobs.** The work is a list of :class:`Unit` jobs — a run with its checkpoint's evaluation, a rule
agent's run, a rule agent's evaluation — done by :class:`UnitRunner` in table order, or, with Ray options
(``--workers``), spread over Ray actors (:func:`pushgrasp.distributed.pool.map_ordered`), each job on
``--cpus-per-run`` CPUs. The actors write only their run directories (so on a cluster ``OUT`` must be on a
filesystem every node mounts); this process writes every result file and ``compare.json`` as each job
finishes, and the tables list everything in the plan's order, so the output is the serial one. With
``jobs`` > 1 and no Ray, the jobs go to that many local processes instead
(:func:`pushgrasp.distributed.pool.map_processes`). A job that fails is said and the others go on; the
comparison then fails naming it, after writing what the others made.

**Several evaluations, probes, a store.** With ``CompareConfig.evaluations`` every run is evaluated under each
(``OUT/results/<evaluation>/<run>.json``); with ``probe`` each learned run's checkpoint gets a value probe
(``OUT/values/<run>.json``, ``pushgrasp diagnose``); with ``store`` each finished unit is kept whole in
``store/<unit>/`` (:mod:`pushgrasp.study.store`), and a unit stored whole is not run again.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from functools import partial
from pathlib import Path
from typing import Any

from pushgrasp.agents.registry import make_rule_policy
from pushgrasp.distributed.pool import map_ordered, map_processes
from pushgrasp.distributed.runtime import RayOptions
from pushgrasp.evaluation.diagnose import probe_checkpoint
from pushgrasp.evaluation.evaluate import EvaluationConfig, evaluate
from pushgrasp.evaluation.report import load_result
from pushgrasp.io import atomic_write_json, atomic_write_text, exclusive_lock
from pushgrasp.runs.checkpoint import latest_checkpoint
from pushgrasp.sim.workcell import SIMULATOR_VERSION
from pushgrasp.study.compare_tables import (
    comparison_markdown,
    comparison_plots,
    comparison_settings,
    summarize_comparison,
)
from pushgrasp.study.plan import (
    COMPARE_FORMAT,
    CompareConfig,
    CompareError,
    ComparePlan,
    CompareResult,
    EvalJob,
    JobsFailed,
    LookSettings,
    RunJob,
    plan_compare,
    trials_text,
    vpg_logs_of,
)
from pushgrasp.study.store import store_unit
from pushgrasp.training.loop import train, train_rule_agent

__all__ = [
    "COMPARE_FORMAT",
    "CompareConfig",
    "CompareError",
    "CompareResult",
    "EvalJob",
    "RunJob",
    "compare",
    "plan_compare",
]


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _worker_stderr(message: str) -> None:
    """A local worker process's messages, as they happen (the driver shares its stderr)."""
    print(f"{time.strftime('%H:%M:%S')} {message}", file=sys.stderr, flush=True)


def _job_tag(done: int, total: int, start: float) -> str:
    """``[k/N]`` of the job about to start, with the time so far and a guess at what is left (the mean
    job so far: the first jobs, a learned agent's runs, are the long ones)."""
    if done == 0:
        return f"[1/{total}]"
    elapsed = time.perf_counter() - start
    left = elapsed / done * (total - done)
    return f"[{done + 1}/{total}, {elapsed / 60:.1f} min so far, about {left / 60:.0f} min to go]"


def _lock(out: Path):
    """One compare per output directory (two would train the same runs at once)."""
    out.mkdir(parents=True, exist_ok=True)
    return exclusive_lock(
        out / ".compare.lock", lambda: CompareError(f"another pushgrasp compare is using {str(out)!r}")
    )


def _newest_checkpoint(run_dir: Path, say: Callable[[str], None]):
    return latest_checkpoint(run_dir / "checkpoints", report=say)


def _ensure_trained(
    job: RunJob, iterations: int, progress: bool, say: Callable[[str], None]
) -> tuple[int, bool, Any]:
    """Train (or resume) ``job`` up to ``iterations`` unless its newest usable checkpoint has reached them.

    Returns (iterations the run has, whether it trained now, its newest verified checkpoint)."""
    newest = _newest_checkpoint(job.run_dir, say) if job.run_dir.exists() else None
    done = newest.iteration if newest is not None else 0
    if done >= iterations:
        say(f"{job.name}: reusing {job.run_dir} ({done} iterations)")
        return done, False, newest
    say(f"{job.name}: training {done} → {iterations} iterations in {job.run_dir}")
    resume = (job.run_dir / "config.json").exists()
    # A compare killed before the run's first checkpoint left only its config: start that run over.
    options = {"resume": resume, "from_scratch": newest is None, "progress": progress, "report": say}
    if job.kind == "rule":
        result = train_rule_agent(job.agent, job.config, job.run_dir, **options)
    else:
        result = train(job.config, job.run_dir, **options)
    newest = _newest_checkpoint(job.run_dir, say)
    if newest is None or newest.iteration != result.iterations:
        raise RuntimeError(f"{job.name}: training ended without a usable final checkpoint in {job.run_dir}")
    return result.iterations, True, newest


def _eval_key(plan: ComparePlan, job: EvalJob, checkpoint: Any) -> dict[str, Any]:
    """Everything a result depends on: it is reused only when this is unchanged."""
    c, e, env = plan.config, job.settings, job.config.env
    key = {
        "protocol": e.protocol,
        "eval_seed": e.seed,
        "trials": e.trials,
        "objects": e.objects,
        "max_actions": e.max_actions,
        "cases_dir": None if e.cases_dir is None else str(Path(e.cases_dir).resolve()),
        "mesh_dir": None if e.mesh_dir is None else str(Path(e.mesh_dir).resolve()),
        "agent": job.agent,
        "simulator": SIMULATOR_VERSION,  # a result played on an older simulator is played again
    }
    if e.object_set is not None:  # absent at the protocol's own: keys written before it existed still match
        key["object_set"] = e.object_set
    if isinstance(e, LookSettings):  # likewise absent in the nominal look
        key.update(appearance=e.appearance, depth_filter=e.depth_filter)
    if checkpoint is None:  # a rule agent: the simulator settings are given, not read from a checkpoint
        key.update(
            robot=env.robot,
            resolution=env.resolution,
            heightmap=env.heightmap_source,
            rotations=job.config.network.rotations,
        )
    else:
        key.update(  # relative to OUT, so the same compare from another directory still matches
            checkpoint=_relative(plan, checkpoint.path),
            checkpoint_iteration=checkpoint.iteration,
            checkpoint_created=checkpoint.manifest.get("created_utc"),  # a re-trained run is another one
            repeat_radius=c.repeat_radius,  # the learned policy's no-retry rule
        )
    return key


def _relative(plan: ComparePlan, path: Path) -> str:
    return path.resolve().relative_to(plan.out.resolve()).as_posix()


def _read_state(path: Path) -> dict[str, Any]:
    try:
        state = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {"format": COMPARE_FORMAT, "evaluations": {}}
    if not isinstance(state, dict) or state.get("format") != COMPARE_FORMAT:
        return {"format": COMPARE_FORMAT, "evaluations": {}}
    state.setdefault("evaluations", {})
    return state


def _evaluate(plan: ComparePlan, job: EvalJob, checkpoint: Path | None) -> dict[str, Any]:
    c = plan.config
    common = {f.name: getattr(job.settings, f.name) for f in fields(job.settings)}
    common.update(device=c.device, torch_threads=job.config.training.torch_threads, progress=c.progress)
    if c.store is not None:  # the store keeps each evaluation's VPG sessions
        vpg = vpg_logs_of(plan, job)
        shutil.rmtree(vpg, ignore_errors=True)  # an older evaluation's logs are not this one's
        common["vpg_logs"] = str(vpg)
    if checkpoint is not None:  # robot, resolution and heightmap: the checkpoint's training run's
        return evaluate(EvaluationConfig(checkpoint=str(checkpoint), repeat_radius=c.repeat_radius, **common))
    env = job.config.env
    policy = make_rule_policy(
        job.agent, resolution=env.resolution, num_rotations=job.config.network.rotations
    )
    settings = EvaluationConfig(
        agent=job.agent, robot=env.robot, resolution=env.resolution, heightmap=env.heightmap_source, **common
    )
    return evaluate(settings, policy=policy)


def _probe(
    plan: ComparePlan, run: RunJob, checkpoint: Any, say: Callable[[str], None]
) -> dict[str, Any] | None:
    """The value probe of ``run``'s evaluated checkpoint, probed now; ``None`` when ``values/<run>.json`` was
    made from that very checkpoint already (kept as it is)."""
    path = plan.out / "values" / f"{run.name}.json"
    made = {
        "checkpoint": _relative(plan, checkpoint.path),
        "checkpoint_created": checkpoint.manifest.get("created_utc"),
    }
    try:
        document = json.loads(path.read_text())
        if {k: document.get(k) for k in made} == made:
            say(f"{run.name}: reusing {path}")
            return None
    except (OSError, ValueError):
        pass
    say(f"{run.name}: probing its values ({checkpoint.path.name})")
    return {**made, **probe_checkpoint(str(checkpoint.path))}


@dataclass(frozen=True)
class Unit:
    """What one worker does in one go: a run trained (or reused) with its checkpoint's evaluations (and value
    probe), a rule agent's run (its log), or a rule agent's evaluations."""

    run: RunJob | None
    evals: tuple[EvalJob, ...]
    previous: dict[str, Any]
    """Evaluation key → the key ``compare.json`` recorded for its result (reused when unchanged)."""

    @property
    def name(self) -> str:
        return self.run.name if self.run is not None else self.evals[0].name


@dataclass(frozen=True)
class EvalOutcome:
    job_key: str
    """The evaluation's :attr:`~pushgrasp.study.plan.EvalJob.key`."""
    key: dict[str, Any]
    """What the result depends on (:func:`_eval_key`)."""
    document: dict[str, Any]
    fresh: bool
    """Evaluated now (the driver writes it), not reused."""


@dataclass(frozen=True)
class UnitOutcome:
    unit: str
    run: str | None
    iterations: int | None
    trained: bool
    evals: tuple[EvalOutcome, ...]
    messages: tuple[str, ...]
    values: dict[str, Any] | None = None
    """The run's value probe made now (``CompareConfig.probe``; the driver writes it); ``None``: none, or the
    one on disk reused."""
    error: str | None = None
    """Why the unit failed (what it finished before is kept); ``None``: done."""


class UnitRunner:
    """Does a :class:`Unit` (in this process, a local worker process or a Ray actor); writes only run
    directories and VPG sessions — the result files, probes, store and ``compare.json`` are the driver's, so one
    process writes them. A failure is caught and returned, so the other units go on."""

    def __init__(self, plan: ComparePlan, progress: bool, say: Callable[[str], None] | None = None) -> None:
        self.plan, self.progress, self.say = plan, progress, say

    def __call__(self, unit: Unit) -> UnitOutcome:
        messages: list[str] = []

        def say(message: str) -> None:
            messages.append(message)
            if self.say is not None:
                self.say(message)

        iterations, fresh, newest, evals, values = None, False, None, [], None
        try:
            if unit.run is not None:
                iterations, fresh, newest = _ensure_trained(
                    unit.run, self.plan.config.iterations, self.progress, say
                )
            for job in unit.evals:
                evals.append(self._evaluated(job, newest, unit.previous.get(job.key), say))
            if self.plan.config.probe and unit.run is not None and unit.run.kind != "rule":
                values = _probe(self.plan, unit.run, newest, say)
        except Exception as error:  # one unit's failure must not lose the others' work
            error_text = f"{unit.name} failed: {type(error).__name__}: {error}"
            say(error_text)
            values = None
        else:
            error_text = None
        run = unit.run.name if unit.run else None
        return UnitOutcome(
            unit.name, run, iterations, fresh, tuple(evals), tuple(messages), values, error_text
        )

    def _evaluated(
        self, job: EvalJob, newest: Any, previous: dict[str, Any] | None, say: Callable[[str], None]
    ) -> EvalOutcome:
        """``job``'s result: reused when ``previous`` (the key ``compare.json`` recorded) matches and the file
        loads, else evaluated now."""
        plan = self.plan
        key = _eval_key(plan, job, newest)
        if previous == key and job.result_path.is_file():
            try:
                document = load_result(job.result_path)
            except ValueError as error:
                say(f"{job.name}: evaluating again: {error}")
            else:
                say(f"{job.name}: reusing {job.result_path}")
                return EvalOutcome(job.key, key, document, False)
        what = f"checkpoint {newest.path.name}" if newest is not None else "rule agent"
        trials = trials_text(plan.trials[job.evaluation])
        say(f"{job.name}: evaluating ({what}) under {job.evaluation}, {trials}")
        document = _evaluate(plan, job, None if newest is None else newest.path)
        return EvalOutcome(job.key, key, document, True)


def compare_units(plan: ComparePlan, state: dict[str, Any]) -> list[Unit]:
    """The work in table order — an agent's runs, each learned run with its evaluations, then a rule agent's
    evaluations — so a long serial compare has results early."""
    previous = dict(state["evaluations"])
    units = []
    for name in plan.config.agents:
        for run in (job for job in plan.runs if job.agent == name):
            units.append(Unit(run, tuple(e for e in plan.evals if e.run is run), previous))
        rule = tuple(e for e in plan.evals if e.agent == name and e.run is None)
        if rule:
            units.append(Unit(None, rule, previous))
    return units


def _run_units(
    plan: ComparePlan,
    units: list[Unit],
    finished: Callable[[int, UnitOutcome], None],
    say: Callable[[str], None],
    ray: RayOptions | None,
    jobs: int,
) -> None:
    """Every unit through a :class:`UnitRunner`: in this process, in ``jobs`` local processes, or on Ray."""
    if ray is not None:
        say(f"compare: {len(units)} jobs on {ray.workers} Ray workers ({ray.cpus_per_worker:g} CPU each)")
        map_ordered(partial(UnitRunner, plan, False), units, ray, on_result=finished)
    elif jobs > 1 and len(units) > 1:
        say(f"compare: {len(units)} jobs in {min(jobs, len(units))} local processes")
        map_processes(partial(UnitRunner, plan, False, _worker_stderr), units, jobs, on_result=finished)
    else:
        runner = UnitRunner(plan, plan.config.progress)
        start = time.perf_counter()
        for index, unit in enumerate(units):
            tag = _job_tag(index, len(units), start)
            runner.say = lambda message, tag=tag: say(f"{tag} {message}")
            finished(index, runner(unit))


def compare(
    config: CompareConfig,
    report: Callable[[str], None] | None = None,
    ray: RayOptions | None = None,
    jobs: int = 1,
) -> CompareResult:
    """Train, evaluate, tabulate and plot (module docstring); returns what was done and written. ``ray``
    spreads the jobs over Ray actors (one run with its evaluations per job), ``jobs`` > 1 without it over local
    processes. ``CompareError`` after the tables when a job failed."""
    say = report or _stderr
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise CompareError(f"jobs must be an integer >= 1, got {jobs!r}")
    plan = plan_compare(config)
    out = plan.out
    store = None if config.store is None else Path(config.store).resolve()
    if plan.stored:
        say(f"compare: stored whole in {store}, not run again: {', '.join(plan.stored)}")
    with _lock(out):
        state_path = out / "compare.json"
        state = _read_state(state_path)
        units = compare_units(plan, state)
        trained, evaluated, failed, iterations = [], [], [], {}
        documents: dict[str, dict[str, Any]] = {}
        paths = {job.key: job.result_path for job in plan.evals}
        by_unit = {unit.name: unit for unit in units}
        finished_count = 0

        def finished(_index: int, outcome: UnitOutcome) -> None:
            nonlocal finished_count
            finished_count += 1
            if ray is not None:  # an actor's messages, said when it is done (Ray does not forward its stderr)
                for message in outcome.messages:
                    say(f"[{finished_count}/{len(units)}] {message}")
            elif jobs > 1:  # a local worker said its messages as they came
                say(f"[{finished_count}/{len(units)}] {outcome.error or outcome.unit + ': done'}")
            if outcome.run is not None and outcome.iterations is not None:
                iterations[outcome.run] = outcome.iterations
                trained.extend([outcome.run] if outcome.trained else [])
            for done in outcome.evals:
                if done.fresh:
                    atomic_write_json(paths[done.job_key], done.document, allow_nan=False)
                    state["evaluations"][done.job_key] = done.key
                    # recorded after the result: a kill re-evaluates
                    atomic_write_json(state_path, state, allow_nan=False)
                    evaluated.append(done.job_key)
                documents[done.job_key] = done.document
            if outcome.values is not None:
                atomic_write_json(out / "values" / f"{outcome.run}.json", outcome.values, allow_nan=False)
            if outcome.error is not None:
                failed.append(outcome.error)
            elif store is not None:
                unit = by_unit[outcome.unit]
                values = out / "values" / f"{outcome.unit}.json"
                root = store_unit(plan, unit.run, unit.evals, store, outcome.iterations, values)
                if root is not None:
                    say(f"{outcome.unit}: stored in {root}")

        _run_units(plan, units, finished, say, ray, jobs)
        # in the plan's order, however the jobs finished
        order = [job.name for job in plan.runs] + [job.key for job in plan.evals]
        results = {key: paths[key] for key in order if key in documents}
        documents = {key: documents[key] for key in order if key in documents}
        iterations = {name: iterations[name] for name in order if name in iterations}
        trained.sort(key=order.index)
        evaluated.sort(key=order.index)
        summary = summarize_comparison(plan, documents, iterations)
        markdown = comparison_markdown(plan, summary, documents)
        table_path = out / "compare.md"
        atomic_write_text(table_path, markdown + "\n")
        plots = comparison_plots(plan, results, say)
        state["settings"] = comparison_settings(plan)
        state["summary"] = summary
        atomic_write_json(state_path, state, allow_nan=False)
        say(
            f"compare: wrote {table_path}, {len(results)} results, {len(plots)} plot files in {out / 'plots'}"
        )
    if failed:
        raise JobsFailed(
            f"{len(failed)} of {len(units)} jobs failed (the others' work is kept): {'; '.join(failed)}"
        )
    return CompareResult(out, markdown, table_path, results, iterations, trained, evaluated, plots, summary)
