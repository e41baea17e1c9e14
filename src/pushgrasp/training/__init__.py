"""Training: the one off-policy loop (learned and rule agents, exact resume), its learners and hooks, ``pushgrasp train``.

    from pushgrasp.training import make_config, train
    config = make_config("fast", agent="medqn", overrides=["env.num_objects=5"], iterations=1000, seed=1)
    result = train(config, "runs/fast", resume=False)

The config lives in :mod:`pushgrasp.config`, runs on disk (checkpoints, logs, loading) in :mod:`pushgrasp.runs`;
names are imported lazily.
"""

from __future__ import annotations

from pushgrasp.lazy import lazy_exports

_EXPORTS = {
    "EvalContext": "training.hooks",
    "EvalHook": "training.hooks",
    "TrainResult": "training.resume",
    "build_agent": "training.learners",
    "greedy_evaluation": "training.hooks",
    "train": "training.loop",
    "train_rule_agent": "training.loop",
    # what a training script needs beside them, from their homes
    "ConfigError": "config.schema",
    "TrainConfig": "config.schema",
    "load_config": "config.schema",
    "make_config": "config.presets",
    "ResumeError": "runs.directory",
    "RunLockedError": "runs.directory",
    "load_policy": "runs.loading",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports("pushgrasp.training", _EXPORTS, under="pushgrasp")
