"""Trained models shipped inside the package, and their file format (the export that turns a
training checkpoint into one is :func:`pushgrasp.runs.loading.export_pretrained`).

A pretrained file holds what acting needs and nothing of training's state (no target network, optimizer
or replay): the online network's weights (fp32 by default, so the file acts exactly like its checkpoint; ``float16``
halves the size at the cost of rounding the Q-maps slightly — ``tests/agents/test_pretrained.py`` bounds it),
the agent config that rebuilds the network, the heightmap shape, the whole training config, the simulator
settings the policy was trained under, and where it came from (run, checkpoint iteration, seed, command,
training wall time, library versions). It is one ``torch.save`` dict readable with ``weights_only=True``::

    pushgrasp export --checkpoint runs/ship --out my-model.pt      # from a run's newest checkpoint
    pushgrasp evaluate --checkpoint my-model.pt --protocol clutter # any command taking --checkpoint
    pushgrasp evaluate --checkpoint default ...                    # the model shipped in the package

Names in :data:`PRETRAINED` (``default``) resolve to files in this package's ``weights/`` folder.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch

from pushgrasp.agents.medqn import MEDQNAgent, MEDQNConfig

PRETRAINED_FORMAT = "pushgrasp.pretrained/1"
WEIGHTS_DIR = Path(__file__).with_name("weights")
PRETRAINED: dict[str, str] = {"default": "medqn-fast-blocks.pt"}
"""Shipped models by name → file in :data:`WEIGHTS_DIR`."""
WEIGHT_DTYPES = {"float16": torch.float16, "bfloat16": torch.bfloat16, "float32": torch.float32}
"""Storage types a pretrained file's weights may have (``pushgrasp export --dtype``)."""


@dataclass(frozen=True)
class Pretrained:
    """A loaded pretrained file: the agent (acting only) and what the file says about it."""

    agent: Any
    """A :class:`~pushgrasp.agents.medqn.MEDQNAgent` with the file's weights in fp32."""
    agent_name: str
    """The variant it was trained as (``medqn``, ``vpg``, …)."""
    env: dict[str, Any]
    """The training simulator settings: ``robot``, ``resolution``, ``heightmap``, ``object_set``."""
    provenance: dict[str, Any]
    train_config: dict[str, Any]
    path: Path


def pretrained_path(name: str) -> Path:
    """The file of the shipped model ``name`` (a key of :data:`PRETRAINED`)."""
    if name not in PRETRAINED:
        raise ValueError(f"unknown pretrained model {name!r}; expected one of {sorted(PRETRAINED)}")
    path = WEIGHTS_DIR / PRETRAINED[name]
    if not path.is_file():
        raise ValueError(f"pretrained model {name!r} is missing from the package (expected {str(path)!r})")
    return path


def is_pretrained(obj: Any) -> bool:
    """Whether a loaded file is a pretrained model (this module's format)."""
    return isinstance(obj, dict) and obj.get("format") == PRETRAINED_FORMAT


def load_pretrained(
    source: str | os.PathLike[str] | dict[str, Any],
    device: str = "cpu",
    path: Path | None = None,
    action_mask: str | None = None,
) -> Pretrained:
    """The model of a pretrained file: a name of :data:`PRETRAINED`, a path, or the already-loaded dict;
    its agent acts over the action set ``action_mask`` (``None``: the one it was trained with)."""
    if isinstance(source, dict):
        document = source
    else:
        path = pretrained_path(str(source)) if str(source) in PRETRAINED else Path(source)
        try:
            document = torch.load(path, map_location=device, weights_only=True)
        except Exception as error:  # not a torch file, or not plain tensors and containers
            raise ValueError(f"cannot read a pretrained model from {str(path)!r}: {error}") from error
    where = str(path) if path is not None else "the given document"
    if not is_pretrained(document):
        raise ValueError(f"{where} is not a pretrained model (format {PRETRAINED_FORMAT!r})")
    config = MEDQNConfig.from_dict(document["agent_config"])
    if action_mask is not None:
        config = replace(config, action_mask=action_mask)
    shape = tuple(int(v) for v in document["heightmap_shape"])
    agent = MEDQNAgent(config, shape, device=device)
    reference = agent.online.state_dict()
    weights = {
        key: value.to(reference[key].dtype) if key in reference else value
        for key, value in document["network"].items()
    }
    agent.online.load_state_dict(weights)  # strict: a file for another architecture fails here
    agent.sync_target()
    return Pretrained(
        agent=agent,
        agent_name=str(document.get("agent_name", "medqn")),
        env=dict(document.get("env", {})),
        provenance=dict(document.get("provenance", {})),
        train_config=dict(document.get("train_config", {})),
        path=path if path is not None else Path(""),
    )
