"""The target maths of ME-DQN (``docs/medqn.md``, "Bootstrap targets" and "Loss"): the value ``V(s′)`` of a
next state (hard or soft, single or double), the bootstrap target, the Boltzmann policy's entropy and a
sample from it, the TD loss, and the clamp of values into their bounds. Pure functions of tensors/arrays."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.nn import functional as F

__all__ = [
    "LOSSES",
    "boltzmann_entropy",
    "clamp_values",
    "sample_boltzmann",
    "soft_target",
    "soft_value",
    "weighted_huber",
    "weighted_td_loss",
]

LOSSES = ("mse", "huber")
"""The TD losses :func:`weighted_td_loss` knows (``MEDQNConfig.loss``)."""


def _flat(q: Tensor, name: str) -> Tensor:
    if q.ndim < 2:
        raise ValueError(f"{name} must be [B, ...] with at least 2 dims, got shape {tuple(q.shape)}")
    return q.reshape(q.shape[0], -1).double()


def _check_eta(eta: float) -> float:
    eta = float(eta)
    if not (math.isfinite(eta) and eta >= 0):
        raise ValueError(f"eta must be finite and >= 0, got {eta}")
    return eta


def soft_value(q_online: Tensor | None, q_target: Tensor, eta: float, double: bool) -> Tensor:
    """``[B]`` float64 state values ``V(s′)`` from next-state maps ``[B, ...]`` (all actions); the table in
    ``docs/medqn.md`` ("Bootstrap targets"). ``q_online`` is only needed (and required) with ``double``."""
    eta = _check_eta(eta)
    qt = _flat(q_target, "q_target")
    if not double:
        if eta == 0.0:
            return qt.max(dim=1).values
        return eta * torch.logsumexp(qt / eta, dim=1)
    if q_online is None:
        raise ValueError("double=True needs q_online (the online network's next-state map)")
    qo = _flat(q_online, "q_online")
    if qo.shape != qt.shape:
        raise ValueError(f"q_online {tuple(q_online.shape)} and q_target {tuple(q_target.shape)} must match")
    if eta == 0.0:
        return qt.gather(1, qo.argmax(dim=1, keepdim=True)).squeeze(1)
    log_pi = torch.log_softmax(qo / eta, dim=1)  # finite for finite Q, so 0·log π never gives NaN
    return (log_pi.exp() * (qt - eta * log_pi)).sum(dim=1)


def soft_target(
    q_next_online: Tensor | None,
    q_next_target: Tensor,
    rewards: Tensor,
    terminated: Tensor,
    gamma: float,
    eta: float,
    double: bool,
) -> Tensor:
    """``[B]`` float64 bootstrap targets ``y = r + γ·(1 − terminated)·V(s′)`` (:func:`soft_value`)."""
    v = soft_value(q_next_online, q_next_target, eta, double)
    r = torch.as_tensor(rewards, device=v.device).double().reshape(-1)
    d = torch.as_tensor(terminated, device=v.device).bool().reshape(-1)
    if r.numel() != v.numel() or d.numel() != v.numel():
        raise ValueError(
            f"rewards ({r.numel()}) and terminated ({d.numel()}) need one entry per map ({v.numel()})"
        )
    # where(), not multiplication: a terminated sample's s′ value never enters, even if it were inf/NaN.
    return r + torch.where(d, torch.zeros_like(v), float(gamma) * v)


def boltzmann_entropy(q: Tensor, eta: float) -> Tensor:
    """``[B]`` float64 entropy (nats) of ``softmax(q/η)`` over all non-batch dims; 0 for η = 0 (argmax)."""
    eta = _check_eta(eta)
    qf = _flat(q, "q")
    if eta == 0.0:
        return torch.zeros(qf.shape[0], dtype=torch.float64, device=qf.device)
    log_p = torch.log_softmax(qf / eta, dim=1)
    return -(log_p.exp() * log_p).sum(dim=1)


def sample_boltzmann(q: np.ndarray, eta: float, rng: np.random.Generator) -> tuple[int, float]:
    """Flat index of a sample from ``π ∝ exp(q/η)`` over all of ``q``, and ``π``'s entropy (nats).

    Float64 with the max subtracted, so any finite ``q/η`` is safe; η = 0 returns the (first) argmax."""
    eta = _check_eta(eta)
    flat = np.asarray(q, dtype=np.float64).ravel()
    if flat.size == 0 or not np.isfinite(flat).all():
        raise ValueError("q must be a non-empty array of finite values")
    if eta == 0.0:
        return int(np.argmax(flat)), 0.0
    z = (flat - flat.max()) / eta
    p = np.exp(z)
    cum = np.cumsum(p)
    total = cum[-1]  # ≥ 1: the max contributes exp(0)
    index = int(np.searchsorted(cum, rng.random() * total, side="right"))
    index = min(index, flat.size - 1)  # guard the last ulp
    log_p = z - math.log(total)
    entropy = float(-(p / total * log_p).sum())
    return index, entropy


def weighted_huber(q_pred: Tensor, targets: Tensor, weights: Tensor, delta: float, batch: int) -> Tensor:
    """``Σ_i w_i·Σ_k huber(q_pred[i, k] − y_i) / batch`` for ``q_pred [b, n]`` (n rotations per sample)."""
    per = F.huber_loss(q_pred, targets[:, None].expand_as(q_pred), reduction="none", delta=delta).sum(dim=1)
    return (weights * per).sum() / batch


def weighted_td_loss(
    q_pred: Tensor, targets: Tensor, weights: Tensor, kind: str, delta: float, batch: int
) -> Tensor:
    """``Σ_i w_i·Σ_k ℓ(q_pred[i, k] − y_i) / batch`` with ``ℓ(δ) = ½δ²`` (``"mse"``) or Huber(``delta``).

    ``½δ²`` is Huber's quadratic branch, so the two agree for ``|δ| ≤ delta``."""
    if kind == "huber":
        return weighted_huber(q_pred, targets, weights, delta, batch)
    if kind != "mse":
        raise ValueError(f"loss must be one of {LOSSES}, got {kind!r}")
    per = (0.5 * (q_pred - targets[:, None]) ** 2).sum(dim=1)
    return (weights * per).sum() / batch


def clamp_values(v: Tensor, extras: dict[str, Any] | None, live: np.ndarray) -> tuple[Tensor, int]:
    """``v`` (the live samples' ``V(s′)``) clamped into ``extras["value_low" / "value_high"]`` where given,
    and how many moved."""
    extras = extras or {}
    if "value_low" not in extras and "value_high" not in extras:
        return v, 0
    lo = torch.full_like(v, -math.inf)
    hi = torch.full_like(v, math.inf)
    if "value_low" in extras:
        lo = torch.as_tensor(np.asarray(extras["value_low"], dtype=np.float64)[live], device=v.device)
    if "value_high" in extras:
        hi = torch.as_tensor(np.asarray(extras["value_high"], dtype=np.float64)[live], device=v.device)
    clamped = torch.minimum(torch.maximum(v, lo), hi)
    return clamped, int((clamped != v).sum())
