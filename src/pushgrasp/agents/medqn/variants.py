"""The methods compared, as variants of one agent: :class:`MEDQNVariant`, :data:`MEDQN_VARIANTS` (the
paper's ablations, ``medqn-auto`` and the VPG baselines; ``docs/medqn.md`` tabulates them) and
:func:`medqn_config`, the agent config of a variant.

A variant's fields come in explicit groups, each field tagged with its group where it is declared:
``network`` overrides (:class:`~pushgrasp.models.QNetworkConfig` fields,
:attr:`MEDQNVariant.network_overrides`), ``agent`` overrides (:class:`MEDQNConfig` fields,
:attr:`MEDQNVariant.agent_overrides`) and ``loop`` fields for the training loop (``reward``,
``replay_mode``, ``train_on_current``; the agent never reads them)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import Field, dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any

from pushgrasp.agents.medqn.config import MEDQNConfig, check_primitives
from pushgrasp.agents.policy import GRASP, PUSH
from pushgrasp.checks import one_of
from pushgrasp.models.qnetwork import QNetworkConfig
from pushgrasp.replay import PRIORITY_MODES
from pushgrasp.sim.workcell import HEIGHTMAP_SOURCES

__all__ = ["MEDQN_VARIANTS", "MEDQNVariant", "medqn_config", "variant_fixed_fields"]


_NETWORK = {"group": "network"}
"""Field metadata: overrides the network's (``QNetworkConfig``) field of the same name."""
_NETWORK_OR_PRESET = {"group": "network", "preset_if_none": True}
"""Field metadata: as ``_NETWORK``, but ``None`` leaves the field to the preset."""
_AGENT = {"group": "agent"}
"""Field metadata: overrides the agent's (``MEDQNConfig``) field of the same name."""
_AGENT_OR_PRESET = {"group": "agent", "preset_if_none": True}
"""Field metadata: as ``_AGENT``, but ``None`` leaves the field to the preset: the ME-DQN family takes the
preset's learning rate and ε (tuned per preset: the ``fast`` CPU preset learns from scratch at 1e-3), VPG's
family fixes its own."""
_LOOP = {"group": "loop"}
"""Field metadata: read by the training loop (env reward, replay mode, training on the current step)."""
_LOOP_OR_PRESET = {"group": "loop", "preset_if_none": True}
"""Field metadata: as ``_LOOP``, but ``None`` leaves the field to the preset."""


def _fixes(variant: MEDQNVariant, f: Field[Any]) -> bool:
    """Whether ``variant`` fixes field ``f`` (any grouped field, unless a preset-chosen one is ``None``)."""
    if "group" not in f.metadata:
        return False
    return not (f.metadata.get("preset_if_none") and getattr(variant, f.name) is None)


@dataclass(frozen=True)
class MEDQNVariant:
    """A method: what it fixes on the network and the agent, and what it asks of the training loop.

    Every field except ``description`` is *fixed by the variant* (:func:`variant_fixed_fields`; the
    ``None`` of ``rotate``, ``lr``, ``epsilon_start``, ``epsilon_end``, ``epsilon_action`` and ``action_mask`` leaves that
    field to the preset): :func:`medqn_config` sets it (overrides given to ``medqn_config`` still win), and a config
    switching variants drops the old variant's values for these names
    (``training.presets.with_agent_variant`` pops every agent field the variant fixes from the kept agent
    fields). Each field belongs to one group, declared with it: ``network`` fields go to the network
    (:attr:`network_overrides`), ``agent`` fields to the agent (:attr:`agent_overrides`), and ``reward``,
    ``train_on_current`` and ``replay_mode`` (``loop``) are for the training loop (the agent never reads
    them)."""

    attention: bool = field(metadata=_NETWORK)
    dueling: bool = field(metadata=_NETWORK)
    eta: float = field(metadata=_AGENT)
    double: bool = field(default=True, metadata=_AGENT)
    auto_eta: bool = field(default=False, metadata=_AGENT)
    description: str = ""
    # -- network (QNetworkConfig fields)
    inputs: str = field(default="rgbd", metadata=_NETWORK)
    separate_trunks: bool = field(default=False, metadata=_NETWORK)
    dropout: float = field(default=0.2, metadata=_NETWORK)
    interpolation: str = field(default="bilinear", metadata=_NETWORK)
    rotate: str | None = field(default=None, metadata=_NETWORK_OR_PRESET)
    """What the network rotates (``QNetworkConfig.rotate``); ``None``: the preset's. VPG's family fixes
    ``"input"``, its own network; the ME-DQN family takes the preset's."""
    # -- agent (MEDQNConfig fields); the ME-DQN family keeps MEDQNConfig's defaults
    gamma: float = field(default=0.5, metadata=_AGENT)
    target_network: bool = field(default=True, metadata=_AGENT)
    optimizer: str = field(default="adam", metadata=_AGENT)
    momentum: float = field(default=0.9, metadata=_AGENT)
    lr: float | None = field(default=None, metadata=_AGENT_OR_PRESET)
    """``None``: not fixed by the variant — the preset's value (``MEDQNConfig``'s default otherwise)."""
    weight_decay: float = field(default=0.0, metadata=_AGENT)
    grad_clip: float | None = field(default=10.0, metadata=_AGENT)
    loss: str = field(default="mse", metadata=_AGENT)
    batch_size: int = field(default=2, metadata=_AGENT)
    epsilon_schedule: str = field(default="linear", metadata=_AGENT)
    epsilon_start: float | None = field(default=None, metadata=_AGENT_OR_PRESET)
    """``None``: not fixed by the variant — the preset's value (``MEDQNConfig``'s default otherwise)."""
    epsilon_end: float | None = field(default=None, metadata=_AGENT_OR_PRESET)
    """``None``: not fixed by the variant — the preset's value (``MEDQNConfig``'s default otherwise)."""
    epsilon_decay_factor: float | None = field(default=None, metadata=_AGENT)
    epsilon_action: str | None = field(default=None, metadata=_AGENT_OR_PRESET)
    """``None``: not fixed by the variant — the preset's value (``MEDQNConfig``'s default otherwise)."""
    action_mask: str | None = field(default=None, metadata=_AGENT_OR_PRESET)
    """``None``: not fixed by the variant — the preset's value (``MEDQNConfig``'s default otherwise)."""
    primitives: tuple[int, ...] = field(default=(PUSH, GRASP), metadata=_AGENT)
    importance_weights: bool = field(default=True, metadata=_AGENT)
    bootstrap_on_change: bool = field(default=False, metadata=_AGENT)
    # -- training loop (read by the trainer, never by the agent)
    reward: str = field(default="paper", metadata=_LOOP)
    """Env reward by name (``sim.rewards.REWARDS``): ``"paper"`` (Eq. 7 + 8) or ``"vpg"`` (grasp 1, push
    that changed the scene 0.5); the trainer's ``env.reward``."""
    train_on_current: bool = field(default=False, metadata=_LOOP)
    """VPG: every iteration, one ``train_step`` on the just-executed transition (``single_transition``)
    before the replayed batch(es); the trainer's ``training.train_on_current``."""
    replay_mode: str = field(default="proportional", metadata=_LOOP)
    """Prioritized replay mode (``PriorityConfig.mode``): ``"proportional"`` or ``"rank"``; the trainer's
    ``replay.mode``."""
    heightmap_source: str | None = field(default=None, metadata=_LOOP_OR_PRESET)
    """Where the heightmaps come from (``sim.workcell.HEIGHTMAP_SOURCES``: ``"rig"`` fuses two cameras);
    the trainer's ``env.heightmap_source``. ``None``: the preset's."""

    def __post_init__(self) -> None:
        one_of("replay_mode", self.replay_mode, PRIORITY_MODES)
        if not isinstance(self.reward, str) or not self.reward:
            raise ValueError(f"reward must be a reward function's name, got {self.reward!r}")
        if not isinstance(self.train_on_current, bool):
            raise ValueError(f"train_on_current must be a bool, got {self.train_on_current!r}")
        if self.heightmap_source is not None and self.heightmap_source not in HEIGHTMAP_SOURCES:
            raise ValueError(
                f"heightmap_source must be None or one of {HEIGHTMAP_SOURCES}, got {self.heightmap_source!r}"
            )
        object.__setattr__(self, "primitives", check_primitives(self.primitives))

    def _group(self, group: str) -> Mapping[str, Any]:
        return MappingProxyType(
            {
                f.name: getattr(self, f.name)
                for f in fields(self)
                if f.metadata.get("group") == group and _fixes(self, f)
            }
        )

    @property
    def network_overrides(self) -> Mapping[str, Any]:
        """The ``QNetworkConfig`` fields this variant sets, by name."""
        return self._group("network")

    @property
    def agent_overrides(self) -> Mapping[str, Any]:
        """The ``MEDQNConfig`` fields this variant fixes, by name (a ``None`` left to the preset is not)."""
        return self._group("agent")


_VPG = {
    "attention": False,
    "dueling": False,
    "eta": 0.0,
    "double": False,
    "separate_trunks": True,
    "dropout": 0.0,
    "interpolation": "nearest",
    "rotate": "input",  # VPG rotates the heightmaps through its trunks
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
    "action_mask": "none",  # VPG's argmax covers every pixel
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
    "dual-view": MEDQNVariant(
        **{**_VPG, "heightmap_source": "rig"},
        description="Peng et al. 2022's dual viewpoints: VPG's learning on heightmaps fused from two cameras",
    ),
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
"""Every method, by name: the paper's ablations (Table 5), ``medqn-auto``, and the VPG baselines;
``docs/medqn.md``'s variants table says what each fixes."""


def variant_fixed_fields(variant: MEDQNVariant) -> tuple[str, ...]:
    """Names of the fields ``variant`` fixes, every group (all but ``description`` and the ``None`` ones of
    the preset-chosen fields)."""
    return tuple(f.name for f in fields(MEDQNVariant) if _fixes(variant, f))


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
    net = replace(network or QNetworkConfig(), **v.network_overrides)
    kw: dict[str, Any] = dict(v.agent_overrides)
    kw.update(overrides)
    return MEDQNConfig(network=net, **kw)
