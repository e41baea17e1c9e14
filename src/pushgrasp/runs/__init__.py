"""Runs on disk, the one home of what training writes and everything else reads: the run directory
(:mod:`~pushgrasp.runs.directory`), its checkpoints (:mod:`~pushgrasp.runs.checkpoint`), its CSV and
TensorBoard logs and the one reader of ``log.csv`` (:mod:`~pushgrasp.runs.logs`), VPG's session layout
(:mod:`~pushgrasp.runs.vpg_session`), and loading any ``--checkpoint`` source into a policy or exporting
a pretrained file (:mod:`~pushgrasp.runs.loading`).

    from pushgrasp.runs import load_policy
    policy = load_policy("default")          # the shipped model, or a run directory, a checkpoint, a file

Names are imported lazily, so ``pushgrasp.runs.checkpoint`` (numpy only) stays cheap to import.
"""

from __future__ import annotations

from pushgrasp.lazy import lazy_exports

_EXPORTS = {
    "CheckpointError": "checkpoint",
    "latest_checkpoint": "checkpoint",
    "verify_checkpoint": "checkpoint",
    "write_checkpoint": "checkpoint",
    "ResumeError": "directory",
    "RunLockedError": "directory",
    "RunPaths": "directory",
    "read_rule_run": "directory",
    "export_pretrained": "loading",
    "load_agent": "loading",
    "load_policy": "loading",
    "read_csv_rows": "logs",
    "write_vpg_session": "vpg_session",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports("pushgrasp.runs", _EXPORTS)
