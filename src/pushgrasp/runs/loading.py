"""One way from any ``--checkpoint`` source to an agent: the home of loading (and exporting) trained models.

A source is a name of :data:`pushgrasp.agents.pretrained.PRETRAINED` (``default``: the model shipped in the
package; a name is taken as one only when no such path exists), a pretrained file (``pushgrasp export``), a
training checkpoint directory (``ckpt-NNNNNNNN``, verified first), a run directory or its ``checkpoints/``
(the newest checkpoint that verifies), or a ``.pt`` file holding a ``MEDQNAgent.state_dict()`` (at the top
level or under ``"agent"``). :func:`load_policy` turns it into a
:class:`~pushgrasp.agents.greedy.GreedyAgentPolicy` that carries the training run's simulator settings
(robot, resolution, heightmap source, object set) as defaults for whoever runs it: evaluation, the demo, a
fine-tune (``training.init_from``) or a real robot.

This module sits one floor above checkpoints and configs (it reads both) and below evaluation; the
pretrained file's format itself stays with the agents (:mod:`pushgrasp.agents.pretrained`).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from pushgrasp.agents.greedy import GreedyAgentPolicy
from pushgrasp.agents.medqn import MEDQNAgent, MEDQNConfig
from pushgrasp.agents.pretrained import (
    PRETRAINED,
    PRETRAINED_FORMAT,
    WEIGHT_DTYPES,
    is_pretrained,
    load_pretrained,
    pretrained_path,
)
from pushgrasp.checks import one_of
from pushgrasp.config.schema import TrainConfig, config_from_dict
from pushgrasp.io import atomic_write
from pushgrasp.models import check_device
from pushgrasp.numerics import check_precision
from pushgrasp.perception.action_masks import check_action_mask
from pushgrasp.perception.depth_filter import DEPTH_FILTERS
from pushgrasp.runs.checkpoint import MANIFEST_NAME, CheckpointError, latest_checkpoint, verify_checkpoint
from pushgrasp.runs.logs import read_csv_rows
from pushgrasp.sim.settings import EnvConfig

__all__ = [
    "ENV_DEFAULTS",
    "check_init_from",
    "checkpoint_directory",
    "env_defaults",
    "export_pretrained",
    "initialise_from",
    "load_agent",
    "load_policy",
    "load_torch_file",
    "loaded_precision",
]

_MEDQN_FORMAT_PREFIX = "pushgrasp.medqn/"


ENV_DEFAULTS = {
    "robot": "robot",
    "resolution": "resolution",
    "heightmap": "heightmap_source",
    "object_set": "object_set",
    "depth_filter": "depth_filter",
}
"""What a trained policy carries of its training simulator (a pretrained file's ``env``; a policy's
``env_defaults``), by name → the :class:`EnvConfig` field it comes from."""


def env_defaults(env: EnvConfig | dict[str, Any]) -> dict[str, Any]:
    """:data:`ENV_DEFAULTS` of a training run's ``env`` section, or of a pretrained file's ``env`` (the keys
    it has: older files lack some)."""
    if isinstance(env, dict):
        return {key: env[key] for key in ENV_DEFAULTS if key in env}
    return {key: getattr(env, field) for key, field in ENV_DEFAULTS.items()}


def checkpoint_directory(path: Path) -> Path:
    """The checkpoint directory for ``path``: itself (it has a manifest), or the newest one that verifies
    under ``path/checkpoints`` or ``path``."""
    if (path / MANIFEST_NAME).is_file():
        return path
    root = path / "checkpoints" if (path / "checkpoints").is_dir() else path
    loaded = latest_checkpoint(root)
    if loaded is None:
        raise ValueError(
            f"no usable checkpoint in {str(path)!r}: expected a checkpoint directory (with manifest.json), "
            "a run directory with checkpoints/, or an agent state file (.pt)"
        )
    return loaded.path


def load_torch_file(path: str | os.PathLike[str], device: str = "cpu") -> Any:
    """``torch.load(path, weights_only=True)``: tensors and plain containers only, never arbitrary pickles.
    ``ValueError`` "``<path>`` is not a pushgrasp checkpoint/agent file (<short reason>)" for anything else
    (PyTorch's own text would suggest ``weights_only=False``, which runs whatever code the file holds)."""
    try:
        return torch.load(path, map_location=device, weights_only=True)
    except FileNotFoundError:
        raise
    except Exception as error:  # pickle, zip, EOF, key errors: torch.load has no one error type
        text = str(error)
        if Path(path).is_file() and Path(path).stat().st_size == 0:
            reason = "the file is empty"
        elif "Unsupported global" in text:
            reason = "it holds Python objects other than tensors and plain containers, which are never loaded"
        elif "zip archive" in text or "inline_container" in text:
            reason = "a damaged or truncated torch file, or another zip archive"
        else:
            reason = "not a file written by torch.save"
        raise ValueError(f"{str(path)!r} is not a pushgrasp checkpoint/agent file ({reason})") from error


def load_agent(
    checkpoint: str | os.PathLike[str], device: str = "cpu", action_mask: str | None = None
) -> tuple[MEDQNAgent, TrainConfig]:
    """The agent stored in a training checkpoint directory (verified first), acting over the action set
    ``action_mask`` (``None``: the run's), and the run's config."""
    loaded = verify_checkpoint(checkpoint)
    config = config_from_dict(loaded.metadata["config"])
    agent_config = (
        config.agent if action_mask is None else dataclasses.replace(config.agent, action_mask=action_mask)
    )
    agent = MEDQNAgent(agent_config, config.heightmap_shape, device=device)
    state = load_torch_file(loaded.path / "agent.pt", device)
    if not isinstance(state, dict) or not isinstance(state.get("agent"), dict):
        raise ValueError(f"{str(loaded.path / 'agent.pt')!r} is not a pushgrasp agent file (no agent state)")
    agent.load_state_dict(state["agent"])
    return agent, config


def _agent_state(obj: Any) -> dict[str, Any] | None:
    """The MEDQNAgent state dict in a loaded file: the file itself or its ``agent`` entry."""
    if not isinstance(obj, dict):
        return None
    if str(obj.get("format", "")).startswith(_MEDQN_FORMAT_PREFIX):
        return obj
    for key in ("agent", "agent_state"):
        inner = obj.get(key)
        if isinstance(inner, dict) and str(inner.get("format", "")).startswith(_MEDQN_FORMAT_PREFIX):
            return inner
    return None


def _policy_from_state_file(
    path: Path, device: str, repeat_radius: float, action_mask: str | None
) -> GreedyAgentPolicy:
    document = load_torch_file(path, device)
    if is_pretrained(document):
        model = load_pretrained(document, device=device, path=path, action_mask=action_mask)
        return GreedyAgentPolicy(
            model.agent,
            name=model.agent_name,
            source=str(path),
            env_defaults=env_defaults(model.env),
            repeat_radius=repeat_radius,
        )
    state = _agent_state(document)
    if state is None:
        raise ValueError(
            f"{str(path)!r} is not a pushgrasp checkpoint/agent file (it holds neither a pretrained model "
            "(pushgrasp export) nor an ME-DQN agent state (a MEDQNAgent.state_dict()))"
        )
    config = MEDQNConfig.from_dict(state["config"])
    if action_mask is not None:
        config = dataclasses.replace(config, action_mask=action_mask)
    agent = MEDQNAgent(config, tuple(int(v) for v in state["heightmap_shape"]), device=device)
    agent.load_state_dict(state)
    return GreedyAgentPolicy(agent, name="medqn", source=str(path), repeat_radius=repeat_radius)


def loaded_precision(saved: str) -> str:
    """The precision a loaded model runs at when the user names none: ``fp32`` stays ``fp32``; ``bf16`` and
    ``auto`` become ``auto`` (bf16 only where the device computes it natively: ``pushgrasp.models.resolve_precision``), since
    where bf16 is emulated (an AVX2-only CPU) it is about 7× slower than fp32 for the same decisions."""
    return "fp32" if saved == "fp32" else "auto"


def load_policy(
    checkpoint_path: str | os.PathLike[str],
    device: str = "cpu",
    repeat_radius: float = 0.02,
    action_mask: str | None = None,
    precision: str | None = None,
) -> GreedyAgentPolicy:
    """The trained agent of ``checkpoint_path`` (any source of the module docstring), acting greedily with
    the no-retry rule of ``repeat_radius`` metres (0: the plain argmax) over the action set ``action_mask``
    (``MEDQNConfig.action_mask``; ``None``: the one it was trained with), its networks at ``precision``
    (``fp32``, ``bf16``, ``auto``; ``None``: :func:`loaded_precision` of the saved one). A checkpoint's or
    pretrained file's training config names the policy (the agent variant) and supplies the training robot,
    resolution, heightmap source and object set as ``env_defaults``."""
    check_device(device)
    if action_mask is not None:
        check_action_mask(action_mask)
    if precision is not None:
        check_precision(precision)
    policy = _load_policy(checkpoint_path, device, repeat_radius, action_mask)
    agent = policy.agent
    agent.set_precision(precision or loaded_precision(agent.config.network.precision))
    return policy


def _load_policy(
    checkpoint_path: str | os.PathLike[str], device: str, repeat_radius: float, action_mask: str | None
) -> GreedyAgentPolicy:
    path = Path(checkpoint_path)
    if not path.exists() and str(checkpoint_path) in PRETRAINED:
        path = pretrained_path(str(checkpoint_path))
    if not path.exists():
        raise ValueError(
            f"checkpoint {str(path)!r} does not exist (shipped models by name: {', '.join(sorted(PRETRAINED))})"
        )
    if path.is_file():
        return _policy_from_state_file(path, device, repeat_radius, action_mask)
    directory = checkpoint_directory(path)
    try:
        agent, train_config = load_agent(directory, device=device, action_mask=action_mask)
    except CheckpointError as error:
        raise ValueError(str(error)) from error
    except (KeyError, FileNotFoundError) as error:
        raise ValueError(f"checkpoint {str(directory)!r} lacks {error}") from error
    return GreedyAgentPolicy(
        agent,
        name=train_config.agent_name,
        source=str(directory),
        env_defaults=env_defaults(train_config.env),
        repeat_radius=repeat_radius,
    )


# ----------------------------------------------------------------------------------------- fine-tuning


def check_init_from(source: str) -> None:
    """``ValueError`` unless ``training.init_from`` names something :func:`load_policy` can read."""
    if not Path(source).exists() and source not in PRETRAINED:
        raise ValueError(
            f"training.init_from={source!r} does not exist; expected a pretrained file, a checkpoint or run "
            f"directory, or one of {sorted(PRETRAINED)}"
        )


def initialise_from(agent: MEDQNAgent, source: str, device: str) -> None:
    """Load the online (and target) network weights of ``source`` into ``agent`` — a fine-tune's start."""
    donor = load_policy(source, device=device).agent
    if donor.heightmap_shape != agent.heightmap_shape:
        raise ValueError(
            f"training.init_from={source!r} was trained on {donor.heightmap_shape} heightmaps, this run has "
            f"{agent.heightmap_shape}"
        )
    try:
        agent.online.load_state_dict(donor.online.state_dict())
    except RuntimeError as error:  # another trunk, width or head: the state dicts do not match
        raise ValueError(f"training.init_from={source!r} holds another network: {error}") from error
    agent.sync_target()


# ------------------------------------------------------------------------------------------------ export


def _training_wall_seconds(run_dir: Path, iteration: int) -> float | None:
    """Sum of the run log's per-iteration ``seconds`` up to ``iteration`` (``None`` without a log)."""
    log = run_dir / "log.csv"
    if not log.is_file():
        return None
    rows = read_csv_rows(log)
    return sum(float(row["seconds"] or 0.0) for row in rows if int(row["iteration"]) <= iteration)


def export_pretrained(
    checkpoint: str | os.PathLike[str],
    out: str | os.PathLike[str],
    dtype: str = "float32",
    command: str | Sequence[str] | None = None,
    depth_filter: str | None = None,
) -> Path:
    """Write the pretrained file of a training ``checkpoint`` (a checkpoint directory, or a run directory
    and its newest checkpoint that verifies) to ``out``, atomically; returns ``out``.

    ``dtype`` stores the floating-point weights as ``float32`` (default), ``float16`` or ``bfloat16``;
    ``command`` (the training command line) is recorded in the provenance. ``depth_filter`` (one of
    :data:`~pushgrasp.perception.depth_filter.DEPTH_FILTERS`) is the filter the model is deployed with,
    which evaluation and the real cell then apply without a flag; default: the one it was trained with.
    The provenance keeps the training's."""
    one_of("dtype", dtype, sorted(WEIGHT_DTYPES))
    if depth_filter is not None:
        one_of("depth_filter", depth_filter, DEPTH_FILTERS)
    directory = checkpoint_directory(Path(checkpoint))
    loaded = verify_checkpoint(directory)
    train_dict = loaded.metadata["config"]
    config = config_from_dict(train_dict)
    agent, _ = load_agent(directory)
    weights = {
        key: value.to(WEIGHT_DTYPES[dtype]) if value.is_floating_point() else value
        for key, value in agent.online.state_dict().items()
    }
    run_dir = directory.parent.parent if directory.parent.name == "checkpoints" else directory.parent
    if isinstance(command, Sequence) and not isinstance(command, str):
        command = " ".join(command)
    document = {
        "format": PRETRAINED_FORMAT,
        "agent_name": config.agent_name,
        "agent_config": agent.config.to_dict(),
        "heightmap_shape": list(agent.heightmap_shape),
        "network": weights,
        "dtype": dtype,
        "env": env_defaults(config.env) | ({} if depth_filter is None else {"depth_filter": depth_filter}),
        "train_config": train_dict,
        "provenance": {
            "run": run_dir.name,
            "checkpoint": directory.name,
            "iteration": loaded.iteration,
            "checkpoint_created_utc": loaded.manifest.get("created_utc"),
            "seed": config.training.seed,
            "preset": config.preset,
            "command": command,
            "trained_depth_filter": config.env.depth_filter,
            "training_wall_seconds": _training_wall_seconds(run_dir, loaded.iteration),
            "versions": loaded.manifest.get("versions", {}),
        },
    }
    return atomic_write(Path(out), lambda handle: torch.save(document, handle))
