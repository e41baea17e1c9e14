"""The temperature tuner of ``auto_eta`` (:class:`TemperatureTuner`): a dual step on ``log η`` toward a target
entropy of the Boltzmann policy (``docs/medqn.md``, "Temperature")."""

from __future__ import annotations

import copy
import math
from typing import Any

import torch

from pushgrasp.checks import finite, positive

__all__ = ["TemperatureTuner"]


class TemperatureTuner:
    """Adam on ``log η`` for the loss ``log η·(H − H_target)``; η clamped to ``[eta_min, eta_max]``."""

    def __init__(self, eta: float, target_entropy: float, lr: float, eta_min: float, eta_max: float) -> None:
        if not 0 < eta_min <= eta <= eta_max:
            raise ValueError(f"need 0 < eta_min <= eta <= eta_max, got {eta_min}, {eta}, {eta_max}")
        finite("target_entropy", target_entropy, 0.0)
        positive("eta_lr", lr)
        self.target_entropy = float(target_entropy)
        self._bounds = (math.log(eta_min), math.log(eta_max))
        self.log_eta = torch.tensor(math.log(eta), dtype=torch.float64, requires_grad=True)
        self.optimizer = torch.optim.Adam([self.log_eta], lr=lr)

    @property
    def eta(self) -> float:
        return math.exp(float(self.log_eta.detach()))

    def update(self, entropy: float) -> float:
        """One dual step given the current policy's entropy; returns the new η."""
        if not math.isfinite(entropy):
            raise ValueError(f"entropy must be finite, got {entropy}")
        self.optimizer.zero_grad(set_to_none=True)
        loss = self.log_eta * (float(entropy) - self.target_entropy)
        loss.backward()
        self.optimizer.step()
        with torch.no_grad():
            self.log_eta.clamp_(*self._bounds)
        return self.eta

    def state_dict(self) -> dict[str, Any]:
        return {
            "log_eta": self.log_eta.detach().clone(),
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        with torch.no_grad():
            self.log_eta.copy_(state["log_eta"])
        self.optimizer.load_state_dict(state["optimizer"])
