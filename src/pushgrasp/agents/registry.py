"""Every method by name: the learned agents and the rule agents, one registry for train, evaluate and compare.

* ``learned`` — the variants of :data:`pushgrasp.agents.medqn.MEDQN_VARIANTS` (ME-DQN, its ablations, the VPG
  baselines): trained by :func:`pushgrasp.training.loop.train`, evaluated from a checkpoint.
* ``rule`` — the non-learning policies of :data:`pushgrasp.agents.POLICIES` (``heuristic``, ``random``):
  "trained" by :func:`pushgrasp.training.loop.train_rule_agent` (the same episodes and log columns,
  nothing learned) so their curves can be overlaid, and evaluated directly by name.

Importing this module imports torch (through ``MEDQN_VARIANTS``); command-line parsers therefore name no
agent choices and the handlers validate names with :func:`get_agent`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

from pushgrasp.agents import POLICIES, Policy, make_policy
from pushgrasp.agents.medqn import MEDQN_VARIANTS

__all__ = [
    "AGENTS",
    "LEARNED",
    "RULE",
    "AgentKind",
    "AgentSpec",
    "agent_kind",
    "describe_agents",
    "get_agent",
    "list_agents",
    "make_rule_policy",
    "parse_agent_list",
]

AgentKind = Literal["learned", "rule"]
LEARNED: AgentKind = "learned"
RULE: AgentKind = "rule"

_RULE_DESCRIPTIONS = {
    "heuristic": "VPG's rule-based baseline: grasp where a grasp fits, else push (no learning)",
    "random": "a random primitive and rotation at a random occupied cell (no learning)",
}


@dataclass(frozen=True)
class AgentSpec:
    """One registered agent."""

    name: str
    kind: AgentKind
    description: str

    @property
    def learns(self) -> bool:
        return self.kind == LEARNED


def _build() -> Mapping[str, AgentSpec]:
    specs = {name: AgentSpec(name, LEARNED, v.description) for name, v in MEDQN_VARIANTS.items()}
    for name in POLICIES:
        if name in specs:  # one name, one method: a clash would make --agent ambiguous
            raise RuntimeError(f"rule agent {name!r} has the name of a learned variant")
        specs[name] = AgentSpec(name, RULE, _RULE_DESCRIPTIONS.get(name, ""))
    return MappingProxyType(specs)


AGENTS: Mapping[str, AgentSpec] = _build()
"""Every agent by name: the learned variants first (``MEDQN_VARIANTS`` order), then the rule agents."""


def get_agent(name: str) -> AgentSpec:
    """The agent called ``name``; ``ValueError`` listing every name otherwise."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; expected one of {list(AGENTS)}")
    return AGENTS[name]


def agent_kind(name: str) -> AgentKind:
    """``"learned"`` or ``"rule"``."""
    return get_agent(name).kind


def list_agents(kind: AgentKind | None = None) -> list[str]:
    """Agent names in registry order, all or those of one kind."""
    if kind not in (None, LEARNED, RULE):
        raise ValueError(f"kind must be {LEARNED!r}, {RULE!r} or None, got {kind!r}")
    return [name for name, spec in AGENTS.items() if kind is None or spec.kind == kind]


def parse_agent_list(text: str) -> tuple[str, ...]:
    """``"medqn,vpg, heuristic"`` → ``("medqn", "vpg", "heuristic")``; every name checked, no repeats."""
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    if not names:
        raise ValueError(f"expected a comma-separated list of agents, got {text!r}")
    for name in names:
        get_agent(name)
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"agents listed more than once: {repeated}")
    return names


def make_rule_policy(name: str, resolution: float, num_rotations: int) -> Policy:
    """The rule agent ``name`` as a policy; ``ValueError`` for a learned or unknown name."""
    if get_agent(name).kind != RULE:
        raise ValueError(f"agent {name!r} learns; it has no rule policy (train it, then load its checkpoint)")
    return make_policy(name, resolution=resolution, num_rotations=num_rotations)


def describe_agents() -> str:
    """One line per agent: name, kind, description."""
    width = max(len(name) for name in AGENTS)
    return "\n".join(f"{s.name:<{width}}  {s.kind:<7}  {s.description}" for s in AGENTS.values())
