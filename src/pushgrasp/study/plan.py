"""What a comparison (``pushgrasp compare``, ``pushgrasp study``) will do: its settings, and the runs and
evaluations they imply, all checked before any work starts (:func:`plan_compare`). Running the plan:
:mod:`pushgrasp.study.compare`."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pushgrasp.agents.registry import RULE, get_agent
from pushgrasp.config.presets import make_config
from pushgrasp.config.schema import ConfigError, config_to_dict, load_config
from pushgrasp.evaluation.protocols import PROTOCOLS as REGISTERED_PROTOCOLS
from pushgrasp.evaluation.protocols import EvalSettings, make_plan
from pushgrasp.models.trunks import TRUNKS
from pushgrasp.perception.depth_filter import DEPTH_FILTERS
from pushgrasp.runs.directory import config_diff, read_rule_run
from pushgrasp.sim.appearance import APPEARANCES, NOMINAL

__all__ = [
    "COMPARE_FORMAT",
    "PROTOCOLS",
    "CompareConfig",
    "CompareError",
    "ComparePlan",
    "CompareResult",
    "EvalJob",
    "JobsFailed",
    "LookSettings",
    "RunJob",
    "plan_compare",
    "trials_text",
    "vpg_logs_of",
]

COMPARE_FORMAT = "pushgrasp.compare/1"
PROTOCOLS = tuple(REGISTERED_PROTOCOLS)


class CompareError(ValueError):
    """A compare that cannot start: bad settings, or a run directory holding a different run."""


class JobsFailed(CompareError):
    """Jobs of a compare failed: the others' work is kept, written and tabulated."""


@dataclass(frozen=True)
class LookSettings(EvalSettings):
    """An evaluation in another look of the work cell, each observation's depth through a filter: the
    transfer table's rows (``pushgrasp evaluate --appearance A --depth-filter F``)."""

    appearance: str = NOMINAL
    """By name, :data:`pushgrasp.sim.appearance.APPEARANCES`."""
    depth_filter: str | None = None
    """By name, :data:`pushgrasp.perception.depth_filter.DEPTH_FILTERS`; ``None``: the checkpoint's."""


@dataclass(frozen=True)
class CompareConfig:
    """One comparison: which agents and seeds, the training budget, the evaluations."""

    agents: tuple[str, ...]
    """Agent names of :data:`pushgrasp.agents.registry.AGENTS`, in table order."""
    iterations: int
    """Training iterations of every run (``--iterations``)."""
    out: str
    """Output directory: ``runs/``, ``results/``, ``plots/``, ``compare.md``, ``compare.json``."""
    seeds: tuple[int, ...] = (1,)
    """Training seeds; every agent is trained once per seed."""
    protocol: str = "clutter"
    preset: str = "fast"
    """Training preset (or a config .json) shared by every run."""
    overrides: tuple[str, ...] = ()
    """``section.key=value`` overrides shared by every run (``--set``)."""
    trials: int | None = None
    objects: int | None = None
    max_actions: int | None = None
    """Action budget of an evaluation trial (``None``: the protocol's, 30 for clutter)."""
    eval_seed: int = 0
    """Evaluation seed: with it, every agent meets the same scenes."""
    cases_dir: str | None = None
    mesh_dir: str | None = None
    device: str = "cpu"
    """Torch device of the learned agents' evaluation."""
    repeat_radius: float = 0.02
    """Learned agents skip actions near those already tried on an unchanged scene (``pushgrasp evaluate
    --repeat-radius``); 0: the plain argmax."""
    window: int = 200
    """Rolling window in grasps for Table 5 and the curves (VPG: 200)."""
    progress: bool = True
    evaluations: Mapping[str, EvalSettings] | None = None
    """Several evaluations by name instead of the one the protocol fields above describe (the paper's study:
    VPG's tests, clutter, arrangements, …): each run is evaluated under each, into
    ``results/<evaluation>/<run>.json``. ``None``: the one evaluation, named by its protocol, into
    ``results/<run>.json``."""
    trunks: tuple[str, ...] | None = None
    """Table 2's runs: each learned agent once per trunk (:func:`with_trunk`), named ``<agent>-<trunk>-s<seed>``;
    a rule agent has no trunk to change. ``None``: the preset's own network."""
    probe: bool = False
    """Also probe each learned run's evaluated checkpoint for honest values (``pushgrasp diagnose``) into
    ``values/<run>.json``."""
    rule_runs: bool = True
    """Train each rule agent's run per seed too (its learning curve beside the learned agents'); off: evaluate
    it only, once (the study)."""
    store: str | None = None
    """Keep what the tables need of each finished run (and each rule agent's evaluations) in
    ``store/<unit>/`` (:mod:`pushgrasp.study.store`): its config, training log, results, VPG sessions and
    value probe, so tables can be rebuilt and seeds added after the runs themselves are gone. A unit stored
    whole is not run again."""

    def __post_init__(self) -> None:
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int) or self.iterations < 1:
            raise CompareError(f"iterations must be an integer >= 1, got {self.iterations!r}")
        if not self.agents:
            raise CompareError("give at least one agent")
        if len(set(self.agents)) != len(self.agents):
            raise CompareError(f"agents listed more than once: {list(self.agents)}")
        if not self.seeds:
            raise CompareError("give at least one seed")
        for seed in self.seeds:
            if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
                raise CompareError(f"seeds must be integers >= 0, got {seed!r}")
        if len(set(self.seeds)) != len(self.seeds):
            raise CompareError(f"seeds listed more than once: {list(self.seeds)}")
        if self.protocol not in PROTOCOLS:
            raise CompareError(f"unknown protocol {self.protocol!r}; expected one of {PROTOCOLS}")
        if isinstance(self.eval_seed, bool) or not isinstance(self.eval_seed, int) or self.eval_seed < 0:
            raise CompareError(f"eval_seed must be an integer >= 0, got {self.eval_seed!r}")
        if isinstance(self.repeat_radius, bool) or not self.repeat_radius >= 0:
            raise CompareError(f"repeat_radius must be >= 0 metres, got {self.repeat_radius!r}")
        if isinstance(self.window, bool) or not isinstance(self.window, int) or self.window < 1:
            raise CompareError(f"window must be an integer >= 1, got {self.window!r}")
        if self.evaluations is not None:
            if not self.evaluations:
                raise CompareError("evaluations: give at least one, or None for the protocol's")
            for name, settings in self.evaluations.items():
                if not isinstance(settings, EvalSettings) or not name or "/" in name:
                    raise CompareError(
                        f"evaluations: {name!r} must name EvalSettings (no '/'), got {settings!r}"
                    )
                if isinstance(settings, LookSettings):
                    _check_look(name, settings)
        if self.trunks is not None:
            unknown = [t for t in self.trunks if t not in TRUNKS]
            if not self.trunks or unknown or len(set(self.trunks)) != len(self.trunks):
                raise CompareError(
                    f"trunks must be distinct names of {', '.join(TRUNKS)}, got {list(self.trunks)}"
                )

    def evaluation_settings(self) -> dict[str, EvalSettings]:
        """The evaluations by name: :attr:`evaluations`, or the one of the protocol fields."""
        if self.evaluations is not None:
            return dict(self.evaluations)
        one = EvalSettings(
            protocol=self.protocol,
            trials=self.trials,
            objects=self.objects,
            seed=self.eval_seed,
            max_actions=self.max_actions,
            cases_dir=self.cases_dir,
            mesh_dir=self.mesh_dir,
        )
        return {self.protocol: one}


@dataclass(frozen=True)
class RunJob:
    """One training run of the comparison."""

    agent: str
    seed: int
    kind: str
    """``learned`` or ``rule``."""
    run_dir: Path
    config: Any
    """Its :class:`~pushgrasp.config.schema.TrainConfig`."""
    trunk: str | None = None
    """A Table 2 run's trunk (:func:`with_trunk`); ``None``: the preset's network."""

    @property
    def name(self) -> str:
        base = self.agent if self.trunk is None else f"{self.agent}-{self.trunk}"
        return f"{base}-s{self.seed}"


@dataclass(frozen=True)
class EvalJob:
    """One evaluation: a learned run's newest checkpoint, or a rule agent by name, under one of the
    comparison's evaluations."""

    name: str
    """The unit evaluated: ``<agent>-s<seed>`` (``<agent>-<trunk>-s<seed>``) for a learned run, ``<agent>`` for
    a rule agent."""
    agent: str
    run: RunJob | None
    """The learned run whose checkpoint is evaluated; ``None`` for a rule agent."""
    config: Any
    """The train config the simulator settings come from."""
    result_path: Path
    evaluation: str
    """The evaluation's name (:meth:`CompareConfig.evaluation_settings`)."""
    settings: EvalSettings
    """Its settings."""
    key: str
    """What ``compare.json`` records it under: the result's path under ``results/`` without ``.json``."""


@dataclass(frozen=True)
class ComparePlan:
    """Everything :func:`compare` will do, checked before any work."""

    config: CompareConfig
    out: Path
    runs: tuple[RunJob, ...]
    evals: tuple[EvalJob, ...]
    evaluations: dict[str, EvalSettings]
    """The evaluations by name, in table order."""
    trials: dict[str, int]
    """Trials of each evaluation's plan."""
    stored: tuple[str, ...] = ()
    """Units found whole in the store, not run again."""


@dataclass(frozen=True)
class CompareResult:
    """What :func:`compare` did and wrote."""

    out: Path
    markdown: str
    table_path: Path
    results: dict[str, Path]
    """Evaluation name → result JSON."""
    iterations: dict[str, int]
    """Run name → iterations of the checkpoint evaluated (learned) / of the run (rule)."""
    trained: list[str] = field(default_factory=list)
    """Runs trained (or resumed) by this call."""
    evaluated: list[str] = field(default_factory=list)
    """Evaluations made by this call (the others were reused)."""
    plots: list[Path] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)


def vpg_logs_of(plan: ComparePlan, job: EvalJob) -> Path:
    """Where a stored comparison's evaluation writes its trials in VPG's session layout (the store keeps them)."""
    return plan.out / "vpg" / job.evaluation / job.name


def trials_text(n: int) -> str:
    """``1 trial``, ``20 trials``."""
    return f"{n} trial{'s' if n != 1 else ''}"


def _check_existing(job: RunJob) -> None:
    """``CompareError`` if ``job.run_dir`` already holds a run of another agent or config."""
    path = job.run_dir / "config.json"
    if not path.exists():
        return
    try:
        rule = read_rule_run(job.run_dir)
        if rule is not None:
            if job.kind != "rule" or rule.agent != job.agent:
                raise CompareError(
                    f"{str(job.run_dir)!r} holds a {rule.agent!r} run, not a {job.agent!r} run"
                )
            saved = rule.config
        else:
            if job.kind == "rule":
                raise CompareError(
                    f"{str(job.run_dir)!r} holds a learned agent's run, not a {job.agent!r} run"
                )
            saved = load_config(path)
    except ConfigError as error:
        raise CompareError(f"{str(job.run_dir)!r}: {error}") from error
    if job.kind != "rule" and saved.agent_name != job.agent:
        raise CompareError(f"{str(job.run_dir)!r} holds a {saved.agent_name!r} run, not a {job.agent!r} run")
    diff = config_diff(config_to_dict(saved), config_to_dict(job.config))
    if diff:
        raise CompareError(
            f"{str(job.run_dir)!r} was trained with another config ({'; '.join(diff)}); compare reuses runs only "
            "with the same preset and overrides: use another --out, or the settings of that run"
        )


def _check_look(name: str, settings: LookSettings) -> None:
    if settings.appearance not in APPEARANCES:
        raise CompareError(
            f"evaluation {name!r}: unknown appearance {settings.appearance!r}; expected one of "
            f"{', '.join(APPEARANCES)}"
        )
    if settings.depth_filter is not None and settings.depth_filter not in DEPTH_FILTERS:
        raise CompareError(
            f"evaluation {name!r}: unknown depth filter {settings.depth_filter!r}; expected one of "
            f"{', '.join(DEPTH_FILTERS)}"
        )


def _stored_whole(store: Path | None, name: str, evaluations: dict[str, EvalSettings], probe: bool) -> bool:
    """Whether ``store/<name>/`` holds the unit with every evaluation (and, learned with ``probe``, its
    value probe): such a unit is not run again."""
    if store is None or not (store / name / "unit.json").is_file():
        return False
    results = store / name / "results"
    return all((results / f"{e}.json").is_file() for e in evaluations) and (
        not probe or (store / name / "values.json").is_file()
    )


def plan_compare(config: CompareConfig) -> ComparePlan:
    """Check every setting (agents, preset, overrides, evaluations, existing runs) and list the work."""
    out = Path(config.out).resolve()  # Ray actors on other machines start elsewhere
    store = None if config.store is None else Path(config.store).resolve()
    try:
        specs = [get_agent(name) for name in config.agents]
    except ValueError as error:
        raise CompareError(str(error)) from error
    if config.trunks is not None:
        rules = [spec.name for spec in specs if spec.kind == RULE]
        if rules:
            raise CompareError(f"trunks: {', '.join(rules)} is a rule agent, it has no trunk to change")
    evaluations = config.evaluation_settings()
    trials = {}
    for name, settings in evaluations.items():
        try:
            trials[name] = len(make_plan(settings).trials)
        except (ValueError, KeyError, FileNotFoundError) as error:
            where = "evaluation" if config.evaluations is None else f"evaluation {name!r}"
            raise CompareError(f"{where}: {error}") from error

    def eval_job(unit: str, agent: str, run: RunJob | None, train_config: Any, evaluation: str) -> EvalJob:
        key = unit if config.evaluations is None else f"{evaluation}/{unit}"
        path = out / "results" / f"{key}.json"
        return EvalJob(unit, agent, run, train_config, path, evaluation, evaluations[evaluation], key)

    runs, evals, stored = [], [], []
    for spec in specs:
        rule = spec.kind == RULE
        for trunk in config.trunks or (None,):
            for seed in config.seeds:
                try:
                    train_config = make_config(
                        config.preset,
                        agent=None if rule else spec.name,
                        overrides=list(config.overrides),
                        iterations=config.iterations,
                        seed=seed,
                        trunk=trunk,
                    )
                    train_config.check_names()
                except ValueError as error:
                    raise CompareError(f"{spec.name}: {error}") from error
                job = RunJob(spec.name, seed, spec.kind, out / "runs" / "", train_config, trunk)
                job = replace(job, run_dir=out / "runs" / job.name)
                if not rule and _stored_whole(store, job.name, evaluations, config.probe):
                    stored.append(job.name)
                    continue
                if rule and not config.rule_runs:
                    continue
                _check_existing(job)
                runs.append(job)
                if not rule:
                    evals += [eval_job(job.name, spec.name, job, train_config, e) for e in evaluations]
        if rule:
            if _stored_whole(store, spec.name, evaluations, False):
                stored.append(spec.name)
                continue
            first = make_config(config.preset, overrides=list(config.overrides), iterations=config.iterations)
            evals += [eval_job(spec.name, spec.name, None, first, e) for e in evaluations]
    return ComparePlan(config, out, tuple(runs), tuple(evals), evaluations, trials, tuple(stored))
