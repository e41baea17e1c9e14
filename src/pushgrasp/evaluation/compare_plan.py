"""What ``pushgrasp compare`` will do: its settings, and the runs and evaluations they imply, all checked
before any work starts (:func:`plan_compare`). Running the plan: :mod:`pushgrasp.evaluation.compare`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pushgrasp.agents.registry import RULE, get_agent
from pushgrasp.config.presets import make_config
from pushgrasp.config.schema import ConfigError, config_to_dict, load_config
from pushgrasp.evaluation.protocols import PROTOCOLS as REGISTERED_PROTOCOLS
from pushgrasp.evaluation.protocols import EvalSettings, make_plan
from pushgrasp.runs.directory import config_diff, read_rule_run

__all__ = [
    "COMPARE_FORMAT",
    "PROTOCOLS",
    "CompareConfig",
    "CompareError",
    "ComparePlan",
    "CompareResult",
    "EvalJob",
    "RunJob",
    "plan_compare",
    "trials_text",
]

COMPARE_FORMAT = "pushgrasp.compare/1"
PROTOCOLS = tuple(REGISTERED_PROTOCOLS)


class CompareError(ValueError):
    """A compare that cannot start: bad settings, or a run directory holding a different run."""


@dataclass(frozen=True)
class CompareConfig:
    """One comparison: which agents and seeds, the training budget, the evaluation protocol."""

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

    @property
    def name(self) -> str:
        return f"{self.agent}-s{self.seed}"


@dataclass(frozen=True)
class EvalJob:
    """One evaluation: a learned run's newest checkpoint, or a rule agent by name."""

    name: str
    """``<agent>-s<seed>`` for a learned run, ``<agent>`` for a rule agent."""
    agent: str
    run: RunJob | None
    """The learned run whose checkpoint is evaluated; ``None`` for a rule agent."""
    config: Any
    """The train config the simulator settings come from."""
    result_path: Path


@dataclass(frozen=True)
class ComparePlan:
    """Everything :func:`compare` will do, checked before any work."""

    config: CompareConfig
    out: Path
    runs: tuple[RunJob, ...]
    evals: tuple[EvalJob, ...]
    settings: Any
    """The protocol's :class:`~pushgrasp.evaluation.protocols.EvalSettings`."""
    trials: int
    """Trials of the evaluation plan."""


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


def plan_compare(config: CompareConfig) -> ComparePlan:
    """Check every setting (agents, preset, overrides, protocol, existing runs) and list the work."""
    out = Path(config.out).resolve()  # Ray actors on other machines start elsewhere
    try:
        specs = [get_agent(name) for name in config.agents]
    except ValueError as error:
        raise CompareError(str(error)) from error
    settings = EvalSettings(
        protocol=config.protocol,
        trials=config.trials,
        objects=config.objects,
        seed=config.eval_seed,
        max_actions=config.max_actions,
        cases_dir=config.cases_dir,
        mesh_dir=config.mesh_dir,
    )
    try:
        eval_plan = make_plan(settings)
    except (ValueError, KeyError, FileNotFoundError) as error:
        raise CompareError(f"evaluation: {error}") from error
    runs, evals = [], []
    for spec in specs:
        for seed in config.seeds:
            try:
                train_config = make_config(
                    config.preset,
                    agent=None if spec.kind == RULE else spec.name,
                    overrides=list(config.overrides),
                    iterations=config.iterations,
                    seed=seed,
                )
                train_config.check_names()
            except ValueError as error:
                raise CompareError(f"{spec.name}: {error}") from error
            job = RunJob(spec.name, seed, spec.kind, out / "runs" / f"{spec.name}-s{seed}", train_config)
            _check_existing(job)
            runs.append(job)
            if spec.kind != RULE:
                evals.append(
                    EvalJob(job.name, spec.name, job, train_config, out / "results" / f"{job.name}.json")
                )
        if spec.kind == RULE:
            first = runs[-len(config.seeds)].config
            evals.append(EvalJob(spec.name, spec.name, None, first, out / "results" / f"{spec.name}.json"))
    return ComparePlan(config, out, tuple(runs), tuple(evals), settings, len(eval_plan.trials))
