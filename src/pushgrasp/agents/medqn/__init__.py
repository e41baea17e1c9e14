"""The ME-DQN agent (Zhang & Mo 2024, §4.2): soft (maximum-entropy) double DQN on pixel-wise Q-maps — and,
as variants of the same agent, the baselines it is compared with (VPG, Zeng et al. 2018).

The agent owns the online and (optional) target :class:`~pushgrasp.models.QNetwork`, the temperature η
(fixed or tuned), the optimizer (Adam or SGD), the ε schedule and its own torch random stream; the training
loop owns the environment, the replay, sampling, priority updates and checkpoint files. The action space of
a state is every allowed primitive × rotation × pixel of its Q-map, ``|A| = P·R·H·W`` (``P`` =
``len(primitives)``, 2 unless grasping only).

Modules:

* :mod:`~pushgrasp.agents.medqn.config` — :class:`MEDQNConfig`, the hyper-parameters and their checks;
* :mod:`~pushgrasp.agents.medqn.variants` — :class:`MEDQNVariant`, :data:`MEDQN_VARIANTS` (medqn, its
  ablations, medqn-auto, dqn, and VPG's family with the dual-viewpoint one) and :func:`medqn_config`; a variant holds
  network, agent and training-loop overrides as explicit groups;
* :mod:`~pushgrasp.agents.medqn.targets` — the target maths: :func:`soft_value`, :func:`soft_target`,
  :func:`boltzmann_entropy`, :func:`sample_boltzmann`, :func:`weighted_td_loss` and the clamp of values
  into their bounds;
* :mod:`~pushgrasp.agents.medqn.batch` — replay batches as the agent reads them and
  :func:`single_transition` (the just-executed step as a batch of one);
* :mod:`~pushgrasp.agents.medqn.agent` — :class:`MEDQNAgent` (acting, learning, checkpoints) and
  :class:`TemperatureTuner` (``auto_eta``).

The design — what every variant fixes and how it is faithful to (or differs from) VPG's code, the
bootstrap targets, the loss and priorities, bounded targets, batch norm, the policy, the temperature and
determinism — is written up in ``docs/medqn.md``.
"""

from __future__ import annotations

from pushgrasp.agents.medqn.agent import MEDQNAgent
from pushgrasp.agents.medqn.batch import single_transition
from pushgrasp.agents.medqn.config import MEDQNConfig
from pushgrasp.agents.medqn.targets import (
    boltzmann_entropy,
    sample_boltzmann,
    soft_target,
    soft_value,
    weighted_huber,
    weighted_td_loss,
)
from pushgrasp.agents.medqn.temperature import TemperatureTuner
from pushgrasp.agents.medqn.variants import MEDQN_VARIANTS, MEDQNVariant, medqn_config, variant_fixed_fields

__all__ = [
    "MEDQN_VARIANTS",
    "MEDQNAgent",
    "MEDQNConfig",
    "MEDQNVariant",
    "TemperatureTuner",
    "boltzmann_entropy",
    "medqn_config",
    "sample_boltzmann",
    "single_transition",
    "soft_target",
    "soft_value",
    "variant_fixed_fields",
    "weighted_huber",
    "weighted_td_loss",
]
