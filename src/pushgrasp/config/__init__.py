"""The training configuration: typed sections, presets, ``section.key=value`` overrides, JSON.

    from pushgrasp.config import make_config
    config = make_config("fast", agent="medqn", overrides=["env.num_objects=5"], iterations=1000, seed=1)

:mod:`~pushgrasp.config.schema` (``TrainConfig``, parsing, the key table), :mod:`~pushgrasp.config.sections`
(replay, loop, Ray), :mod:`~pushgrasp.config.presets` (``paper``, ``cpu``, ``fast``); the work cell's own
section is :class:`pushgrasp.sim.settings.EnvConfig`. Names are imported lazily.
"""

from __future__ import annotations

from pushgrasp.lazy import lazy_exports

_EXPORTS = {
    "PRESETS": "presets",
    "apply_overrides": "presets",
    "describe_keys": "presets",
    "make_config": "presets",
    "preset": "presets",
    "with_agent_variant": "presets",
    "ConfigError": "schema",
    "TrainConfig": "schema",
    "config_from_dict": "schema",
    "config_to_dict": "schema",
    "load_config": "schema",
    "save_config": "schema",
    "DistributedConfig": "sections",
    "ReplayConfig": "sections",
    "TrainingConfig": "sections",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports("pushgrasp.config", _EXPORTS)
