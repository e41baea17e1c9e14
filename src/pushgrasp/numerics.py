"""The precisions a network can run at, by name, and the ``--precision`` option of the commands that load a
model: a torch-free home, so command-line parsers list them without importing torch
(``pushgrasp.models.resolve_precision`` says what each one runs as on a device); and the discounted return,
which training's logs, the value probe and the Ray actors all compute."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np

from pushgrasp.checks import one_of

PRECISIONS = ("fp32", "bf16", "auto")
"""``fp32``; ``bf16`` (autocast, forced even where the device only emulates it); ``auto``: bfloat16 where the
device computes it natively, fp32 elsewhere — on a CPU without AVX-512 BF16 or AMX, bf16 autocast is emulated
and measured 7× slower than fp32."""


def check_precision(precision: object) -> None:
    """Raise ``ValueError`` naming ``precision`` unless it is one of :data:`PRECISIONS`."""
    one_of("precision", precision, PRECISIONS)


def add_precision_argument(parser: argparse.ArgumentParser) -> None:
    """``--precision``: the loaded model's numerics (``pushgrasp.runs.loading.load_policy``)."""
    parser.add_argument(
        "--precision",
        choices=PRECISIONS,
        help="a checkpoint's network precision: fp32, bf16 (forced, even where only emulated) or auto (bf16 "
        "where the device computes it natively); default: fp32 if saved so, else auto",
    )


def discounted_returns(rewards: Sequence[float], gamma: float) -> np.ndarray:
    """``G_t = Σ_{k ≥ 0} γ^k r_{t+k}`` over the given rewards (nothing after the last)."""
    returns = np.zeros(len(rewards), dtype=np.float64)
    running = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        running = float(rewards[t]) + gamma * running
        returns[t] = running
    return returns
