"""The units a study stored (:mod:`pushgrasp.study.store`), loaded (results, training log and its cost, value
probe) and grouped, and their figures summarised over seeds: what :mod:`pushgrasp.study.tables` builds its
tables from."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pushgrasp.agents.registry import AGENTS, RULE
from pushgrasp.evaluation.metrics import push_then_grasp
from pushgrasp.evaluation.plots import TrainingLog, grasps_seen, read_training_log, rolling_grasp_success
from pushgrasp.evaluation.report import load_result, trial_stats
from pushgrasp.models.trunks import TRUNKS

WINDOW = 200
"""Rolling window in grasps (VPG's ``plot.py``)."""

Section = tuple[list[str], dict[str, Any]]
"""A table's Markdown lines and the figures behind them (``tables.json``)."""
Unit = dict[str, Any]
"""One stored unit as :func:`load_units` reads it."""
Groups = dict[str, list[Unit]]
"""The study's units by agent (:func:`by_agent`)."""
TrunkGroups = dict[tuple[str, str, int], list[Unit]]
"""Table 2's units by agent, trunk and budget (:func:`by_trunk`)."""


# ------------------------------------------------------------------------------------------ loading


def load_units(store: Path) -> list[Unit]:
    """Every stored unit: its ``unit.json``, results by evaluation, and training log, the log's seconds per
    iteration and value probe (learned units; the probe ``None`` where it was not stored)."""
    units = []
    for path in sorted(store.glob("*/unit.json")):
        if path.parent.name.startswith("."):  # a unit being stored (its temporary directory)
            continue
        about = json.loads(path.read_text())
        root = path.parent
        results = {p.stem: load_result(p) for p in sorted((root / "results").glob("*.json"))}
        log = (
            read_training_log(root / "log.csv.gz", label=root.name)
            if (root / "log.csv.gz").exists()
            else None
        )
        probe = json.loads((root / "values.json").read_text()) if (root / "values.json").exists() else None
        units.append({"name": root.name, "trunk": None, **about, "results": results, "log": log,
                      "seconds": log.seconds if log else None, "values": probe})  # fmt: skip
    return units


def by_agent(units: Sequence[Unit]) -> Groups:
    """The study's units (not Table 2's trunk units) grouped by agent, in registry order."""
    groups: Groups = {}
    for name in AGENTS:
        found = sorted(
            (u for u in units if u["agent"] == name and u["trunk"] is None), key=lambda u: u["seed"] or 0
        )
        if found:
            groups[name] = found
    return groups


def by_trunk(units: Sequence[Unit]) -> TrunkGroups:
    """Table 2's trunk units grouped by agent, trunk and training budget, in registry order (a unit whose agent
    or trunk the registries no longer have is left out, as :func:`by_agent` leaves out unknown agents)."""
    agents, trunks = list(AGENTS), list(TRUNKS)
    known = [u for u in units if u["trunk"] is not None and u["agent"] in agents and u["trunk"] in trunks]
    groups: TrunkGroups = {}
    for unit in sorted(
        known, key=lambda u: (agents.index(u["agent"]), trunks.index(u["trunk"]), u["seed"] or 0)
    ):
        groups.setdefault((unit["agent"], unit["trunk"], unit["iterations"]), []).append(unit)
    return groups


# ------------------------------------------------------------------------------------------ statistics


def spread(values: Sequence[float | None]) -> dict[str, Any]:
    """Mean, standard deviation (n − 1; ``None`` for one value), range and count of the known values."""
    known = [float(v) for v in values if v is not None]
    if not known:
        return {"mean": None, "sd": None, "min": None, "max": None, "n": 0, "values": list(values)}
    return {
        "mean": float(np.mean(known)),
        "sd": float(np.std(known, ddof=1)) if len(known) > 1 else None,
        "min": min(known),
        "max": max(known),
        "n": len(known),
        "values": list(values),
    }


def cell(stat: dict[str, Any], digits: int = 1) -> str:
    if stat["mean"] is None:
        return "–"
    text = f"{stat['mean']:.{digits}f}"
    if stat["sd"] is not None:
        text += f" ± {stat['sd']:.{digits}f} ({stat['min']:.{digits}f}–{stat['max']:.{digits}f})"
    missing = len(stat["values"]) - stat["n"]
    return text + (f" [{missing} none]" if missing else "")


def figure_over_seeds(units: Sequence[dict[str, Any]], evaluation: str, key: str) -> dict[str, Any]:
    return spread([u["results"][evaluation][key] for u in units if evaluation in u["results"]])


def per_trial_over_seeds(units: Sequence[dict[str, Any]], evaluation: str, key: str) -> dict[str, Any]:
    """The spread over seeds of each unit's mean per trial of the trials' count ``key`` (pushes, ...)."""
    return spread([
        float(np.mean([t[key] for t in u["results"][evaluation]["trials"]]))
        for u in units if evaluation in u["results"]
    ])  # fmt: skip


def push_then_grasp_over_seeds(units: Sequence[dict[str, Any]], evaluation: str) -> dict[str, Any]:
    """The spread over seeds of each unit's push-then-grasp success on ``evaluation`` (``None`` for a seed
    with no grasp right after a push), and ``grasps``: how many such grasps over all seeds."""
    rates, grasps = [], 0
    for unit in units:
        if evaluation in unit["results"]:
            rate, n = push_then_grasp([trial_stats(t) for t in unit["results"][evaluation]["trials"]])
            rates.append(rate)
            grasps += n
    return {**spread(rates), "grasps": grasps}


def group_over_seeds(
    units: Sequence[dict[str, Any]], evaluation: str, group: str, keys: Sequence[str]
) -> dict[str, dict[str, Any]]:
    """The spread over seeds of each figure ``keys`` of one group (a class, a structure) of an evaluation."""
    rows = [u["results"][evaluation]["by_group"].get(group, {}) for u in units]
    return {key: spread([(r.get(key) or {}).get("value") for r in rows]) for key in keys}


def seeds_text(agent: str, seeds: int) -> str:
    """The Seeds column: ``rule`` for a rule agent (one evaluation), else the number of seeds."""
    return "rule" if AGENTS[agent].kind == RULE else str(seeds)


def rolling_at(log: TrainingLog | None, iteration: int) -> float | None:
    """Rolling grasp success after ``iteration`` iterations (``None`` before the window is full)."""
    if log is None or len(log) < iteration:
        return None
    curve = rolling_grasp_success(log.primitive, log.grasp_success, WINDOW)
    full = grasps_seen(log.primitive, log.grasp_success) >= WINDOW
    return float(curve[iteration - 1]) if full[iteration - 1] else None


# ------------------------------------------------------------------------------------------ tables


def section_head(title: str, about: str, columns: str) -> list[str]:
    """A section's heading, what it shows and its table's header: ``columns`` (names between ``" | "``) and
    their rule, one ``---`` a column, so the two cannot disagree."""
    return [f"## {title}", "", about, "", f"| {columns} |", "|" + " --- |" * (columns.count(" | ") + 1)]


def separable(a: Sequence[float], b: Sequence[float], a_rule: bool = False, b_rule: bool = False) -> str:
    """ "yes" when every seed of ``a`` is above every seed of ``b``, "no" when every one is below, otherwise
    "not separable at n seeds" (n: the fewest seeds of a learned side); a learned side needs >= 3 seeds for a
    "yes" or "no". A rule side is one evaluation."""
    if not a or not b:
        return "not measured yet"
    learned = [len(x) for x, rule in ((a, a_rule), (b, b_rule)) if not rule]
    n = min(learned) if learned else 1
    if n >= 3 and min(a) > max(b):
        return "yes"
    if n >= 3 and max(a) < min(b):
        return "no"
    return f"not separable at {n} seed{'s' if n != 1 else ''}"
