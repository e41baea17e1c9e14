"""ME-DQN ranked against every other agent test by test and held to its targets, and the study's headline
table: the figures of :mod:`pushgrasp.study.tables` that a reader looks for first."""

from __future__ import annotations

from typing import Any

from pushgrasp.agents.registry import AGENTS, RULE
from pushgrasp.study.units import (
    Groups,
    Section,
    cell,
    per_trial_over_seeds,
    section_head,
    seeds_text,
    separable,
    spread,
)

__all__ = ["TARGETS", "TESTS", "headline", "targets", "verdicts_by_test"]

TESTS = (
    ("vpg-cases", "vpg_completion", "VPG's cases: completion"),
    ("vpg-cases", "vpg_grasp_success", "VPG's cases: GS"),
    ("tight", "completion", "Tight packs: completion"),
    ("clutter", "grasp_success", "Clutter-10: GS"),
    ("vpg-random-30", "vpg_completion", "30 blocks: completion"),
)
"""The tests of the headline and those ME-DQN is ranked on against every other agent: (evaluation, figure,
label); VPG's tests in VPG's rules, as its paper."""
TARGETS = (
    ("vpg-cases", "vpg_completion", 90.0, "VPG's hard cases: completion (VPG's paper 82.7)"),
    ("vpg-cases", "vpg_grasp_success", 80.0, "VPG's hard cases: GS (VPG's paper 77.2)"),
    ("clutter", "grasp_success", 92.0, "Clutter-10 GS (the paper's 92.4)"),
    ("vpg-random-30", "vpg_completion", 90.0, "VPG's 30 random blocks: completion (VPG's paper 100)"),
)
"""ME-DQN's targets on the mean over seeds: at least the papers' figures, rounded (VPG's tests in its rules)."""


def _values(groups: Groups, agent: str, evaluation: str, key: str) -> list[float]:
    return [u["results"][evaluation][key] for u in groups.get(agent, []) if evaluation in u["results"]]


def verdicts_by_test(groups: Groups) -> Section:
    """ME-DQN against each other agent on each of :data:`TESTS`, by the rule of
    :func:`~pushgrasp.study.units.separable`."""
    lines = section_head(
        "ME-DQN against each method, test by test",
        "The rule of the claims above on each test (VPG's tests in VPG's rules); the per-seed values are in "
        "`tables.json`.",
        " | ".join(["ME-DQN above", *(label for _, _, label in TESTS)]),
    )
    data: dict[str, Any] = {}
    for other in groups:
        if other == "medqn" or "medqn" not in groups:
            continue
        rule = AGENTS[other].kind == RULE
        row = {}
        for evaluation, key, label in TESTS:
            ours, theirs = _values(groups, "medqn", evaluation, key), _values(groups, other, evaluation, key)
            row[label] = {"verdict": separable(ours, theirs, b_rule=rule), "medqn": ours, "other": theirs}
        data[other] = row
        lines.append(f"| {other} | " + " | ".join(v["verdict"] for v in row.values()) + " |")
    return [*lines, ""], data


def targets(groups: Groups) -> Section:
    """ME-DQN's mean over seeds against :data:`TARGETS`."""
    lines = section_head(
        "ME-DQN against its targets (mean over seeds, final checkpoints)",
        "Met when the mean over ME-DQN's seeds reaches the target; the spread beside it.",
        "Target | At least | ME-DQN: mean ± sd (range) | Met",
    )
    data: dict[str, Any] = {}
    for evaluation, key, bar, label in TARGETS:
        stat = spread(_values(groups, "medqn", evaluation, key))
        met = None if stat["mean"] is None else stat["mean"] >= bar
        data[label] = {**stat, "target": bar, "met": met}
        lines.append(
            f"| {label} | {bar:.1f} | {cell(stat)} | {'–' if met is None else 'yes' if met else 'no'} |"
        )
    return [*lines, ""], data


def headline(groups: Groups) -> Section:
    """Every agent on the tests of :data:`TESTS`, then pushes per trial on VPG's cases: mean ± sd over seeds
    (range) of the final checkpoints."""
    columns = [label + " (%)" for _, _, label in TESTS]
    lines = section_head(
        "Headline: every agent on the tests that need pushes, and on clutter",
        "Mean ± sd over seeds (per-seed range) of each agent's final checkpoints; VPG's tests in VPG's rules. "
        "Pushes: per trial on VPG's cases.",
        " | ".join(["Agent", "Seeds", *columns, "Pushes / case"]),
    )
    data: dict[str, Any] = {}
    for agent, units in groups.items():
        stats = {label: spread(_values(groups, agent, e, key)) for e, key, label in TESTS}
        done = [u for u in units if "vpg-cases" in u["results"]]
        stats["pushes per case"] = per_trial_over_seeds(done, "vpg-cases", "pushes")
        data[agent] = stats
        lines.append(
            f"| {agent} | {seeds_text(agent, len(units))} | " + " | ".join(map(cell, stats.values())) + " |"
        )
    return [*lines, ""], data
