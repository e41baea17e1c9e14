"""The ME-DQN agent (Zhang & Mo 2024, §4.2): soft (maximum-entropy) double DQN on pixel-wise Q-maps — and,
as variants of the same agent, the baselines it is compared with (VPG, Zeng et al. 2018).

The agent owns the online and (optional) target :class:`~pushgrasp.models.QNetwork`, the temperature η
(fixed or tuned), the optimizer (Adam or SGD), the ε schedule and its own torch random stream; the training
loop owns the environment, the replay, sampling, priority updates and checkpoint files. The action space of
a state is every allowed primitive × rotation × pixel of its Q-map, ``|A| = P·R·H·W`` (``P`` =
``len(primitives)``, 2 unless grasping only).

**Variants** (:data:`MEDQN_VARIANTS`, built by :func:`medqn_config`; every :class:`MEDQNVariant` field is
fixed by the variant, everything else — trunk, rotations, zoom, precision, ε decay steps, … — comes from
the preset). ``t`` = the ``step`` passed to :meth:`MEDQNAgent.act`.

=================  =================  ==================  ================  =================  ===============
variant            network            ``V(s′)``, γ        optimizer         exploration        training loop
=================  =================  ==================  ================  =================  ===============
``medqn``          RGB-D, shared      soft double,        Adam 1e-4,        the preset's ε     ``paper``
                   trunks, CBAM,      η 0.1, target       β (0.95, 0.999),  (CPU presets:      reward,
                   dueling,           net, γ 0.5,         clip 10, MSE,     0.5 → 0.1 over     proportional
                   dropout 0.2        V(s′) bounded       batch 2           25 %, occupied     replay
                                                                            cells); else
                                                                            Boltzmann (η)
``medqn-auto``     as medqn           η tuned             as medqn          as medqn           as medqn
``medqn-noatt…``   no CBAM            as medqn            as medqn          as medqn           as medqn
``medqn-noadv…``   no dueling         as medqn            as medqn          as medqn           as medqn
``dqn``            no CBAM, no        hard double         as medqn          ε-greedy           as medqn
                   dueling            (η 0), γ 0.5                          (argmax)
                                      (η 0.1 for the
                                      ME-DQN rows)
``vpg``            RGB-D, 4 trunks    hard max (η 0) of   SGD 1e-4,         ε = max(0.5 ·      ``vpg``
                   (colour + depth    the online net      momentum 0.9,     0.9998^t, 0.1):    reward, rank
                   per primitive),    (eval), no target   wd 2e-5, no       random primitive,  replay, train
                   no CBAM / duel.,   net; γ 0.5; 0 if    clip, Huber δ 1,  its best pixel;    on current +
                   dropout 0,         the scene did not   no IS weights     else argmax        1 replayed
                   nearest rotation   change
``vpg-depth``      vpg, depth only    as vpg              as vpg            as vpg             as vpg
``grasp-only``     vpg's, shared      γ 0 (``y = r``),    as vpg            greedy grasp       as vpg (only
                   trunks             grasps only                           (ε 0), no pushes   grasps occur)
=================  =================  ==================  ================  =================  ===============

*Faithful to VPG's code* (``trainer.py``, ``main.py`` run with ``--push_rewards --experience_replay
--explore_rate_decay``, ``models.reinforcement_net``): one colour and one depth DenseNet per primitive
(``separate_trunks``; the trunk name stays the preset's — VPG: DenseNet-121 from ImageNet, loaded with
``QNetwork.load_imagenet_weights``), heads BN-ReLU-conv1×1-BN-ReLU-conv1×1 without dropout, nearest-neighbour
input rotation; ``y = r + γ·max Q(s′)`` over both maps of the *same* network, ``γ = 0.5``, and no future
value when nothing changed (``bootstrap_on_change``: no depth change and no grasp success); Huber loss on
the executed pixel, a grasp also at the opposite rotation with the gradients summed (VPG calls ``backward``
twice and halves only the printed loss); SGD lr 1e-4, momentum 0.9, weight decay 2e-5, no clipping, no
importance weights; with probability ``max(0.5·0.9998^t, 0.1)`` a random *primitive* at its best pixel and
rotation, otherwise the argmax over both maps; reward grasp 1 / push that changed the scene 0.5; each
iteration one update on the just-executed transition plus one on a replayed sample. ``grasp-only``
(``--grasp_only``): always the best grasp, never exploring, trained with ``γ = 0`` on grasp success.

*Differs from VPG's code*: VPG keeps the network in train mode throughout, so its action choices and
targets use (and update) BN batch statistics — here both run in eval mode (running statistics). VPG's
replay draws one past transition *of the same primitive with the opposite outcome*, ranked by surprise
``|predicted max − stored label|`` with a power law (exponent 2) over ranks, and trains it on its *stored*
label; here it is rank-based prioritized replay over all transitions (``replay_mode="rank"``, batch 1),
with a fresh target and ``|δ|`` at the executed pixel as priority. VPG never terminates (a cleared table is
reset, its last step still bootstraps); here ``terminated`` cuts the bootstrap. VPG's last head conv has no
bias, and its Q-maps are rotated back with nearest ``grid_sample`` then upsampled ×16 bilinearly — here one
bilinear lookup at the pixel centres. Heightmap size, zoom and canvas are the preset's (the paper preset:
224² zoomed ×2 on 640, as VPG).

**Training-loop attributes** (``MEDQN_VARIANTS[name]``, never read by the agent): ``reward`` → the env's
reward (``EnvConfig.reward``); ``replay_mode`` → ``PriorityConfig.mode``; ``train_on_current`` → after each
env step, one :meth:`MEDQNAgent.train_step` on :func:`single_transition` of that step (weight 1; update the
replay priority of the index ``add_step`` returned with its ``|δ|``), then the usual replayed batch(es) of
``batch_size``. Variants with ``bootstrap_on_change`` need ``("scene_changed", "bool")`` among the replay's
``StorageSpec.extra_fields`` (``add_step(..., scene_changed=info["scene_changed"])``).

**Bootstrap targets** (:func:`soft_target`). ``Q_on`` / ``Q_tg``: online / target network, both evaluated on
the full ``[2, R, H, W]`` map of ``s′`` (all rotations in one batch, eval mode, no gradients; only the
allowed ``primitives``' maps); ``d`` = ``terminated`` (``truncated`` never cuts bootstrapping; with
``bootstrap_on_change`` an unchanged scene cuts it too); ``y = r + γ·(1 − d)·V(s′)`` with

==========  ===========  =====================================================================  ==========
``eta``     ``double``   ``V(s′)``                                                              config
==========  ===========  =====================================================================  ==========
0           False        ``max_a Q_tg(s′, a)`` (DQN, Eq. 16/19)
0           True         ``Q_tg(s′, argmax_a Q_on(s′, a))`` (double DQN, Eq. 4)                  ``dqn``
η > 0       False        ``η·log Σ_a exp(Q_tg(s′, a)/η)`` (soft Bellman, Eq. 14–15)
η > 0       True         ``Σ_a π(a)·(Q_tg(s′, a) − η·log π(a))``, ``π = softmax(Q_on(s′, ·)/η)``  ``medqn``
==========  ===========  =====================================================================  ==========

The soft-double form is soft Q-learning's value ``E_π[Q] + η·H(π)`` with the online network's Boltzmann
policy and the target network's values; with ``Q_on = Q_tg`` it equals the single form exactly, and as
η → 0 both tend to their hard rows (``η = 0`` takes the hard branch exactly, no division). Note that the soft
value exceeds the hard one by up to ``η·log|A|`` (e.g. 0.13 for η = 0.01 at 112², 16 rotations).
With ``auto_eta``, η is the current value (before this step's temperature update). Without a target network
(``target_network=False``, VPG) ``Q_tg`` is the online network itself in eval mode, so ``double`` changes
nothing (the double rows equal the single ones when ``Q_on = Q_tg``) and there is nothing to sync or save.

**Loss** (Eqs. 17 and 20; ``loss``): for sample ``i`` with importance weight ``w_i``,
``ℓ_i = Σ_k ℓ(Q_on(s_i, p_i, k, row_i, col_i) − y_i)`` over ``k`` = the executed rotation and, for grasps
with ``grasp_opposite_rotation``, also ``(k + R/2) mod R`` (a parallel-jaw grasp is symmetric; VPG sums
both terms too), ``ℓ(δ) = ½δ²`` (``"mse"``, the paper's) or Huber (``"huber"``, VPG's, δ = 1 for its rewards
≤ 1). ``L = (1/B)·Σ_i w_i·ℓ_i``. Priorities: ``|δ_i| = |y_i − Q_on(s_i, a_i)|`` at the executed rotation
only, by default from a forward *after* the update (``priority_after_update``, as the paper; eval mode),
otherwise from the loss's own forward (before the update, dropout on).

**Bounded targets**: given ``extras["value_low" / "value_high"]`` per sample (the trainer's, from
``sim.rewards.return_bounds`` of the next state's objects left), ``V(s′)`` is clamped into them first.

**Batch norm** (``batchnorm``; only for ``network.norm = "batch"`` — the default GroupNorm has no batch
statistics, so acting, targets and training compute one function). The training forward runs only the
executed rotation(s) of ``s`` (a dueling advantage mean over that rotation's map, so a step never forwards
all 16), grouped by rotation set, so BN sees 1–2 canvases per group. ``BatchNorm2d``
averages over batch *and* pixels, so even one canvas gives ≥ 100 samples per channel and per layer; VPG trains
exactly so (batch 1, train mode). ``"batch"`` (default): online network in train mode for the loss (batch
statistics, running statistics updated, dropout on); decisions and targets use eval mode (running
statistics, no dropout). ``"frozen"``: BN layers stay in eval mode in the loss too (running statistics
neither used from the batch nor updated; dropout still on) — consistent train/eval numerics, sensible only
when the running statistics are already good (e.g. ImageNet DenseNet weights).

**Policy** (:meth:`MEDQNAgent.act`): with probability ε a uniformly random primitive, rotation and pixel
(``epsilon_action="uniform"``; ``"occupied"``: the pixel among cells higher than ``occupied_height``;
``"boltzmann"``: a Boltzmann sample; ``"primitive"``, VPG's: a uniformly random primitive at its map's
argmax); otherwise a sample from ``π ∝ exp(Q/η)`` over the whole map (argmax when η = 0);
``greedy=True`` takes the argmax. ε follows ``epsilon_schedule`` over ``epsilon_decay_steps``, or over
``epsilon_decay_fraction`` of the run when the trainer passes its length. Every branch only sees the allowed ``primitives``' maps.
Softmax sampling subtracts the max and runs in float64.

**Temperature** (``auto_eta``; our addition — the paper claims no tuning): ``log η`` follows Adam on
``log η·(H(π) − H_target)`` (SAC's dual), ``H(π)`` the mean entropy of the Boltzmann policy on the batch's
next states (the maps the target already computed: the online network's with ``double``, else the target
network's, a lagged proxy), ``H_target = target_entropy`` or ``target_entropy_fraction·log|A|``; η is
clamped to ``[eta_min, eta_max]``. Too random (H > H_target) lowers η, too greedy raises it.

**Determinism.** The agent seeds its networks' initialisation from ``seed`` and drives dropout from its own
torch random stream (saved in :meth:`MEDQNAgent.state_dict`), forking torch's global generator around
every use, so the trainer needs no global torch seeding for the agent and a resumed run is bit-exact on CPU
(same thread count; ``torch.use_deterministic_algorithms(True)`` for GPUs). Action sampling uses the
``np.random.Generator`` passed to ``act``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F

from pushgrasp.agents.exploration import ExponentialSchedule, LinearSchedule, make_schedule
from pushgrasp.agents.policy import GRASP, PUSH, Action
from pushgrasp.models.qnetwork import QNetwork, QNetworkConfig, select_q
from pushgrasp.replay.prioritized import ReplaySample
from pushgrasp.replay.storage import DEPTH_UNIT_M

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
    "weighted_huber",
    "weighted_td_loss",
]

_FORMAT = "pushgrasp.medqn/1"
_TARGET_UPDATES = ("hard", "polyak")
_EPSILON_SCHEDULES = ("linear", "exponential")
_EPSILON_ACTIONS = ("uniform", "occupied", "boltzmann", "primitive")
_LOSSES = ("mse", "huber")
_BATCHNORM = ("batch", "frozen")
_OPTIMIZERS = ("adam", "sgd")
_REPLAY_MODES = ("proportional", "rank")


# ------------------------------------------------------------------------------------------------- config


def _finite(name: str, value: Any, low: float | None = None, high: float | None = None) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if ok and low is not None:
        ok = value >= low
    if ok and high is not None:
        ok = value <= high
    if not ok:
        lo = "-inf" if low is None else low
        hi = "inf" if high is None else high
        raise ValueError(f"{name} must be a finite number in [{lo}, {hi}], got {value!r}")


def _positive(name: str, value: Any) -> None:
    _finite(name, value, 0.0)
    if value <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")


def _int_at_least(name: str, value: Any, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def _check_primitives(value: Any) -> tuple[int, ...]:
    """A non-empty, duplicate-free subset of (PUSH, GRASP), returned sorted as a tuple."""
    try:
        items = tuple(value)
    except TypeError:
        items = ()
    ok = (
        len(items) > 0
        and all(not isinstance(p, bool) and isinstance(p, int | np.integer) for p in items)
        and set(items) <= {PUSH, GRASP}
        and len(set(items)) == len(items)
    )
    if not ok:
        raise ValueError(
            f"primitives must be a non-empty subset of ({PUSH}, {GRASP}) (0 push, 1 grasp), got {value!r}"
        )
    return tuple(sorted(int(p) for p in items))


@dataclass(frozen=True)
class MEDQNConfig:
    """Hyper-parameters of :class:`MEDQNAgent` (the network's architecture lives in ``network``)."""

    network: QNetworkConfig = field(default_factory=QNetworkConfig)
    """Trunk, rotations, attention, dueling, precision, … of the online (and target) network."""
    gamma: float = 0.5
    """Discount γ. The paper does not give one; VPG's 0.5 (short-horizon push-then-grasp credit)."""
    eta: float = 0.1
    """Temperature η of the soft target and the Boltzmann policy; 0 gives the hard max and greedy policy
    (the ME-DQN family's value and why: ``_ETA``).
    With ``auto_eta``, the initial value (> 0)."""
    auto_eta: bool = False
    """Tune η toward ``target_entropy`` (SAC-style dual on log η)."""
    target_entropy: float | None = None
    """Target policy entropy in nats; ``None``: ``target_entropy_fraction·log|A|``."""
    target_entropy_fraction: float = 0.5
    """Fraction of the maximum entropy ``log|A|`` used when ``target_entropy`` is ``None`` (0.5 at 112²×16
    rotations: as random as a uniform choice among ≈630 actions)."""
    eta_lr: float = 3e-3
    """Adam learning rate of log η (≈ the change of log η per step)."""
    eta_min: float = 1e-4
    """Lower clamp of a tuned η."""
    eta_max: float = 10.0
    """Upper clamp of a tuned η."""
    double: bool = True
    """Online network chooses (π or argmax on s′), target network evaluates."""
    target_update: str = "hard"
    """``"hard"``: copy every ``target_sync_every`` gradient steps; ``"polyak"``: ``θ′ ← (1−τ)θ′ + τθ`` each step."""
    target_sync_every: int = 100
    """Gradient steps between hard target syncs."""
    polyak_tau: float = 0.005
    """τ of Polyak averaging (also applied to float buffers such as BN running statistics)."""
    lr: float = 1e-4
    """Adam learning rate (paper: 1e-4)."""
    lr_end: float | None = None
    """If set, the learning rate falls linearly from ``lr`` to ``lr_end`` over the run's gradient steps (the
    trainer passes the run's iterations as ``run_steps``) and stays there; ``None`` (or an agent built without
    ``run_steps``): constant ``lr``. A high rate learns fast early but keeps the late weights moving, so a
    run's final checkpoint is a draw from a wide spread."""
    adam_betas: tuple[float, float] = (0.95, 0.999)
    """Adam β; β1 = 0.95 reads the paper's "momentum coefficient 0.95"."""
    weight_decay: float = 0.0
    """Adam L2 weight decay (VPG's SGD used 2e-5)."""
    grad_clip: float | None = 10.0
    """Max global gradient norm; ``None``: no clipping (the norm is still reported)."""
    loss: str = "mse"
    """TD loss on the executed pixel: ``"mse"`` (the paper's Eqs. 17 and 20, ``½δ²``) or ``"huber"``
    (``huber_delta``). VPG's Huber with δ = 1 suits its rewards ≤ 1; against the paper's reward of 10 it is an
    L1 loss whose fixed point is a median, which squeezed grasps of success rate 0.55–0.95 into a band of
    Q narrower than the dropout noise."""
    huber_delta: float = 1.0
    """δ of the Huber loss (1: VPG's smooth-L1); unused by ``"mse"``."""
    priority_after_update: bool = True
    """Return ``|δ|`` for the replay's priorities from a forward *after* the gradient step (the paper;
    eval mode, no dropout) instead of the loss's own pre-update, dropout-on forward. Costs one forward of
    the batch's executed rotations."""
    batch_size: int = 2
    """Transitions per ``train_step`` the trainer should sample (the agent accepts any batch)."""
    epsilon_schedule: str = "linear"
    """``"linear"`` or ``"exponential"`` (see :mod:`pushgrasp.agents.exploration`)."""
    epsilon_start: float = 0.99
    """ε at step 0 (paper: 0.99)."""
    epsilon_end: float = 0.01
    """Final ε (paper: 0.01)."""
    epsilon_decay_steps: int = 2000
    """Steps (the ``step`` passed to ``act``) until ε reaches ``epsilon_end``; for exponential decay it fixes
    the factor unless ``epsilon_decay_factor`` is given."""
    epsilon_decay_factor: float | None = None
    """Per-step factor of exponential decay (overrides ``epsilon_decay_steps``); unused for linear."""
    epsilon_decay_fraction: float | None = None
    """If set, the ε ramp spans this fraction of the run (the trainer passes the run's iterations as
    ``run_steps``) and ``epsilon_decay_steps`` is ignored; an agent built without ``run_steps`` (e.g. for
    evaluation) falls back to ``epsilon_decay_steps``."""
    epsilon_action: str = "uniform"
    """What the ε branch does: ``"uniform"`` random primitive/rotation/pixel, ``"occupied"`` a random allowed
    primitive and rotation at a random pixel whose height exceeds ``occupied_height`` (uniform if none is),
    a ``"boltzmann"`` sample, or ``"primitive"`` (VPG): a uniformly random allowed primitive, then that
    primitive's best rotation and pixel (its map's argmax) — exploration of primitives, never of space."""
    occupied_height: float = 0.01
    """Height above the table (m) from which a heightmap cell counts as occupied (``"occupied"`` ε)."""
    grasp_opposite_rotation: bool = True
    """Also train a grasp at rotation ``(k + R/2) mod R`` with the same target (needs even R)."""
    batchnorm: str = "batch"
    """BN in the loss's forward: ``"batch"`` (train mode, as VPG) or ``"frozen"`` (eval mode); see the module."""
    target_network: bool = True
    """Keep a target network. ``False`` (VPG): no copy; targets come from the online network itself in eval
    mode, and ``double`` / ``target_update`` have no effect (online = target makes double = single)."""
    optimizer: str = "adam"
    """``"adam"`` (paper; ``adam_betas``) or ``"sgd"`` (VPG: momentum 0.9, weight decay 2e-5)."""
    momentum: float = 0.9
    """SGD momentum (unused by Adam, whose β1 is ``adam_betas[0]``)."""
    primitives: tuple[int, ...] = (0, 1)
    """Primitives the agent may use (0 push, 1 grasp). ``(1,)`` (grasping only): pushes are masked out of
    every action choice and out of the max / soft max over ``s′`` in the targets."""
    importance_weights: bool = True
    """Weight the loss by the replay's importance weights; ``False`` (VPG, which has none): all weights 1."""
    bootstrap_on_change: bool = False
    """VPG: ``V(s′) = 0`` when the action changed nothing (``y = r`` then). Needs the batch's
    ``extras["scene_changed"]`` (the env's ``info["scene_changed"]``: a grasp success or a depth change)."""

    def __post_init__(self) -> None:
        if not isinstance(self.network, QNetworkConfig):
            raise ValueError(f"network must be a QNetworkConfig, got {type(self.network).__name__}")
        _finite("gamma", self.gamma, 0.0, 1.0)
        _finite("eta", self.eta, 0.0)
        for name in ("auto_eta", "double", "grasp_opposite_rotation"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.target_entropy is not None:
            _finite("target_entropy", self.target_entropy, 0.0)
        _finite("target_entropy_fraction", self.target_entropy_fraction, 0.0, 1.0)
        _positive("eta_lr", self.eta_lr)
        _positive("eta_min", self.eta_min)
        _finite("eta_max", self.eta_max, self.eta_min)
        if self.auto_eta and not self.eta_min <= self.eta <= self.eta_max:
            raise ValueError(
                f"eta must lie in [eta_min, eta_max] = [{self.eta_min}, {self.eta_max}] with auto_eta, "
                f"got {self.eta}"
            )
        if self.target_update not in _TARGET_UPDATES:
            raise ValueError(f"target_update must be one of {_TARGET_UPDATES}, got {self.target_update!r}")
        _int_at_least("target_sync_every", self.target_sync_every, 1)
        _finite("polyak_tau", self.polyak_tau, 0.0, 1.0)
        if self.polyak_tau <= 0:
            raise ValueError(f"polyak_tau must lie in (0, 1], got {self.polyak_tau}")
        _positive("lr", self.lr)
        if self.lr_end is not None:
            _positive("lr_end", self.lr_end)
        betas = tuple(self.adam_betas)
        if len(betas) != 2:
            raise ValueError(f"adam_betas must be two numbers in [0, 1), got {self.adam_betas!r}")
        for b in betas:
            _finite("adam_betas", b, 0.0, 1.0)
            if b >= 1.0:
                raise ValueError(f"adam_betas must lie in [0, 1), got {self.adam_betas!r}")
        object.__setattr__(self, "adam_betas", (float(betas[0]), float(betas[1])))  # JSON gives a list
        _finite("weight_decay", self.weight_decay, 0.0)
        if self.grad_clip is not None:
            _positive("grad_clip", self.grad_clip)
        if self.loss not in _LOSSES:
            raise ValueError(f"loss must be one of {_LOSSES}, got {self.loss!r}")
        _positive("huber_delta", self.huber_delta)
        if not isinstance(self.priority_after_update, bool):
            raise ValueError(f"priority_after_update must be a bool, got {self.priority_after_update!r}")
        if self.epsilon_decay_fraction is not None:
            _finite("epsilon_decay_fraction", self.epsilon_decay_fraction, 0.0, 1.0)
        _finite("occupied_height", self.occupied_height, 0.0)
        _int_at_least("batch_size", self.batch_size, 1)
        if self.epsilon_schedule not in _EPSILON_SCHEDULES:
            raise ValueError(
                f"epsilon_schedule must be one of {_EPSILON_SCHEDULES}, got {self.epsilon_schedule!r}"
            )
        _finite("epsilon_start", self.epsilon_start, 0.0, 1.0)
        _finite("epsilon_end", self.epsilon_end, 0.0, 1.0)
        _int_at_least("epsilon_decay_steps", self.epsilon_decay_steps, 0)
        if self.epsilon_decay_factor is not None:
            _finite("epsilon_decay_factor", self.epsilon_decay_factor, 0.0, 1.0)
            if self.epsilon_decay_factor <= 0:
                raise ValueError(f"epsilon_decay_factor must lie in (0, 1], got {self.epsilon_decay_factor}")
        if self.epsilon_schedule == "exponential":
            if self.epsilon_end > self.epsilon_start:
                raise ValueError(
                    f"epsilon_end ({self.epsilon_end}) must not exceed epsilon_start ({self.epsilon_start}) "
                    "for exponential decay"
                )
            if self.epsilon_decay_factor is None and (self.epsilon_end <= 0 or self.epsilon_decay_steps < 1):
                raise ValueError(
                    "exponential epsilon decay without epsilon_decay_factor needs epsilon_end > 0 and "
                    f"epsilon_decay_steps >= 1, got {self.epsilon_end}, {self.epsilon_decay_steps}"
                )
        if self.epsilon_action not in _EPSILON_ACTIONS:
            raise ValueError(f"epsilon_action must be one of {_EPSILON_ACTIONS}, got {self.epsilon_action!r}")
        if self.epsilon_action == "boltzmann" and self.eta == 0 and not self.auto_eta:
            raise ValueError("epsilon_action='boltzmann' needs eta > 0 (eta = 0 has no Boltzmann policy)")
        if self.grasp_opposite_rotation and self.network.rotations % 2:
            raise ValueError(
                f"grasp_opposite_rotation needs an even number of rotations, got network.rotations="
                f"{self.network.rotations}"
            )
        if self.batchnorm not in _BATCHNORM:
            raise ValueError(f"batchnorm must be one of {_BATCHNORM}, got {self.batchnorm!r}")
        for name in ("target_network", "importance_weights", "bootstrap_on_change"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.optimizer not in _OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {_OPTIMIZERS}, got {self.optimizer!r}")
        _finite("momentum", self.momentum, 0.0, 1.0)
        if self.momentum >= 1.0:
            raise ValueError(f"momentum must lie in [0, 1), got {self.momentum!r}")
        object.__setattr__(self, "primitives", _check_primitives(self.primitives))  # JSON gives a list

    @property
    def num_primitives(self) -> int:
        """How many primitives the agent may use."""
        return len(self.primitives)

    @property
    def uses_soft_target(self) -> bool:
        """Whether the bootstrap is soft (η > 0 or tuned)."""
        return self.auto_eta or self.eta > 0

    def epsilon(self, run_steps: int | None = None) -> LinearSchedule | ExponentialSchedule:
        """The ε schedule these fields describe (``run_steps``: the run's length, for
        ``epsilon_decay_fraction``)."""
        steps = self.epsilon_decay_steps
        if self.epsilon_decay_fraction is not None and run_steps is not None:
            steps = round(self.epsilon_decay_fraction * run_steps)
            if self.epsilon_schedule == "exponential":  # its factor needs at least one step
                steps = max(1, steps)
        return make_schedule(  # type: ignore[return-value]
            self.epsilon_schedule,
            self.epsilon_start,
            self.epsilon_end,
            steps,
            self.epsilon_decay_factor,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain, JSON-able form (``from_dict`` inverts it)."""
        d = asdict(self)
        d["adam_betas"] = list(self.adam_betas)
        d["primitives"] = list(self.primitives)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MEDQNConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown MEDQNConfig fields {unknown}; expected some of {sorted(known)}")
        d = dict(d)
        if isinstance(d.get("network"), dict):
            net = dict(d["network"])
            net.setdefault("norm", "batch")  # written before the field existed: those networks had BatchNorm
            # JSON turns tuples (e.g. the fast trunk's widths) into lists; the trunks are declared with tuples.
            net["trunk_kwargs"] = {
                k: tuple(v) if isinstance(v, list) else v for k, v in net.get("trunk_kwargs", {}).items()
            }
            d["network"] = QNetworkConfig(**net)
        if "adam_betas" in d:
            d["adam_betas"] = tuple(d["adam_betas"])
        if "primitives" in d:
            d["primitives"] = tuple(d["primitives"])
        return cls(**d)


# ------------------------------------------------------------------------------------------------ variants


@dataclass(frozen=True)
class MEDQNVariant:
    """A method: what it fixes on the network and the agent, and what it asks of the training loop.

    Every field except ``description`` is *fixed by the variant*: :func:`medqn_config` sets it (overrides
    given to ``medqn_config`` still win), and a config switching variants drops the old variant's values
    for these names (``training.config.with_agent_variant`` pops every field the variant fixes, see
    :func:`variant_fixed_fields`, from the
    kept agent fields). Fields named like a :class:`~pushgrasp.models.QNetworkConfig` field go to the
    network, fields named like a :class:`MEDQNConfig` field go to the agent, and ``reward``,
    ``train_on_current`` and ``replay_mode`` are for the training loop (the agent never reads them)."""

    attention: bool
    dueling: bool
    eta: float
    double: bool = True
    auto_eta: bool = False
    description: str = ""
    # -- network (QNetworkConfig fields)
    inputs: str = "rgbd"
    separate_trunks: bool = False
    dropout: float = 0.2
    interpolation: str = "bilinear"
    # -- agent (MEDQNConfig fields); the ME-DQN family keeps MEDQNConfig's defaults
    gamma: float = 0.5
    target_network: bool = True
    optimizer: str = "adam"
    momentum: float = 0.9
    lr: float | None = None
    """``None``: not fixed by the variant — the preset's value (``MEDQNConfig``'s default otherwise)."""
    weight_decay: float = 0.0
    grad_clip: float | None = 10.0
    loss: str = "mse"
    batch_size: int = 2
    epsilon_schedule: str = "linear"
    epsilon_start: float | None = None
    """``None``: not fixed by the variant — the preset's value (``MEDQNConfig``'s default otherwise)."""
    epsilon_end: float | None = None
    """``None``: not fixed by the variant — the preset's value (``MEDQNConfig``'s default otherwise)."""
    epsilon_decay_factor: float | None = None
    epsilon_action: str | None = None
    """``None``: not fixed by the variant — the preset's value (``MEDQNConfig``'s default otherwise)."""
    primitives: tuple[int, ...] = (PUSH, GRASP)
    importance_weights: bool = True
    bootstrap_on_change: bool = False
    # -- training loop (read by the trainer, never by the agent)
    reward: str = "paper"
    """Env reward by name (``sim.rewards.REWARDS``): ``"paper"`` (Eq. 7 + 8) or ``"vpg"`` (grasp 1, push
    that changed the scene 0.5)."""
    train_on_current: bool = False
    """VPG: every iteration, one ``train_step`` on the just-executed transition (:func:`single_transition`)
    before the replayed batch(es)."""
    replay_mode: str = "proportional"
    """Prioritized replay mode (``PriorityConfig.mode``): ``"proportional"`` or ``"rank"``."""

    def __post_init__(self) -> None:
        if self.replay_mode not in _REPLAY_MODES:
            raise ValueError(f"replay_mode must be one of {_REPLAY_MODES}, got {self.replay_mode!r}")
        if not isinstance(self.reward, str) or not self.reward:
            raise ValueError(f"reward must be a reward function's name, got {self.reward!r}")
        if not isinstance(self.train_on_current, bool):
            raise ValueError(f"train_on_current must be a bool, got {self.train_on_current!r}")
        object.__setattr__(self, "primitives", _check_primitives(self.primitives))


_VPG = {
    "attention": False,
    "dueling": False,
    "eta": 0.0,
    "double": False,
    "separate_trunks": True,
    "dropout": 0.0,
    "interpolation": "nearest",
    "gamma": 0.5,
    "target_network": False,
    "optimizer": "sgd",
    "momentum": 0.9,
    "lr": 1e-4,
    "weight_decay": 2e-5,
    "grad_clip": None,
    "loss": "huber",  # VPG's smooth-L1 (δ = 1) against its rewards ≤ 1
    "batch_size": 1,
    "epsilon_schedule": "exponential",
    "epsilon_start": 0.5,
    "epsilon_end": 0.1,
    "epsilon_decay_factor": 0.9998,
    "epsilon_action": "primitive",
    "importance_weights": False,
    "bootstrap_on_change": True,
    "reward": "vpg",
    "train_on_current": True,
    "replay_mode": "rank",
}
"""VPG's ``trainer.py`` / ``main.py`` settings (``--push_rewards --experience_replay --explore_rate_decay``)."""

_ETA = 0.1
"""η of the ME-DQN family (the paper gives none). On the scale of its reward of 10: the soft value exceeds the
max by ``η·log N`` for ``N`` actions near the best, ≈ 0.6 for a few hundred good grasp pixels and rotations,
so values stay within ≈ 1 of achievable returns while the Boltzmann policy spreads over the near-best
actions. η = 0.01 gave entropies of 0–0.5 nats and a soft value ≤ 0.0025 above the max: no effect at all."""

MEDQN_VARIANTS: dict[str, MEDQNVariant] = {
    "medqn": MEDQNVariant(True, True, _ETA, description="attention + dueling + soft double target"),
    "medqn-auto": MEDQNVariant(True, True, _ETA, auto_eta=True, description="medqn with η tuned (ours)"),
    "medqn-noattention": MEDQNVariant(False, True, _ETA, description="medqn without CBAM"),
    "medqn-noadvantage": MEDQNVariant(True, False, _ETA, description="medqn without dueling (Q = A)"),
    "dqn": MEDQNVariant(False, False, 0.0, description="double DQN, hard max (η = 0), ε-greedy only"),
    "vpg": MEDQNVariant(**_VPG, description="VPG (Zeng et al. 2018) as its code trains: colour + depth"),
    "vpg-depth": MEDQNVariant(**{**_VPG, "inputs": "depth"}, description="VPG on depth alone"),
    "grasp-only": MEDQNVariant(
        **{
            **_VPG,
            "separate_trunks": False,  # the push head is never used, so push trunks would be dead weight
            "gamma": 0.0,
            "epsilon_schedule": "linear",
            "epsilon_start": 0.0,  # VPG's --grasp_only never explores: the greedy grasp every time
            "epsilon_end": 0.0,
            "epsilon_decay_factor": None,
            "primitives": (GRASP,),
        },
        description="VPG's grasping-only baseline: greedy grasps, γ = 0, never pushes",
    ),
}
"""Every method, by name: the paper's ablations (Table 5), ``medqn-auto``, and the VPG baselines (issue 4);
the module docstring's variants table says what each fixes."""

_NETWORK_FIELDS = ("attention", "dueling", "inputs", "separate_trunks", "dropout", "interpolation")
_LOOP_FIELDS = ("description", "reward", "train_on_current", "replay_mode")


_PRESET_CHOSEN = ("lr", "epsilon_action", "epsilon_start", "epsilon_end")
"""Variant fields whose ``None`` means "left to the preset": the ME-DQN family takes the preset's
learning rate and ε (tuned per preset: the ``fast`` CPU preset learns from scratch at 1e-3), VPG's
family fixes its own."""


def variant_fixed_fields(variant: MEDQNVariant) -> tuple[str, ...]:
    """Names of the fields ``variant`` fixes (all but the ``None`` ones of :data:`_PRESET_CHOSEN`)."""
    return tuple(
        f.name
        for f in fields(MEDQNVariant)
        if f.name != "description" and not (f.name in _PRESET_CHOSEN and getattr(variant, f.name) is None)
    )


def _variant_agent_fields(variant: MEDQNVariant) -> tuple[str, ...]:
    agent = {f.name for f in fields(MEDQNConfig)}
    return tuple(name for name in variant_fixed_fields(variant) if name in agent)


def medqn_config(name: str, network: QNetworkConfig | None = None, **overrides: Any) -> MEDQNConfig:
    """The config of variant ``name``: ``network`` (default ``QNetworkConfig()``; its trunk, rotations,
    zoom, precision, … are kept) with the variant's network fields, the variant's agent fields, then
    ``overrides`` (any ``MEDQNConfig`` field but network; they win over the variant's)."""
    if name not in MEDQN_VARIANTS:
        raise ValueError(f"unknown ME-DQN variant {name!r}; expected one of {sorted(MEDQN_VARIANTS)}")
    allowed = {f.name for f in fields(MEDQNConfig)} - {"network"}
    unknown = sorted(set(overrides) - allowed)
    if unknown:
        raise ValueError(f"unknown MEDQNConfig override(s) {unknown}; expected some of {sorted(allowed)}")
    v = MEDQN_VARIANTS[name]
    net = replace(network or QNetworkConfig(), **{k: getattr(v, k) for k in _NETWORK_FIELDS})
    kw: dict[str, Any] = {k: getattr(v, k) for k in _variant_agent_fields(v)}
    kw.update(overrides)
    return MEDQNConfig(network=net, **kw)


# ----------------------------------------------------------------------------------------- pure functions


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
    the module docstring. ``q_online`` is only needed (and required) with ``double``."""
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
        raise ValueError(f"loss must be one of {_LOSSES}, got {kind!r}")
    per = (0.5 * (q_pred - targets[:, None]) ** 2).sum(dim=1)
    return (weights * per).sum() / batch


class TemperatureTuner:
    """Adam on ``log η`` for the loss ``log η·(H − H_target)``; η clamped to ``[eta_min, eta_max]``."""

    def __init__(self, eta: float, target_entropy: float, lr: float, eta_min: float, eta_max: float) -> None:
        if not 0 < eta_min <= eta <= eta_max:
            raise ValueError(f"need 0 < eta_min <= eta <= eta_max, got {eta_min}, {eta}, {eta_max}")
        _finite("target_entropy", target_entropy, 0.0)
        _positive("eta_lr", lr)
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


def _clamp_values(v: Tensor, extras: dict[str, Any] | None, live: np.ndarray) -> tuple[Tensor, int]:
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


# -------------------------------------------------------------------------------------------------- agent


def _color_uint8(color: np.ndarray) -> np.ndarray:
    """Replay colour (uint8 raw, or decoded float in [0, 1]) → uint8 for the network."""
    color = np.asarray(color)
    if color.dtype == np.uint8:
        return color
    if np.issubdtype(color.dtype, np.floating):
        return np.rint(np.clip(color, 0.0, 1.0) * 255.0).astype(np.uint8)
    raise ValueError(f"colour must be uint8 or float in [0, 1], got {color.dtype}")


def _depth_metres(depth: np.ndarray) -> np.ndarray:
    """Replay depth (raw uint16 0.1 mm units, float16 or float32 metres) → float32 metres."""
    depth = np.asarray(depth)
    if depth.dtype == np.uint16:
        return depth.astype(np.float32) * np.float32(DEPTH_UNIT_M)
    if np.issubdtype(depth.dtype, np.floating):
        return depth.astype(np.float32, copy=False)
    raise ValueError(f"depth must be uint16 (0.1 mm units) or float metres, got {depth.dtype}")


def single_transition(
    obs: dict[str, np.ndarray],
    action: Action | np.ndarray | Sequence[int],
    reward: float,
    next_obs: dict[str, np.ndarray],
    terminated: bool,
    truncated: bool = False,
    extras: dict[str, Any] | None = None,
    index: int = -1,
) -> ReplaySample:
    """One just-executed transition as a batch of one (``train_on_current``): env observations (``color``
    uint8 H×W×3, ``depth`` float32 metres), importance weight 1, ``indices = [index]`` (the replay index
    ``add_step`` returned, for ``update_priorities``; −1 if none). ``extras``: scalars by name, e.g.
    ``{"scene_changed": info["scene_changed"], "grasp_success": info["grasp_success"]}``."""
    a = np.asarray(action.as_array() if isinstance(action, Action) else action, dtype=np.int64).reshape(-1)
    if a.shape != (4,):
        raise ValueError(f"action must be (primitive, rotation, row, col), got {a.tolist()}")
    for name, o in (("obs", obs), ("next_obs", next_obs)):
        if "color" not in o or "depth" not in o:
            raise ValueError(f"{name} must have 'color' and 'depth', got keys {sorted(o)}")
    return ReplaySample(
        obs_color=np.asarray(obs["color"])[None],
        obs_depth=np.asarray(obs["depth"], dtype=np.float32)[None],
        actions=a[None],
        rewards=np.array([reward], dtype=np.float32),
        next_obs_color=np.asarray(next_obs["color"])[None],
        next_obs_depth=np.asarray(next_obs["depth"], dtype=np.float32)[None],
        terminated=np.array([bool(terminated)]),
        truncated=np.array([bool(truncated)]),
        indices=np.array([int(index)], dtype=np.int64),
        weights=np.ones(1, dtype=np.float32),
        extras={k: np.asarray([v]) for k, v in (extras or {}).items()},
    )


class MEDQNAgent:
    """ME-DQN: online + target Q-networks, soft double-DQN updates, Boltzmann + ε-greedy decisions."""

    name = "medqn"

    def __init__(
        self,
        config: MEDQNConfig,
        heightmap_shape: tuple[int, int],
        device: str | torch.device = "cpu",
        seed: int = 0,
        run_steps: int | None = None,
    ) -> None:
        if not isinstance(config, MEDQNConfig):
            raise ValueError(f"config must be a MEDQNConfig, got {type(config).__name__}")
        shape = tuple(heightmap_shape)
        if len(shape) != 2 or any(
            isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1 for v in shape
        ):
            raise ValueError(f"heightmap_shape must be two positive ints (H, W), got {heightmap_shape!r}")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        self.config = config
        self.heightmap_shape: tuple[int, int] = (int(shape[0]), int(shape[1]))
        self.device = torch.device(device)
        self.num_rotations = config.network.rotations
        self.primitives: tuple[int, ...] = config.primitives
        """Allowed primitives (indices into the Q-maps' primitive axis)."""
        self.num_actions = (
            len(self.primitives) * self.num_rotations * self.heightmap_shape[0] * self.heightmap_shape[1]
        )
        self._rng_devices = [self.device] if self.device.type == "cuda" else []

        with torch.random.fork_rng(devices=self._rng_devices):
            torch.manual_seed(int(seed))
            self.online = QNetwork.from_config(config.network, device=self.device)
            self._rng_state = self._get_rng()  # the rest of this stream drives dropout
        self.online.geometry(*self.heightmap_shape)  # raises now if the canvas cannot hold the heightmap
        self.target: QNetwork | None = None
        """The target network; ``None`` with ``target_network=False`` (targets from :attr:`online`)."""
        if config.target_network:
            self.target = copy.deepcopy(self.online).eval()
            self.target.requires_grad_(False)
        self.optimizer: torch.optim.Optimizer
        if config.optimizer == "sgd":
            self.optimizer = torch.optim.SGD(
                self.online.parameters(),
                lr=config.lr,
                momentum=config.momentum,
                weight_decay=config.weight_decay,
            )
        else:
            self.optimizer = torch.optim.Adam(
                self.online.parameters(),
                lr=config.lr,
                betas=config.adam_betas,
                weight_decay=config.weight_decay,
            )
        self.epsilon_schedule = config.epsilon(run_steps)
        self.run_steps = run_steps
        """The run's length in iterations (drives ``lr_end``); ``None`` outside a training run."""
        self.target_entropy = (
            config.target_entropy
            if config.target_entropy is not None
            else config.target_entropy_fraction * math.log(self.num_actions)
        )
        self.eta_tuner: TemperatureTuner | None = None
        if config.auto_eta:
            self.eta_tuner = TemperatureTuner(
                config.eta, self.target_entropy, config.eta_lr, config.eta_min, config.eta_max
            )
        self.num_updates = 0
        """Gradient steps taken (drives hard target syncs)."""
        self.last_q_maps: np.ndarray | None = None
        """``[2, R, H, W]`` Q-maps of the latest ``act`` (for pictures and logs)."""

    # -- small state -----------------------------------------------------------------------------------
    @property
    def eta(self) -> float:
        """Current temperature η."""
        return self.eta_tuner.eta if self.eta_tuner is not None else float(self.config.eta)

    def epsilon(self, step: int) -> float:
        """ε at environment step ``step``."""
        return self.epsilon_schedule.value(step)

    def learning_rate(self, updates: int | None = None) -> float:
        """The learning rate of gradient step ``updates`` (default: the next one, :attr:`num_updates`)."""
        cfg = self.config
        if cfg.lr_end is None or not self.run_steps:
            return float(cfg.lr)
        done = self.num_updates if updates is None else updates
        frac = min(1.0, done / self.run_steps)
        return float(cfg.lr + (cfg.lr_end - cfg.lr) * frac)

    def _get_rng(self) -> dict[str, Tensor | None]:
        cuda = torch.cuda.get_rng_state(self.device) if self.device.type == "cuda" else None
        return {"cpu": torch.get_rng_state(), "cuda": cuda}

    def _set_rng(self, state: dict[str, Any]) -> None:
        torch.set_rng_state(state["cpu"])
        if self.device.type == "cuda" and state.get("cuda") is not None:
            torch.cuda.set_rng_state(state["cuda"], self.device)

    @contextmanager
    def _own_rng(self) -> Iterator[None]:
        """Run with the agent's torch random stream, leaving the global one untouched."""
        with torch.random.fork_rng(devices=self._rng_devices):
            self._set_rng(self._rng_state)
            yield
            self._rng_state = self._get_rng()

    def _check_hw(self, what: str, shape: tuple[int, ...]) -> None:
        if tuple(shape) != self.heightmap_shape:
            raise ValueError(
                f"{what} heightmaps are {tuple(shape)}, the agent was built for {self.heightmap_shape}"
            )

    # -- acting ----------------------------------------------------------------------------------------
    def act(
        self, obs: dict[str, np.ndarray], rng: np.random.Generator, step: int, greedy: bool = False
    ) -> tuple[Action, dict[str, float]]:
        """Choose an action for ``obs`` (``color`` uint8 H×W×3, ``depth`` float32 H×W metres).

        Info: ``epsilon`` (0 when greedy), ``eta``, ``policy_entropy`` (of the Boltzmann part, nats),
        ``max_q``, ``push_max_q``, ``grasp_max_q``, ``action_q``, ``explored`` (1 if the ε branch acted),
        ``is_argmax`` (1 if the action is the map's argmax). Only ``primitives`` are ever chosen; ``max_q``,
        ``is_argmax`` and the entropy are over their maps (``push_max_q`` / ``grasp_max_q`` over each map)."""
        color = np.asarray(obs["color"])
        depth = np.asarray(obs["depth"], dtype=np.float32)
        if color.dtype != np.uint8 or color.ndim != 3 or color.shape[-1] != 3:
            raise ValueError(f"obs['color'] must be uint8 (H, W, 3), got {color.dtype} {color.shape}")
        self._check_hw("obs['color']", color.shape[:2])
        self._check_hw("obs['depth']", depth.shape)
        epsilon = 0.0 if greedy else self.epsilon(step)
        q = self.online.q_maps(color, depth)  # eval mode, no grad, all rotations in one batch
        self.last_q_maps = q
        if not np.isfinite(q).all():
            raise FloatingPointError("the online network's Q-maps are not finite; cannot choose an action")
        # Every choice below is made on the allowed primitives' maps only (all of q by default).
        qa = q if len(self.primitives) == q.shape[0] else q[list(self.primitives)]
        eta = self.eta
        argmax = int(np.argmax(qa))
        entropy = 0.0
        explored = False
        if greedy:
            index = argmax
        elif rng.random() < epsilon:
            explored = True
            if self.config.epsilon_action == "uniform":
                index = int(rng.integers(qa.size))
            elif self.config.epsilon_action == "occupied":  # anywhere on an object, either primitive
                index = self._occupied_index(depth, qa.shape, rng)
            elif self.config.epsilon_action == "primitive":  # VPG: random primitive, its best pixel
                j = int(rng.integers(qa.shape[0]))
                index = j * qa[0].size + int(np.argmax(qa[j]))
            else:
                index, entropy = sample_boltzmann(qa, eta, rng)
        else:
            index, entropy = sample_boltzmann(qa, eta, rng)  # argmax when η = 0
        if entropy == 0.0 and eta > 0:  # report the policy's entropy whichever branch acted
            entropy = float(boltzmann_entropy(torch.from_numpy(qa[None]), eta)[0])
        j, k, r, c = (int(v) for v in np.unravel_index(index, qa.shape))
        p = self.primitives[j]
        info = {
            "epsilon": float(epsilon),
            "eta": float(eta),
            "policy_entropy": entropy,
            "max_q": float(qa.flat[argmax]),
            "push_max_q": float(q[PUSH].max()),
            "grasp_max_q": float(q[GRASP].max()),
            "action_q": float(q[p, k, r, c]),
            "explored": float(explored),
            "is_argmax": float(index == argmax),
        }
        return Action(p, k, r, c), info

    def _occupied_index(self, depth: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator) -> int:
        """Flat index into ``shape`` (``[P, R, H, W]``) of a random primitive, rotation and occupied cell."""
        cells = np.flatnonzero(depth.ravel() > self.config.occupied_height)
        if cells.size == 0:  # an empty-looking heightmap: anywhere
            return int(rng.integers(int(np.prod(shape))))
        j = int(rng.integers(shape[0]))
        k = int(rng.integers(shape[1]))
        cell = int(cells[rng.integers(cells.size)])
        return (j * shape[1] + k) * shape[2] * shape[3] + cell

    # -- learning --------------------------------------------------------------------------------------
    def _train_mode(self) -> None:
        self.online.train()
        if self.config.batchnorm == "frozen":
            for m in self.online.modules():
                if isinstance(m, nn.modules.batchnorm._BatchNorm):
                    m.eval()

    def _rotation_sets(self, actions: np.ndarray) -> dict[tuple[int, ...], list[int]]:
        """Samples grouped by the rotations their loss needs (executed first, then the opposite grasp)."""
        r = self.num_rotations
        groups: dict[tuple[int, ...], list[int]] = {}
        for i, (p, k, _, _) in enumerate(actions):
            rots = (int(k),)
            if p == GRASP and self.config.grasp_opposite_rotation:
                rots = (int(k), (int(k) + r // 2) % r)
            groups.setdefault(rots, []).append(i)
        return groups

    def _online_eval(
        self, color: np.ndarray, depth: np.ndarray, rotations: list[int] | None = None
    ) -> Tensor:
        """The online network's maps (all rotations, or ``rotations``) in eval mode (call under
        ``inference_mode``)."""
        was_training = self.online.training
        self.online.eval()
        try:
            return self.online(color, depth, rotations)
        finally:
            self.online.train(was_training)

    def _bootstraps(self, batch: ReplaySample) -> np.ndarray:
        """``[B]`` bool: which samples' targets include ``γ·V(s′)`` (not terminated; with
        ``bootstrap_on_change``, also the scene changed)."""
        b = len(batch)
        live = ~np.asarray(batch.terminated, dtype=bool).reshape(b)
        if self.config.bootstrap_on_change:
            extras = batch.extras or {}
            if "scene_changed" not in extras:
                raise ValueError(
                    "bootstrap_on_change needs batch.extras['scene_changed']: declare ('scene_changed', "
                    "'bool') in the replay's StorageSpec.extra_fields and pass scene_changed=info"
                    "['scene_changed'] to add_step"
                )
            changed = np.asarray(extras["scene_changed"], dtype=bool).reshape(b)
            if "grasp_success" in extras:  # VPG: "not change_detected and not grasp_success"
                changed = changed | np.asarray(extras["grasp_success"], dtype=bool).reshape(b)
            live &= changed
        return live

    def compute_targets(self, batch: ReplaySample) -> tuple[Tensor, dict[str, float]]:
        """``[B]`` float32 targets ``y`` for ``batch`` (no gradients), ``next_entropy`` (mean Boltzmann
        entropy on the bootstrapped next states, NaN if none or η = 0) and ``clamped`` (how many ``V(s′)`` were
        outside their bounds). Samples that do not bootstrap (terminated, or unchanged with
        ``bootstrap_on_change``) skip the forward. The value of ``s′`` covers the allowed ``primitives``
        only; without a target network it is the online network's (eval mode). With ``extras["value_low"]``
        / ``extras["value_high"]`` (per sample: the least and most return the reward function and γ allow
        from ``s′``, e.g. by objects left; the trainer supplies them), ``V(s′)`` is clamped into them, so a
        bootstrapped target never exceeds what any policy could achieve. The clamp applies to the soft value
        as a whole, entropy bonus included: targets stay inside the reward's return range (the bonus is cut
        where values reach the bound, e.g. a last object's grasp) rather than above it by up to
        ``η·log|A|/(1−γ)``."""
        cfg = self.config
        b = len(batch)
        rewards = torch.as_tensor(np.asarray(batch.rewards, dtype=np.float32).reshape(b), device=self.device)
        live = np.flatnonzero(self._bootstraps(batch))
        eta = self.eta
        y = rewards.double().clone()
        entropy = float("nan")
        if live.size:
            color = _color_uint8(batch.next_obs_color)[live]
            depth = _depth_metres(batch.next_obs_depth)[live]
            self._check_hw("next_obs", depth.shape[1:])
            prims = None if len(self.primitives) == 2 else list(self.primitives)
            with torch.inference_mode():
                q_on = None
                if self.target is None:  # VPG: the online network bootstraps itself
                    q_tg = self._online_eval(color, depth)
                    double = False  # Q_on = Q_tg: the double form equals the single one
                else:
                    q_tg = self.target(color, depth)  # target is always in eval mode
                    double = cfg.double
                    if double:
                        q_on = self._online_eval(color, depth)
                if prims is not None:  # the max / soft max over s′ covers allowed primitives only
                    q_tg = q_tg[:, prims]
                    q_on = q_on[:, prims] if q_on is not None else None
                v = soft_value(q_on, q_tg, eta, double)
                if eta > 0:
                    entropy = float(boltzmann_entropy(q_on if q_on is not None else q_tg, eta).mean())
                v, clamped = _clamp_values(v, batch.extras, live)
            y[torch.as_tensor(live, device=self.device)] += cfg.gamma * v.clone()
        else:
            clamped = 0
        return y.float(), {"next_entropy": entropy, "eta": eta, "clamped": float(clamped)}

    def train_step(self, batch: ReplaySample) -> tuple[np.ndarray, dict[str, float]]:
        """One gradient step on ``batch`` (decoded or ``raw=True`` replay samples).

        Returns ``|δ|`` per sample (float64, for ``update_priorities``) and metrics ``loss``, ``mean_q``
        (executed Q before the step), ``target_q`` (mean y), ``td_abs``, ``eta`` (used for the targets),
        ``next_entropy``, ``grad_norm`` (before clipping), ``num_updates``. Raises ``FloatingPointError``,
        leaving the weights unchanged, if the loss or gradient is not finite."""
        cfg = self.config
        b = len(batch)
        if b < 1:
            raise ValueError("batch must hold at least one transition")
        actions = np.asarray(batch.actions, dtype=np.int64).reshape(b, 4)
        h, w = self.heightmap_shape
        limits = np.array([2, self.num_rotations, h, w])
        if (actions < 0).any() or (actions >= limits).any():
            bad = actions[((actions < 0) | (actions >= limits)).any(axis=1)][0]
            raise ValueError(
                f"action {bad.tolist()} out of range [0, {limits.tolist()}) (primitive, rotation, row, col)"
            )
        banned = ~np.isin(actions[:, 0], self.primitives)
        if banned.any():
            raise ValueError(
                f"action {actions[banned][0].tolist()} uses primitive {int(actions[banned][0, 0])}, which this "
                f"agent's primitives {self.primitives} exclude"
            )
        color = _color_uint8(batch.obs_color)
        depth = _depth_metres(batch.obs_depth)
        self._check_hw("obs", depth.shape[1:])
        groups = self._rotation_sets(actions)
        if cfg.importance_weights:
            weights = torch.as_tensor(
                np.asarray(batch.weights, dtype=np.float32).reshape(b), device=self.device
            )
        else:  # VPG has no importance-sampling correction
            weights = torch.ones(b, device=self.device)

        with self._own_rng():
            y, info = self.compute_targets(batch)
            self._train_mode()
            self.optimizer.zero_grad(set_to_none=True)
            q_exec = torch.empty(b, device=self.device)
            total = 0.0
            act_t = torch.as_tensor(actions, device=self.device)
            for rots, idx_list in groups.items():
                idx = torch.as_tensor(idx_list, device=self.device)
                q = self.online(color[idx_list], depth[idx_list], list(rots))  # [g, 2, n, H, W]
                a = act_t[idx]
                q_sel = torch.stack(
                    [select_q(q, a[:, 0], a[:, 2], a[:, 3], rotation=j) for j in range(len(rots))], dim=1
                )  # [g, n]
                loss = weighted_td_loss(q_sel, y[idx], weights[idx], cfg.loss, cfg.huber_delta, b)
                loss.backward()  # per group: frees that group's graph before the next forward
                total += float(loss.detach())
                q_exec[idx] = q_sel[:, 0].detach()
            params = [p for p in self.online.parameters() if p.grad is not None]
            max_norm = cfg.grad_clip if cfg.grad_clip is not None else float("inf")
            grad_norm = float(torch.nn.utils.clip_grad_norm_(params, max_norm))
            if not (math.isfinite(total) and math.isfinite(grad_norm)):
                self.optimizer.zero_grad(set_to_none=True)
                raise FloatingPointError(
                    f"non-finite loss {total} or gradient norm {grad_norm}; no step taken"
                )
            lr = self.learning_rate()
            for group in self.optimizer.param_groups:
                group["lr"] = lr
            self.optimizer.step()
        self.num_updates += 1
        self._update_target()
        next_entropy = info["next_entropy"]
        if self.eta_tuner is not None and math.isfinite(next_entropy):
            self.eta_tuner.update(next_entropy)
        td_abs = (y - q_exec).double().abs().cpu().numpy()
        priorities = td_abs
        if cfg.priority_after_update:
            q_after = self._executed_q(color, depth, actions, groups)
            if bool(torch.isfinite(q_after).all()):  # else keep the loss's own |δ| rather than fail the run
                priorities = (y - q_after).double().abs().cpu().numpy()
        metrics = {
            "loss": total,
            "mean_q": float(q_exec.mean()),
            "target_q": float(y.mean()),
            "td_abs": float(td_abs.mean()),
            "clamped": info["clamped"],
            "eta": info["eta"],
            "next_entropy": next_entropy,
            "grad_norm": grad_norm,
            "lr": lr,
            "num_updates": float(self.num_updates),
        }
        return priorities, metrics

    def _executed_q(
        self,
        color: np.ndarray,
        depth: np.ndarray,
        actions: np.ndarray,
        groups: dict[tuple[int, ...], list[int]],
    ) -> Tensor:
        """``[B]`` Q of the executed actions from the online network in eval mode (no dropout, no grad)."""
        q_exec = torch.empty(len(actions), device=self.device)
        act_t = torch.as_tensor(actions, device=self.device)
        with torch.inference_mode():
            by_rotation: dict[int, list[int]] = {}
            for rots, idx_list in groups.items():
                by_rotation.setdefault(rots[0], []).extend(idx_list)
            for k, idx_list in by_rotation.items():
                idx = torch.as_tensor(idx_list, device=self.device)
                q = self._online_eval(color[idx_list], depth[idx_list], [k])
                a = act_t[idx]
                q_exec[idx] = select_q(q, a[:, 0], a[:, 2], a[:, 3])
        return q_exec

    @torch.no_grad()
    def _update_target(self) -> None:
        cfg = self.config
        if self.target is None:
            return
        if cfg.target_update == "hard":
            if self.num_updates % cfg.target_sync_every == 0:
                self.sync_target()
            return
        tau = cfg.polyak_tau
        for pt, po in zip(self.target.parameters(), self.online.parameters(), strict=True):
            pt.lerp_(po, tau)
        for bt, bo in zip(self.target.buffers(), self.online.buffers(), strict=True):
            if bt.is_floating_point():
                bt.lerp_(bo, tau)
            else:
                bt.copy_(bo)  # e.g. BN's num_batches_tracked

    @torch.no_grad()
    def sync_target(self) -> None:
        """Copy the online network (parameters and buffers) into the target network (no-op without one)."""
        if self.target is not None:
            self.target.load_state_dict(self.online.state_dict())

    # -- checkpoints -----------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything a bit-exact resume needs, as copies (safe to keep while training goes on)."""
        state = {
            "format": _FORMAT,
            "config": self.config.to_dict(),
            "heightmap_shape": list(self.heightmap_shape),
            "online": self.online.state_dict(),
            "target": self.target.state_dict() if self.target is not None else None,
            "optimizer": self.optimizer.state_dict(),
            "eta_tuner": self.eta_tuner.state_dict() if self.eta_tuner is not None else None,
            "num_updates": self.num_updates,
            "rng": self._rng_state,
        }
        return copy.deepcopy(state)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` into an agent built with a compatible config and heightmap shape."""
        if state.get("format") != _FORMAT:
            raise ValueError(f"state has format {state.get('format')!r}, expected {_FORMAT!r}")
        if tuple(state["heightmap_shape"]) != self.heightmap_shape:
            raise ValueError(
                f"state is for heightmap_shape {tuple(state['heightmap_shape'])}, agent has {self.heightmap_shape}"
            )
        saved_auto = state["eta_tuner"] is not None
        if saved_auto != (self.eta_tuner is not None):
            raise ValueError(
                f"state has auto_eta={saved_auto}, this agent's config has auto_eta={not saved_auto}"
            )
        saved_target = state.get("target") is not None
        if saved_target != (self.target is not None):
            raise ValueError(
                f"state has target_network={saved_target}, this agent's config has "
                f"target_network={not saved_target}"
            )
        saved_optimizer = state.get("config", {}).get("optimizer", "adam")  # older states: Adam
        if saved_optimizer != self.config.optimizer:
            raise ValueError(
                f"state has optimizer={saved_optimizer!r}, this agent's config has {self.config.optimizer!r}"
            )
        self.online.load_state_dict(state["online"])
        if self.target is not None:
            self.target.load_state_dict(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.eta_tuner is not None:
            self.eta_tuner.load_state_dict(state["eta_tuner"])
        self.num_updates = int(state["num_updates"])
        self._rng_state = {k: (None if v is None else v.clone()) for k, v in state["rng"].items()}
