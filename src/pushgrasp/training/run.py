"""A run directory: its files, its lock, its config on resume, its logs and its checkpoints' trainer state.

Everything here is the same for a learned agent's run and a rule agent's run (:mod:`pushgrasp.training.loop`);
what differs between them lives in :mod:`pushgrasp.training.learners`.

A rule run's ``config.json`` is a wrapper ``{"format": RULE_RUN_FORMAT, "agent": NAME, "config": <TrainConfig>}``
so that the learned loop (and ``pushgrasp train --resume``) refuse it instead of mistaking it for a learned
run (:func:`read_rule_run`).
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable, Mapping
from contextlib import AbstractContextManager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

from pushgrasp.agents.registry import RULE, list_agents
from pushgrasp.io import exclusive_lock, interrupts_deferred
from pushgrasp.training.checkpoint import (
    CheckpointError,
    LoadedCheckpoint,
    latest_checkpoint,
    list_checkpoints,
    set_aside,
    write_checkpoint,
)
from pushgrasp.training.config import ConfigError, TrainConfig, config_from_dict, config_to_dict, load_config
from pushgrasp.training.episodes import LoopState
from pushgrasp.training.logging import CSV_COLUMNS, CsvLog, TensorBoardLog, truncate_csv

__all__ = [
    "RESUMABLE_TRAINING_FIELDS",
    "RULE_RUN_FORMAT",
    "ResumeError",
    "RuleRun",
    "RunLockedError",
    "RunPaths",
    "TrainResult",
    "config_diff",
    "read_rule_run",
    "rule_run_to_dict",
]

RULE_RUN_FORMAT = "pushgrasp.rule-run/1"
_Parsed = TypeVar("_Parsed")


class RunLockedError(RuntimeError):
    """Another trainer holds the run directory."""


class ResumeError(ValueError):
    """``--resume`` cannot continue the run: another config than the run's saved one, no usable checkpoint
    (without ``from_scratch``), or the run already has the iterations asked for."""


@dataclass(frozen=True)
class RunPaths:
    """Where a run keeps its files."""

    root: Path

    @property
    def config(self) -> Path:
        return self.root / "config.json"

    @property
    def csv(self) -> Path:
        return self.root / "log.csv"

    @property
    def tensorboard(self) -> Path:
        return self.root / "tensorboard"

    @property
    def checkpoints(self) -> Path:
        return self.root / "checkpoints"

    @property
    def lock(self) -> Path:
        return self.root / ".lock"

    @property
    def vpg(self) -> Path:
        """The run's log in VPG's session layout (:mod:`pushgrasp.training.vpg_session`)."""
        return self.root / "vpg"

    def replay(self, config: TrainConfig) -> Path:
        return Path(config.replay.directory) if config.replay.directory else self.root / "replay"


@dataclass(frozen=True)
class TrainResult:
    """What a training run did."""

    run_dir: Path
    iterations: int
    episodes: int
    resumed_from: int | None
    last_checkpoint: Path | None
    mean_seconds_per_iteration: float
    evaluations: list[dict[str, float]]
    checkpoint_seconds: list[float]
    """Wall seconds of each checkpoint written."""
    actor_restarts: int = 0
    """Ray actor–learner runs: actors that died and were restarted."""
    lost_transitions: int = 0
    """… and the environment steps lost with them (the chunks they were acting)."""


def run_lock(paths: RunPaths) -> AbstractContextManager[None]:
    """One trainer per run directory: a second one would interleave CSV rows and checkpoints."""
    return exclusive_lock(
        paths.lock, lambda: RunLockedError(f"another training process holds {str(paths.root)!r}")
    )


def reporter(report: Callable[[str], None] | None) -> Callable[[str], None]:
    """``report``, or one that prints notices to stderr."""
    return report or (lambda message: print(message, file=sys.stderr, flush=True))


# ----------------------------------------------------------------------------------------------- config


def holds_run(paths: RunPaths) -> bool:
    """Whether ``paths`` holds a run: its ``config.json`` (written once a start succeeded) or a checkpoint."""
    return paths.config.exists() or bool(list_checkpoints(paths.checkpoints))


def refuse_existing_run(paths: RunPaths) -> None:
    """A new run must not write over one already in ``paths``."""
    if holds_run(paths):
        raise FileExistsError(
            f"{str(paths.root)!r} already holds a run; pass --resume to continue it or choose another "
            "--run-dir"
        )


RESUMABLE_TRAINING_FIELDS = ("iterations", "torch_threads")
"""``training`` settings a resumed (or reused) run may change: how long it runs and on how many threads —
neither changes what is learned, and a run continued on another machine needs the second."""


def config_diff(have: Mapping[str, Any], want: Mapping[str, Any]) -> list[str]:
    """``section.key: have → want`` for every entry two config dicts (:func:`config_to_dict`) differ in,
    :data:`RESUMABLE_TRAINING_FIELDS` excluded (a resumed or reused run may run longer, on other threads)."""
    have, want = json.loads(json.dumps(have)), json.loads(json.dumps(want))
    for side in (have, want):
        for name in RESUMABLE_TRAINING_FIELDS:
            side.get("training", {}).pop(name, None)
    diff = []
    for key in sorted(set(have) | set(want)):
        a, b = have.get(key), want.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            diff += [
                f"{key}.{k}: {a.get(k)!r} → {b.get(k)!r}"
                for k in sorted(set(a) | set(b))
                if a.get(k) != b.get(k)
            ]
        elif a != b:
            diff.append(f"{key}: {a!r} → {b!r}")
    return diff


def resumed_config(saved: TrainConfig, config: TrainConfig, paths: RunPaths) -> TrainConfig:
    """``saved`` with ``config``'s :data:`RESUMABLE_TRAINING_FIELDS`; :class:`ResumeError` if they differ in
    anything else."""
    diff = config_diff(config_to_dict(saved), config_to_dict(config))
    if diff:
        raise ResumeError(
            f"--resume continues the run saved in {str(paths.config)!r}; only the iteration count and "
            f"training.torch_threads may change, but the config differs: {'; '.join(diff)}"
        )
    kept = {name: getattr(config.training, name) for name in RESUMABLE_TRAINING_FIELDS}
    return replace(saved, training=replace(saved.training, **kept))


def resolve_learned_config(config: TrainConfig, paths: RunPaths, resume: bool) -> TrainConfig:
    """A learned run's config: ``config`` for a new run; on resume the saved one, with only
    :data:`RESUMABLE_TRAINING_FIELDS` allowed to change."""
    if not resume:
        refuse_existing_run(paths)
        return config
    if not paths.config.exists():
        return config  # nothing to resume: a new run
    return resumed_config(load_config(paths.config), config, paths)


@dataclass(frozen=True)
class RuleRun:
    """What a rule run's ``config.json`` holds."""

    agent: str
    config: TrainConfig


def rule_run_to_dict(agent: str, config: TrainConfig) -> dict[str, Any]:
    """The JSON form of a rule run's ``config.json``."""
    return {"format": RULE_RUN_FORMAT, "agent": agent, "config": config_to_dict(config)}


def read_rule_run(run_dir: str | os.PathLike[str]) -> RuleRun | None:
    """The rule run in ``run_dir``, or ``None`` if its ``config.json`` is missing or a learned run's;
    :class:`ConfigError` if it is a rule run's but broken."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # not ours to judge: the learned loop reports a broken config.json
    if not isinstance(data, dict) or data.get("format") != RULE_RUN_FORMAT:
        return None
    agent = data.get("agent")
    names = list_agents(RULE)
    if not isinstance(agent, str) or agent not in names:
        raise ConfigError(f"{str(path)!r}: 'agent' must be one of {names}, got {agent!r}")
    return RuleRun(agent, config_from_dict(data.get("config", {})))


def resolve_rule_config(agent: str, config: TrainConfig, paths: RunPaths, resume: bool) -> TrainConfig:
    """A rule run's config, as :func:`resolve_learned_config`; a resume must find a run of ``agent``."""
    if not resume:
        refuse_existing_run(paths)
        return config
    if not paths.config.exists():
        return config
    saved = read_rule_run(paths.root)
    if saved is None:
        raise ResumeError(f"{str(paths.root)!r} holds a learned agent's run, not a {agent!r} run")
    if saved.agent != agent:
        raise ResumeError(f"{str(paths.root)!r} holds a {saved.agent!r} run, not a {agent!r} run")
    return resumed_config(saved.config, config, paths)


# ------------------------------------------------------------------------------------------------- logs


def align_csv(
    paths: RunPaths, state: LoopState, ckpt: LoadedCheckpoint | None, resume: bool, say: Callable[[str], None]
) -> None:
    """Cut the CSV back to the rows the checkpoint ``ckpt`` had written (to none when starting afresh)."""
    if ckpt is not None:
        truncate_csv(paths.csv, state.csv_rows, CSV_COLUMNS)
        say(f"pushgrasp train: resuming {paths.root} from {ckpt.path.name} (iteration {state.iteration})")
        return
    if resume and holds_run(paths):
        say(f"pushgrasp train: no usable checkpoint in {paths.checkpoints}; starting from iteration 0")
    if paths.csv.exists():
        truncate_csv(paths.csv, 0, CSV_COLUMNS)


def open_logs(paths: RunPaths, config: TrainConfig, state: LoopState) -> tuple[CsvLog, TensorBoardLog | None]:
    """The CSV log, and the TensorBoard log (dropping events past ``state.iteration``) if configured."""
    csv_log = CsvLog(paths.csv, CSV_COLUMNS)
    tb = (
        TensorBoardLog(paths.tensorboard, purge_step=state.iteration) if config.training.tensorboard else None
    )
    return csv_log, tb


# ------------------------------------------------------------------------------------------ checkpoints


def newest_checkpoint(paths: RunPaths) -> Path | None:
    found = list_checkpoints(paths.checkpoints)
    return found[0][1] if found else None


def write_trainer_checkpoint(
    paths: RunPaths,
    config: TrainConfig,
    state: LoopState,
    *,
    trainer_format: str,
    rngs: Mapping[str, Any],
    metadata: Mapping[str, Any],
    run: Mapping[str, Any],
    parts: Mapping[str, Callable[[Path], None]],
) -> Path:
    """A checkpoint of ``parts`` plus ``trainer.json`` (the loop counters and the random ``rngs``); its
    metadata: ``kind`` and ``agent_name`` from ``metadata``, the counters, then ``run`` (the run's config)."""
    trainer = {"format": trainer_format, "loop": asdict(state), "rng": dict(rngs)}

    def write_trainer(directory: Path) -> None:
        (directory / "trainer.json").write_text(json.dumps(trainer, indent=1))

    with interrupts_deferred():  # Ctrl-C lands after the checkpoint, which the resume then takes
        return write_checkpoint(
            paths.checkpoints,
            state.iteration,
            {**parts, "trainer": write_trainer},
            metadata={
                "kind": metadata["kind"],
                "iteration": state.iteration,
                "episode": state.episode,
                "agent_name": metadata["agent_name"],
                "csv_rows": state.csv_rows,
                **run,
            },
            keep=config.training.keep_checkpoints,
        )


def read_trainer(directory: Path, trainer_format: str) -> dict[str, Any]:
    """``trainer.json`` of a checkpoint; ``ValueError`` unless it has format ``trainer_format``."""
    trainer = json.loads((directory / "trainer.json").read_text())
    if trainer.get("format") != trainer_format:
        raise ValueError(f"trainer.json format {trainer.get('format')!r}, expected {trainer_format!r}")
    return trainer


def latest_usable(
    paths: RunPaths,
    say: Callable[[str], None],
    parse: Callable[[Path], _Parsed],
    errors: tuple[type[Exception], ...],
) -> tuple[LoadedCheckpoint, _Parsed] | None:
    """The newest checkpoint that verifies and that ``parse`` reads without one of ``errors`` (or a JSON
    error), with what it read; nothing is moved (:func:`resume_point` moves the newer, unusable ones aside)."""
    parsed: dict[Path, _Parsed] = {}

    def usable(ckpt: LoadedCheckpoint) -> None:
        try:
            parsed[ckpt.path] = parse(ckpt.path)
        except (*errors, json.JSONDecodeError) as error:
            raise CheckpointError(ckpt.path, f"cannot be parsed ({error})") from error

    ckpt = latest_checkpoint(paths.checkpoints, report=say, usable=usable)
    return None if ckpt is None else (ckpt, parsed[ckpt.path])


def resume_point(
    paths: RunPaths,
    say: Callable[[str], None],
    parse: Callable[[Path], _Parsed],
    errors: tuple[type[Exception], ...],
    iterations: int,
    from_scratch: bool = False,
) -> tuple[LoadedCheckpoint, _Parsed] | None:
    """Where ``--resume`` continues the run in ``paths`` to ``iterations``: its newest usable checkpoint
    (:func:`latest_usable`), or ``None`` to start from iteration 0 — only when ``paths`` holds no run
    (:func:`holds_run`: a fresh or emptied directory, or one a failed start left) or with
    ``from_scratch``. Newer, unusable checkpoints are then moved aside, so the run can write those
    iterations again. :class:`ResumeError`, with nothing in ``paths`` changed, for a run without a usable
    checkpoint (unless ``from_scratch``) or one whose checkpoint already has ``iterations``."""
    found = latest_usable(paths, say, parse, errors)
    where = str(paths.root)
    if found is not None and found[0].iteration >= iterations:
        raise ResumeError(
            f"the run in {where!r} already has {found[0].iteration} iterations ({found[0].path.name}), "
            f"at least the {iterations} asked for: nothing to do; pass a larger --iterations to continue it"
        )
    if found is None and holds_run(paths) and not from_scratch:
        raise ResumeError(
            f"{where!r} holds a run but no usable checkpoint in {str(paths.checkpoints)!r} (see the notices "
            "above, if any); nothing was changed. Pass --from-scratch to start it over from iteration 0 "
            "(its log.csv and config.json are rewritten), or choose another --run-dir"
        )
    for iteration, path in list_checkpoints(paths.checkpoints):
        if found is None or iteration > found[0].iteration:
            say(f"pushgrasp train: moved the unusable {path.name} aside to {set_aside(path).name}")
    return found
