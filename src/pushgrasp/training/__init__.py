"""Training: typed config and presets, the training loop, checkpoints with exact resume, CSV/TensorBoard logs.

    from pushgrasp.training import make_config, train
    config = make_config("fast", agent="medqn", overrides=["env.num_objects=5"], iterations=1000, seed=1)
    result = train(config, "runs/fast", resume=False)

Names are imported lazily, so ``pushgrasp.training.checkpoint`` (numpy only) stays cheap to import.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "PRESETS": "presets",
    "ConfigError": "config",
    "EnvConfig": "config",
    "ReplayConfig": "config",
    "TrainConfig": "config",
    "TrainingConfig": "config",
    "apply_overrides": "presets",
    "config_from_dict": "config",
    "config_to_dict": "config",
    "describe_keys": "presets",
    "load_config": "config",
    "make_config": "presets",
    "preset": "presets",
    "save_config": "config",
    "with_agent_variant": "presets",
    "EvalContext": "hooks",
    "EvalHook": "hooks",
    "TrainResult": "run",
    "ResumeError": "run",
    "RunLockedError": "run",
    "build_agent": "learners",
    "greedy_evaluation": "hooks",
    "train_rule_agent": "loop",
    "load_agent": "loading",
    "load_policy": "loading",
    "export_pretrained": "loading",
    "train": "loop",
    "CheckpointError": "checkpoint",
    "latest_checkpoint": "checkpoint",
    "verify_checkpoint": "checkpoint",
    "write_checkpoint": "checkpoint",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'pushgrasp.training' has no attribute {name!r}")
    return getattr(importlib.import_module(f"pushgrasp.training.{module}"), name)


def __dir__() -> list[str]:
    return __all__
