"""The study's transfer table: each agent's final checkpoints on the same clutter tables in the nominal look
and in every look training never draws (the ``transfer-<look>`` evaluations of :mod:`pushgrasp.study.paper`),
as the grasp-success gap to each seed's own nominal tables and the tables cleared."""

from __future__ import annotations

from typing import Any

from pushgrasp.sim.appearance import HELD_OUT, NOMINAL
from pushgrasp.study.units import Groups, cell, section_head, seeds_text, spread

__all__ = ["TRANSFER_PREFIX", "transfer_table"]

TRANSFER_PREFIX = "transfer-"
"""Evaluation names ``transfer-<appearance>``: one look each, the same tables."""
OWN = f"{TRANSFER_PREFIX}{NOMINAL}"


def _cleared(units: list[dict[str, Any]], evaluation: str) -> tuple[int, int]:
    trials = [t for u in units for t in u["results"][evaluation]["trials"]]
    return sum(bool(t["cleared"]) for t in trials), len(trials)


def transfer_table(groups: Groups) -> tuple[list[str], dict[str, Any]]:
    """The table's Markdown lines and figures: per agent its own grasp success, then per held-out look the
    gap mean ± sd over seeds (range) and the tables cleared over all seeds."""
    units = [u for us in groups.values() for u in us if OWN in u["results"]]
    settings = units[0].get("evaluations", {}).get(OWN, {}) if units else {}
    lines = section_head(
        "Transfer: the same tables in looks training never draws",
        f"{settings.get('trials', '–')} clutter tables of 10 unknown objects (evaluation seed "
        f"{settings.get('seed', '–')}), each observation's depth through `{settings.get('depth_filter')}`. "
        "Own: grasp success (%) in the nominal look; per look: grasp success minus each seed's own (points), "
        "mean ± sd over seeds (range), and the tables cleared over all seeds.",
        " | ".join(["Agent", "Seeds", "Own GS (%)", *(f"`{look}`" for look in HELD_OUT)]),
    )
    data: dict[str, Any] = {}
    for agent, members in groups.items():
        done = [u for u in members if OWN in u["results"]]
        if not done:
            continue
        own = spread([u["results"][OWN]["grasp_success"] for u in done])
        row: dict[str, Any] = {"own": own, "own_cleared": _cleared(done, OWN)}
        cells = []
        for look in HELD_OUT:
            name = f"{TRANSFER_PREFIX}{look}"
            seen = [u for u in done if name in u["results"]]
            gap = spread(
                [u["results"][name]["grasp_success"] - u["results"][OWN]["grasp_success"] for u in seen]
            )
            cleared, tables = _cleared(seen, name)
            row[look] = {"gap": gap, "cleared": cleared, "tables": tables}
            cells.append(f"{cell(gap)} ({cleared}/{tables})" if seen else "–")
        data[agent] = row
        lines.append(
            f"| {agent} | {seeds_text(agent, len(done))} | {cell(own)} | " + " | ".join(cells) + " |"
        )
    if not data:
        lines.append("| (no transfer evaluation stored yet) |" + " |" * (len(HELD_OUT) + 2))
    return [*lines, ""], data
