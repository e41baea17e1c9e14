"""A run directory: where its files are, its lock, what a rule run's ``config.json`` holds, and how two
configs differ. Training writes runs (:mod:`pushgrasp.training.resume`), evaluation and the study read them.

A rule run's ``config.json`` is a wrapper ``{"format": RULE_RUN_FORMAT, "agent": NAME, "config": <TrainConfig>}``
so that the learned loop (and ``pushgrasp train --resume``) refuse it instead of mistaking it for a learned
run (:func:`read_rule_run`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pushgrasp.agents.registry import RULE, list_agents
from pushgrasp.config.schema import ConfigError, TrainConfig, config_from_dict, config_to_dict
from pushgrasp.io import exclusive_lock
from pushgrasp.runs.checkpoint import list_checkpoints

__all__ = [
    "RESUMABLE_TRAINING_FIELDS",
    "RULE_RUN_FORMAT",
    "ResumeError",
    "RuleRun",
    "RunLockedError",
    "RunPaths",
    "config_diff",
    "holds_run",
    "newest_checkpoint",
    "read_rule_run",
    "refuse_existing_run",
    "rule_run_to_dict",
    "run_lock",
]


RULE_RUN_FORMAT = "pushgrasp.rule-run/1"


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
        """The run's log in VPG's session layout (:mod:`pushgrasp.runs.vpg_session`)."""
        return self.root / "vpg"

    def replay(self, config: TrainConfig) -> Path:
        return Path(config.replay.directory) if config.replay.directory else self.root / "replay"


def run_lock(paths: RunPaths) -> AbstractContextManager[None]:
    """One trainer per run directory: a second one would interleave CSV rows and checkpoints."""
    return exclusive_lock(
        paths.lock, lambda: RunLockedError(f"another training process holds {str(paths.root)!r}")
    )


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


def newest_checkpoint(paths: RunPaths) -> Path | None:
    found = list_checkpoints(paths.checkpoints)
    return found[0][1] if found else None
