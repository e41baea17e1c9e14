"""Continuing a run: its config on resume, its logs cut back to the checkpoint, its checkpoints' trainer state.

Everything here is the same for a learned agent's run and a rule agent's run (:mod:`pushgrasp.training.loop`);
what differs between them lives in :mod:`pushgrasp.training.learners`; the run directory itself is
:mod:`pushgrasp.runs.directory`'s.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

from pushgrasp.config.schema import TrainConfig, config_to_dict, load_config
from pushgrasp.io import interrupts_deferred
from pushgrasp.runs.checkpoint import (
    CheckpointError,
    LoadedCheckpoint,
    latest_checkpoint,
    list_checkpoints,
    set_aside,
    write_checkpoint,
)
from pushgrasp.runs.directory import (
    RESUMABLE_TRAINING_FIELDS,
    ResumeError,
    RunPaths,
    config_diff,
    holds_run,
    read_rule_run,
    refuse_existing_run,
)
from pushgrasp.runs.logs import CSV_COLUMNS, CsvLog, TensorBoardLog, read_csv_rows, truncate_csv
from pushgrasp.training.episodes import LoopState

__all__ = ["TrainResult", "resolve_learned_config", "resolve_rule_config", "resume_point"]

_Parsed = TypeVar("_Parsed")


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
    actor_nodes: int = 0
    """Ray actor–learner runs: the Ray nodes the actors started on."""


def reporter(report: Callable[[str], None] | None) -> Callable[[str], None]:
    """``report``, or one that prints notices to stderr."""
    return report or (lambda message: print(message, file=sys.stderr, flush=True))


# ----------------------------------------------------------------------------------------------- config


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
    logged = len(read_csv_rows(paths.csv))

    def usable(ckpt: LoadedCheckpoint) -> None:
        wrote = ckpt.metadata.get("csv_rows")
        if isinstance(wrote, int) and wrote > logged:  # a cut log: resume where its rows still reach
            raise CheckpointError(
                ckpt.path, f"it had written {wrote} rows of log.csv, which now holds {logged}"
            )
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
