"""Prioritized experience replay: a float64 sum tree in RAM, observations in memory-mapped files on disk."""

from pushgrasp.replay.prioritized import PRIORITY_MODES, PrioritizedReplay, PriorityConfig, ReplaySample
from pushgrasp.replay.storage import (
    DEPTH_DTYPES,
    DEPTH_UNIT_M,
    InsufficientDiskSpaceError,
    ReplayStorage,
    StorageCounters,
    StorageSpec,
)
from pushgrasp.replay.sum_tree import SumTree

__all__ = [
    "DEPTH_DTYPES",
    "DEPTH_UNIT_M",
    "PRIORITY_MODES",
    "InsufficientDiskSpaceError",
    "PrioritizedReplay",
    "PriorityConfig",
    "ReplaySample",
    "ReplayStorage",
    "StorageCounters",
    "StorageSpec",
    "SumTree",
]
