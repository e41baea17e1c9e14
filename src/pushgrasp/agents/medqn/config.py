"""The ME-DQN agent's hyper-parameters, :class:`MEDQNConfig`, and their checks (the design behind each:
``docs/medqn.md``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

from pushgrasp.agents.exploration import ExponentialSchedule, LinearSchedule, make_schedule
from pushgrasp.agents.medqn.targets import LOSSES
from pushgrasp.agents.policy import GRASP, PUSH
from pushgrasp.checks import finite, int_at_least, is_int, one_of, positive
from pushgrasp.models.qnetwork import QNetworkConfig
from pushgrasp.perception.action_masks import check_action_mask

__all__ = ["MEDQNConfig", "check_primitives"]

_TARGET_UPDATES = ("hard", "polyak")
_EPSILON_SCHEDULES = ("linear", "exponential")
_EPSILON_ACTIONS = ("uniform", "occupied", "beside", "boltzmann", "primitive")
_BATCHNORM = ("batch", "frozen")
_OPTIMIZERS = ("adam", "sgd")


def check_primitives(value: Any) -> tuple[int, ...]:
    """A non-empty, duplicate-free subset of (PUSH, GRASP), returned sorted as a tuple."""
    try:
        items = tuple(value)
    except TypeError:
        items = ()
    ok = (
        len(items) > 0
        and all(is_int(p) for p in items)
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
    run's final checkpoint is a draw from a wide spread. Like ``epsilon_decay_fraction`` the schedule follows
    the run's length, so resuming with more iterations stretches it from there on."""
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
    ``"beside"`` the same for a grasp and, for a push, a random free pixel within ``push_mask_radius`` of an
    occupied one (a push starting on an object runs over it: 15 % of such random pushes changed the scene,
    28 % of those starting beside one, ``benchmarks/physics/push_change.py``), a ``"boltzmann"`` sample, or
    ``"primitive"`` (VPG): a uniformly random allowed primitive, then that primitive's best rotation and pixel
    (its map's argmax) — exploration of primitives, never of space."""
    occupied_height: float = 0.01
    """Height above the table (m) from which a heightmap cell counts as occupied (``"occupied"`` ε and
    ``action_mask``)."""
    action_mask: str = "none"
    """Which pixels are actions (:mod:`pushgrasp.perception.action_masks`): ``"none"`` (VPG) every pixel;
    ``"occupied"`` grasps centred on occupied cells and pushes starting within ``push_mask_radius`` of one —
    in the greedy choice, the Boltzmann policy and ``V(s′)`` alike."""
    push_mask_radius: float = 0.05
    """With ``action_mask="occupied"``: how far (m) from the nearest occupied cell a push may start (half a
    VPG push's 10 cm stroke)."""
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
        finite("gamma", self.gamma, 0.0, 1.0)
        finite("eta", self.eta, 0.0)
        for name in ("auto_eta", "double", "grasp_opposite_rotation"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.target_entropy is not None:
            finite("target_entropy", self.target_entropy, 0.0)
        finite("target_entropy_fraction", self.target_entropy_fraction, 0.0, 1.0)
        positive("eta_lr", self.eta_lr)
        positive("eta_min", self.eta_min)
        finite("eta_max", self.eta_max, self.eta_min)
        if self.auto_eta and not self.eta_min <= self.eta <= self.eta_max:
            raise ValueError(
                f"eta must lie in [eta_min, eta_max] = [{self.eta_min}, {self.eta_max}] with auto_eta, "
                f"got {self.eta}"
            )
        one_of("target_update", self.target_update, _TARGET_UPDATES)
        int_at_least("target_sync_every", self.target_sync_every, 1)
        finite("polyak_tau", self.polyak_tau, 0.0, 1.0)
        if self.polyak_tau <= 0:
            raise ValueError(f"polyak_tau must lie in (0, 1], got {self.polyak_tau}")
        positive("lr", self.lr)
        if self.lr_end is not None:
            positive("lr_end", self.lr_end)
        betas = tuple(self.adam_betas)
        if len(betas) != 2:
            raise ValueError(f"adam_betas must be two numbers in [0, 1), got {self.adam_betas!r}")
        for b in betas:
            finite("adam_betas", b, 0.0, 1.0)
            if b >= 1.0:
                raise ValueError(f"adam_betas must lie in [0, 1), got {self.adam_betas!r}")
        object.__setattr__(self, "adam_betas", (float(betas[0]), float(betas[1])))  # JSON gives a list
        finite("weight_decay", self.weight_decay, 0.0)
        if self.grad_clip is not None:
            positive("grad_clip", self.grad_clip)
        one_of("loss", self.loss, LOSSES)
        positive("huber_delta", self.huber_delta)
        if not isinstance(self.priority_after_update, bool):
            raise ValueError(f"priority_after_update must be a bool, got {self.priority_after_update!r}")
        if self.epsilon_decay_fraction is not None:
            finite("epsilon_decay_fraction", self.epsilon_decay_fraction, 0.0, 1.0)
        finite("occupied_height", self.occupied_height, 0.0)
        check_action_mask(self.action_mask)
        finite("push_mask_radius", self.push_mask_radius, 0.0)
        int_at_least("batch_size", self.batch_size, 1)
        one_of("epsilon_schedule", self.epsilon_schedule, _EPSILON_SCHEDULES)
        finite("epsilon_start", self.epsilon_start, 0.0, 1.0)
        finite("epsilon_end", self.epsilon_end, 0.0, 1.0)
        int_at_least("epsilon_decay_steps", self.epsilon_decay_steps, 0)
        if self.epsilon_decay_factor is not None:
            finite("epsilon_decay_factor", self.epsilon_decay_factor, 0.0, 1.0)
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
        one_of("epsilon_action", self.epsilon_action, _EPSILON_ACTIONS)
        if self.epsilon_action == "boltzmann" and self.eta == 0 and not self.auto_eta:
            raise ValueError("epsilon_action='boltzmann' needs eta > 0 (eta = 0 has no Boltzmann policy)")
        if self.grasp_opposite_rotation and self.network.rotations % 2:
            raise ValueError(
                f"grasp_opposite_rotation needs an even number of rotations, got network.rotations="
                f"{self.network.rotations}"
            )
        one_of("batchnorm", self.batchnorm, _BATCHNORM)
        for name in ("target_network", "importance_weights", "bootstrap_on_change"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        one_of("optimizer", self.optimizer, _OPTIMIZERS)
        finite("momentum", self.momentum, 0.0, 1.0)
        if self.momentum >= 1.0:
            raise ValueError(f"momentum must lie in [0, 1), got {self.momentum!r}")
        object.__setattr__(self, "primitives", check_primitives(self.primitives))  # JSON gives a list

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
