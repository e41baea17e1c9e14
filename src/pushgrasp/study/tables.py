"""The paper's tables from the units ``pushgrasp study`` stored (:mod:`pushgrasp.study.store`): VPG against its own paper, the paper's
Tables 2, 3, 4 and 5 forms, the learned units' value probes, the verdict per claim, and the plots.

    pushgrasp study --tables-only [--store docs/results/sim3/study] [--tables-out docs/results/sim3]

Writes ``OUT/tables.md``, ``OUT/tables.json`` and ``OUT/plots/`` from every unit stored in ``--store``.
Across seeds: mean ± standard deviation (n − 1) with the per-seed range in brackets; a rule agent has one
evaluation. Every figure is computed here from the stored result JSONs and training logs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from pushgrasp.agents.registry import AGENTS, RULE
from pushgrasp.evaluation.plots import THRESHOLDS, iterations_to_reach
from pushgrasp.io import atomic_write_json, atomic_write_text
from pushgrasp.models.trunks import TRUNKS
from pushgrasp.sim.objects import SHAPE_CLASSES
from pushgrasp.study.claims import headline, targets, verdicts_by_test
from pushgrasp.study.plots import plot_bars, plot_curves
from pushgrasp.study.transfer_table import transfer_table
from pushgrasp.study.units import (
    WINDOW,
    Groups,
    Section,
    TrunkGroups,
    by_agent,
    by_trunk,
    cell,
    figure_over_seeds,
    group_over_seeds,
    load_units,
    per_trial_over_seeds,
    push_then_grasp_over_seeds,
    rolling_at,
    section_head,
    seeds_text,
    separable,
    spread,
)

VPG_PAPER = {
    # Zeng et al. 2018, simulation: Table I (random arrangements, 30 objects) and Table II (11 hard cases).
    "vpg-random-30": {"vpg_completion": 100.0, "vpg_grasp_success": 67.7, "vpg_action_efficiency": 60.9},
    "vpg-cases": {"vpg_completion": 82.7, "vpg_grasp_success": 77.2, "vpg_action_efficiency": 60.1},
}
PAPER_TABLE5 = {
    # Zhang & Mo 2024, Table 5 (iterations to 60/70/80/90 % grasp success); noAF = without the advantage.
    "dqn": (185, 525, None, None),
    "medqn-noadvantage": (269, 337, 402, None),
    "medqn-noattention": (213, 286, 592, None),
    "medqn": (287, 368, 435, 711),
}
PAPER_TABLE3 = {
    # Zhang & Mo 2024, Table 3 (ME-DQN): grasp success %, grasps per hour, seconds per grasp.
    "same": (93.1, 702, 7.9),
    "different": (92.4, 519, 10.8),
}
PAPER_TABLE2 = {
    # Zhang & Mo 2024, Table 2 (ME-DQN, single unknown objects, at most 3 attempts), by trunk (our name in
    # TRUNKS: the paper's label, its figures): grasp success %, grasps per hour and seconds per grasp, each for
    # cubes / cylinders / others. Our copy of the text interleaves the DenseNet-201 and -169 rows column by
    # column; 201 is the first of each pair. The first trunk is the paper's best.
    "densenet121": ("DenseNet-121", ((100.0, 100.0, 100.0), (972, 782, 750), (3.7, 4.6, 4.8))),
    "densenet169": ("DenseNet-169", ((89.2, 85.7, 80.3), (947, 734, 679), (3.8, 4.9, 5.3))),
    "densenet201": ("DenseNet-201", ((78.5, 75.1, 68.5), (800, 642, 590), (4.5, 5.6, 6.1))),
}
assert set(PAPER_TABLE2) <= set(TRUNKS), "PAPER_TABLE2 is keyed by names of pushgrasp.models.trunks.TRUNKS"
PAPER_TABLE4_MEDQN = {"completion": 98.0, "grasp_success": 92.4}
"""The paper's ME-DQN row of Table 4; its baselines' rows are garbled in our copy of the text."""
TABLE4_EVALUATIONS = ("clutter", "vpg-cases", "arranged", "tight")
FIGURES = (("completion", "Completion"), ("grasp_success", "GS"), ("action_efficiency", "Action efficiency"))
VPG_FIGURES = (("vpg_completion", "Completion"), ("vpg_grasp_success", "GS"),
               ("vpg_action_efficiency", "Action efficiency"))  # fmt: skip
AFTER_PUSH = "Push-then-grasp (%, grasps right after a push)"


# ------------------------------------------------------------------------------------------ tables


def vpg_reproduction(groups: Groups) -> Section:
    lines = ["## VPG against its own paper (VPG's rules)", ""]
    data: dict[str, Any] = {}
    units = groups.get("vpg", [])
    if not units:
        return [*lines, "No `vpg` unit stored yet.", ""], data
    seeds = ", ".join(str(u["seed"]) for u in units)
    lines += [
        f"`vpg` trained {units[0].get('iterations')} iterations, seeds {seeds}; its final checkpoints, greedy. "
        "VPG's rules: complete = at least N objects grasped before VPG's no-change rule (> 10) ends the trial; "
        "GS and action efficiency averaged over complete trials.",
        "",
        "| Test | Figure | VPG's paper | Ours: mean ± sd (per-seed range) | Gap (points) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for evaluation, paper in VPG_PAPER.items():
        for key, label in VPG_FIGURES:
            stat = figure_over_seeds(units, evaluation, key)
            gap = None if stat["mean"] is None else stat["mean"] - paper[key]
            data[f"{evaluation}/{key}"] = {**stat, "paper": paper[key], "gap": gap}
            flag = "" if gap is None or abs(gap) <= 10 else " **>10**"
            gap_text = "–" if gap is None else f"{gap:+.1f}{flag}"
            lines.append(f"| {evaluation} | {label} | {paper[key]:.1f} | {cell(stat)} | {gap_text} |")
    lines += ["", "Training curve (rolling grasp success over the last 200 grasps, mean over seeds):", ""]
    marks = [
        m
        for m in (500, 1000, 1500, 2000, 2500, 3000, 4000)
        if all(u["log"] and len(u["log"]) >= m for u in units)
    ]
    lines += ["| Iteration | " + " | ".join(str(m) for m in marks) + " |", "| --- |" + " --- |" * len(marks)]
    curve = {m: spread([rolling_at(u["log"], m) for u in units]) for m in marks}
    lines.append("| vpg | " + " | ".join(cell(curve[m]) for m in marks) + " |")
    data["curve"] = {str(m): s for m, s in curve.items()}
    return [*lines, ""], data


def _evaluation_row(
    agent: str,
    units: Sequence[dict[str, Any]],
    evaluation: str,
    figures: Sequence[tuple[str, str]],
    per_trial: Sequence[str],
) -> tuple[dict[str, Any], str] | None:
    """The agent's figures on ``evaluation`` over the units that have it (``<key>_per_trial`` for the
    per-trial counts, then the push-then-grasp success) and its table cells from the agent on; ``None`` when
    no unit has the evaluation."""
    done = [u for u in units if evaluation in u["results"]]
    if not done:
        return None
    stats = {key: figure_over_seeds(done, evaluation, key) for key, _ in figures}
    stats |= {f"{key}_per_trial": per_trial_over_seeds(done, evaluation, key) for key in per_trial}
    after_push = push_then_grasp_over_seeds(done, evaluation)
    cells = " | ".join([*map(cell, stats.values()), f"{cell(after_push)} (n {after_push['grasps']})"])
    return {**stats, "push_then_grasp": after_push}, f"{agent} | {seeds_text(agent, len(done))} | {cells} |"


def vpg_tests(groups: Groups) -> Section:
    """Every agent on VPG's two simulated tests, under VPG's rules, beside VPG's paper."""
    lines = ["## Every agent on VPG's tests (VPG's rules)", "",
             "| Test | Agent | Seeds | " + " | ".join(label for _, label in VPG_FIGURES) + " | Pushed out / trial | "
             f"{AFTER_PUSH} |", "| --- | --- | --- |" + " --- |" * (len(VPG_FIGURES) + 2)]  # fmt: skip
    data: dict[str, Any] = {}
    for evaluation, paper in VPG_PAPER.items():
        lines.append(f"| {evaluation} | VPG's paper | – | " + " | ".join(f"{paper[k]:.1f}" for k, _ in VPG_FIGURES)
                     + " | – | – |")  # fmt: skip
        for agent, units in groups.items():
            row = _evaluation_row(agent, units, evaluation, VPG_FIGURES, ("pushed_out",))
            if row is not None:
                data[f"{evaluation}/{agent}"], cells = row
                lines.append(f"| {evaluation} | {cells}")
    return [*lines, ""], data


def table4(groups: Groups) -> Section:
    lines = ["## Table 4 form: the final checkpoints on the same scenes (our definitions)", ""]
    data: dict[str, Any] = {}
    titles = {
        "clutter": "20 trials of 10 unknown objects, ≤ 30 actions (the paper's protocol)",
        "vpg-cases": "VPG's 11 hard cases, ≤ 30 actions",
        "arranged": "20 generated arranged scenes of 10 blocks, never drawn in training, ≤ 30 actions",
        "tight": "20 tight packs of 10 blocks (grids wider than the stroke: a push or a corner pinch opens "
        "them), ≤ 30 actions",
    }
    for evaluation in TABLE4_EVALUATIONS:
        lines += [f"**{titles[evaluation]}**", "", "| Agent | Seeds | " + " | ".join(f"{t} (%)" for _, t in FIGURES)
                  + f" | Pushes / trial | Pushed out / trial | {AFTER_PUSH} |",
                  "| --- | --- |" + " --- |" * (len(FIGURES) + 3)]  # fmt: skip
        for agent, units in groups.items():
            row = _evaluation_row(agent, units, evaluation, FIGURES, ("pushes", "pushed_out"))
            if row is not None:
                data[f"{evaluation}/{agent}"], cells = row
                lines.append(f"| {cells}")
        if evaluation == "clutter":
            lines += ["", f"The paper's ME-DQN (V-REP, 4,000 iterations): completion {PAPER_TABLE4_MEDQN['completion']:.0f} %, "
                      f"GS {PAPER_TABLE4_MEDQN['grasp_success']:.1f} %."]  # fmt: skip
        lines.append("")
    return lines, data


def _single_rows(units: Sequence[dict[str, Any]], key: str, label: Callable[[int], str]) -> Section:
    """One Table 2 row per shape class of the units' ``single`` results (``label``: the row's first cells,
    given how many units have one), their figures under ``key/<class>``."""
    done = [u for u in units if "single" in u["results"]]
    lines, data, label_text = [], {}, label(len(done))
    for shape_class in SHAPE_CLASSES if done else ():
        keys = ("completion", "grasp_success", "grasps_per_hour", "seconds_per_object")
        row = group_over_seeds(done, "single", shape_class, keys)
        data[f"{key}/{shape_class}"] = row
        lines.append(
            f"| {label_text} | {shape_class} | {cell(row['completion'])} | {cell(row['grasp_success'])} "
            f"| {cell(row['grasps_per_hour'], 0)} | {cell(row['seconds_per_object'])} |"
        )
    return lines, data


def table2(groups: Groups, trunks: TrunkGroups) -> Section:
    lines = section_head(
        "Table 2 form: single unknown objects by class (`single` evaluation)",
        "One held-out object per trial, cube / cylinder / other in turn (48 trials, 16 a class), at most 3 "
        "grasp attempts. Cleared: the object grasped within them; GS: successful grasps / attempts; GE and GT "
        "in simulated robot time, as in Table 3. The study's units have the `fast` preset's stride-8 trunk; "
        "the trunk units below (`pushgrasp study --trunks`) are the same preset with another trunk (the `cpu` "
        "preset's network: DenseNet settings), trained on the budget in their row.",
        "Agent | Seeds | Class | Cleared (%) | GS (%) | GE (/h) | GT (s)",
    )
    data: dict[str, Any] = {}
    for agent, units in groups.items():
        rows, figures = _single_rows(units, agent, lambda n, agent=agent: f"{agent} | {seeds_text(agent, n)}")
        lines += rows
        data.update(figures)
    lines += ["", "**By trunk**", "", "| Agent | Trunk | Iterations | Seeds | Class | Cleared (%) | GS (%) | GE (/h) "
              "| GT (s) |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for (agent, trunk, iterations), units in trunks.items():
        label = partial("{} | {} | {:,} | {}".format, agent, trunk, iterations)
        rows, figures = _single_rows(units, f"{agent}/{trunk}/{iterations}", label)
        lines += rows
        data.update(figures)
    if not trunks:
        lines.append("| (none trained yet) | | | | | | | | |")
    lines += ["", "The paper's ME-DQN by trunk (V-REP, 4,000 iterations), cube / cylinder / other:", "",
              "| Trunk | GS (%) | GE (/h) | GT (s) |", "| --- | --- | --- | --- |"]  # fmt: skip
    for label, figures in PAPER_TABLE2.values():
        lines.append(f"| {label} | " + " | ".join(" / ".join(f"{v:g}" for v in f) for f in figures) + " |")
    return [*lines, ""], data


def table3(groups: Groups) -> Section:
    lines = section_head(
        "Table 3 form: same-structure and different-structure scenes (`structure` evaluation)",
        "10 blocks of one shape (`same`) or of mixed shapes (`different`), 10 trials each, ≤ 30 actions. GE: "
        "successful grasps per hour and GT: seconds per grasped object, in *simulated* robot time (the "
        "primitives' simulated durations) and, in brackets, wall time on this CPU (decisions + primitives + "
        "heightmaps).",
        "Agent | Seeds | Scenes | GS (%) | GE (/h) [wall] | GT (s) [wall] | Paper (ME-DQN): GS / GE / GT",
    )
    data: dict[str, Any] = {}
    for agent, units in groups.items():
        done = [u for u in units if "structure" in u["results"]]
        if not done:
            continue
        seeds = seeds_text(agent, len(done))
        for group, paper in PAPER_TABLE3.items():
            keys = ("grasp_success", "grasps_per_hour", "seconds_per_object", "wall_grasps_per_hour",
                    "wall_seconds_per_object")  # fmt: skip
            row = group_over_seeds(done, "structure", group, keys)
            data[f"{agent}/{group}"] = row
            lines.append(
                f"| {agent} | {seeds} | {group} | {cell(row['grasp_success'])} | {cell(row['grasps_per_hour'], 0)} "
                f"[{cell(row['wall_grasps_per_hour'], 0)}] | {cell(row['seconds_per_object'])} "
                f"[{cell(row['wall_seconds_per_object'])}] | {paper[0]} / {paper[1]} / {paper[2]} |"
            )
    return [*lines, ""], data


def table5(groups: Groups) -> Section:
    lines = section_head(
        "Table 5 form: iterations to reach a rolling grasp success (last 200 grasps, once 200 exist)",
        "Mean over the seeds that reach the level, how many of them do (k/n), and the per-seed values in brackets "
        "(– never); the paper's beside.",
        " | ".join(["Agent", *(f"{t:g} %" for t in THRESHOLDS), "Paper"]),
    )
    data: dict[str, Any] = {}
    for agent, units in groups.items():
        logs = [u["log"] for u in units if u["log"] is not None]
        if not logs:
            continue
        reached = [iterations_to_reach(log, THRESHOLDS, WINDOW) for log in logs]
        cells = []
        for level in THRESHOLDS:
            values = [r[level] for r in reached]
            known = [v for v in values if v is not None]
            mean = f"{np.mean(known):.0f}" if known else "–"
            per_seed = ", ".join("–" if v is None else str(v) for v in values)
            cells.append(f"{mean} {len(known)}/{len(values)} ({per_seed})")
            data[f"{agent}/{level:g}"] = values
        paper = PAPER_TABLE5.get(agent)
        paper_text = " / ".join("–" if v is None else str(v) for v in paper) if paper else ""
        lines.append(f"| {agent} | " + " | ".join(cells) + f" | {paper_text} |")
    return [*lines, ""], data


# ------------------------------------------------------------------------------------------ verdicts


def _trunk_claims(trunks: TrunkGroups) -> list[dict[str, Any]]:
    """Table 2's claim, the paper's best trunk above each of its others, for ME-DQN's trunk units of each
    budget: grasp success on single objects."""
    best, *others = PAPER_TABLE2
    budgets = sorted({b for (agent, _, b) in trunks if agent == "medqn"}) or [None]

    def values(trunk: str, budget: int | None) -> list[float]:
        units = trunks.get(("medqn", trunk, budget), []) if budget is not None else []
        return [u["results"]["single"]["grasp_success"] for u in units if "single" in u["results"]]

    rows = []
    for budget in budgets:
        for other in others:
            claim = f"ME-DQN's {PAPER_TABLE2[best][0]} above its {PAPER_TABLE2[other][0]} (single objects"
            claim += ")" if budget is None else f", {budget:,} iterations)"
            ours, theirs = values(best, budget), values(other, budget)
            rows.append({"claim": claim, "verdict": separable(ours, theirs), "medqn": ours, "other": theirs})
    return rows


def verdicts(
    groups: Groups,
    trunks: TrunkGroups | None = None,
) -> tuple[list[str], list[dict[str, Any]]]:
    lines = section_head(
        "The paper's claims, here",
        'A claim holds ("yes") when every seed of ME-DQN is above every seed of the other method (a rule agent: '
        'its one evaluation); "no" when every seed is below; otherwise, or with fewer than 3 seeds of a learned '
        'method, "not separable at n seeds". Figure: grasp success on the `clutter` evaluation (Table 4). A rule '
        "agent has one evaluation and no spread of its own: three seeds all above it can happen by chance, so such "
        'a "yes" is weaker than one between two learned methods. "Sooner": iterations to 90 % (Table 5), a seed '
        "that never reaches it counted as its run's length + 1 (every unit trains the same budget). The trunks "
        "(Table 2): grasp success on the `single` evaluation of the trunk units of one budget.",
        "Claim | Verdict | ME-DQN per seed | Other per seed",
    )
    rows = []

    def values(agent: str) -> list[float]:
        return [
            u["results"]["clutter"]["grasp_success"]
            for u in groups.get(agent, [])
            if "clutter" in u["results"]
        ]

    ours = values("medqn")
    for other in groups:
        if other == "medqn":
            continue
        theirs = values(other)
        verdict = separable(ours, theirs, b_rule=AGENTS[other].kind == RULE)
        rows.append({"claim": f"ME-DQN above {other}", "verdict": verdict, "medqn": ours, "other": theirs})
    for agent in PAPER_TABLE5:
        if agent == "medqn" or agent not in groups or "medqn" not in groups:
            continue

        # sooner = fewer iterations: compare the negated counts; never reaching counts as the run's length + 1
        def to90(name: str) -> list[float]:
            out = []
            for u in groups[name]:
                if u["log"] is not None:
                    hit = iterations_to_reach(u["log"], (90.0,), WINDOW)[90.0]
                    out.append(-(hit if hit is not None else len(u["log"]) + 1))
            return out

        ours_90, theirs_90 = to90("medqn"), to90(agent)
        never = [
            -(len(u["log"]) + 1) for name in ("medqn", agent) for u in groups[name] if u["log"] is not None
        ]
        if ours_90 + theirs_90 == never:
            verdict = "neither reaches 90 % in any seed"
        else:
            verdict = separable(ours_90, theirs_90)
        rows.append({"claim": f"ME-DQN reaches 90 % sooner than {agent}", "verdict": verdict,
                     "medqn": [-v for v in to90("medqn")], "other": [-v for v in to90(agent)]})  # fmt: skip
    rows += _trunk_claims(trunks or {})
    if not rows:
        lines.append("| – | not measured yet | | |")
    for row in rows:
        fmt = ", ".join(f"{v:.1f}" if isinstance(v, float) else str(v) for v in row["medqn"]) or "–"
        other = ", ".join(f"{v:.1f}" if isinstance(v, float) else str(v) for v in row["other"]) or "–"
        lines.append(f"| {row['claim']} | {row['verdict']} | {fmt} | {other} |")
    return [*lines, ""], rows


def values_check(groups: Groups) -> Section:
    """The stored value probes (``pushgrasp diagnose``) per learned agent: max Q − G over all probe steps and
    by objects on the table, and the steps whose max Q exceeded the bound, over seeds."""
    lines = section_head(
        "Are the values honest? (value probe of each final checkpoint)",
        "`pushgrasp diagnose` on each learned unit's final checkpoint: greedy episodes on the probe's fixed "
        "scenes; at every step the greedy max Q against the discounted return the episode then achieved (G), "
        "by objects on the table before the step, and how often max Q exceeded the largest return any policy "
        "could collect from there (the bound the reward and γ allow). Mean over seeds ± sd (per-seed range).",
        "Agent | Seeds | max Q − G | \\|max Q − G\\| | Steps above the bound | max Q − G by objects on the table",
    )
    data: dict[str, Any] = {}
    for agent, units in groups.items():
        probes = [u["values"] for u in units if u.get("values") is not None]
        if not probes:
            continue
        error = spread([p["mean_error"] for p in probes])
        absolute = spread([p["mean_abs_error"] for p in probes])
        above, steps = sum(p["above_bound"] for p in probes), sum(p["steps"] for p in probes)
        sizes = sorted({row["objects"] for p in probes for row in p["rows"]})
        by_size = {
            n: spread([next((r["mean_error"] for r in p["rows"] if r["objects"] == n), None) for p in probes])
            for n in sizes
        }
        data[agent] = {"mean_error": error, "mean_abs_error": absolute, "above_bound": above, "steps": steps,
                       "by_objects": {str(n): stat for n, stat in by_size.items()}}  # fmt: skip
        sized = ", ".join(f"{n}: {by_size[n]['mean']:+.2f}" for n in sizes if by_size[n]["mean"] is not None)
        lines.append(f"| {agent} | {len(probes)} | {cell(error, 2)} | {cell(absolute, 2)} | {above} / {steps} "
                     f"| {sized} |")  # fmt: skip
    if not data:
        lines.append("| – | – | no value probe stored yet | | | |")
    return [*lines, ""], data


def training_cost(groups: Groups, trunks: TrunkGroups) -> Section:
    """Each learned group's training time per iteration and per unit, from the stored logs."""
    lines = section_head(
        "Training cost (each unit's training log)",
        "The training loop's wall time per iteration (simulator, decision, learning and logging; checkpoints and "
        "evaluations not counted: the log's `seconds` column) and in all per unit, on the machine each unit ran "
        "on (its `unit.json`), with the other units of its session sharing the cores (one torch thread each). "
        "Mean over units ± sd (range).",
        "Agent | Trunk | Iterations | Units | s / iteration | Hours per unit",
    )
    rows = [(agent, "study", units) for agent, units in groups.items()]
    rows += [(agent, trunk, units) for (agent, trunk, _), units in trunks.items()]
    data: dict[str, Any] = {}
    for agent, trunk, units in rows:
        timed = [u for u in units if u.get("seconds") is not None]
        if not timed:
            continue
        per_iteration = spread([float(np.nanmean(u["seconds"])) for u in timed])
        hours = spread([float(np.nansum(u["seconds"])) / 3600 for u in timed])
        budget = ", ".join(f"{n:,}" for n in sorted({u["iterations"] for u in timed}))
        data[f"{agent}/{trunk}/{budget}"] = {"seconds_per_iteration": per_iteration, "hours": hours}
        lines.append(f"| {agent} | {trunk} | {budget} | {len(timed)} | {cell(per_iteration, 2)} "
                     f"| {cell(hours, 2)} |")  # fmt: skip
    return [*lines, ""], data


# ------------------------------------------------------------------------------------------ all


def _simulators(units: Sequence[dict[str, Any]]) -> str:
    """Which simulator versions the units name (``pushgrasp.sim.workcell.SIMULATOR_VERSION``); units stored
    before the store recorded it are counted apart."""
    versions = sorted({u["simulator"] for u in units if u.get("simulator") is not None})
    unknown = sum(u.get("simulator") is None for u in units)
    parts = [f"simulator {', '.join(map(str, versions))}"] if versions else []
    plural = "s" if unknown != 1 else ""
    parts += [f"{unknown} unit{plural} stored before units named their simulator"] if unknown else []
    return "; ".join(parts) or "no simulator yet"


def write_tables(store: Path, out: Path) -> list[Path]:
    """``out/tables.md``, ``out/tables.json`` and the plots, from every unit in ``store``."""
    units = load_units(store)
    groups, trunks = by_agent(units), by_trunk(units)
    units_text = ", ".join([*(f"{a} × {len(us)}" for a, us in groups.items()),
                            *(f"{a} {t} {n:,} it. × {len(us)}" for (a, t, n), us in trunks.items())]) or "none"  # fmt: skip
    lines = [
        "# The paper's study: the paper's tables, side by side",
        "",
        f"Generated by `pushgrasp study --tables-only` from the units `pushgrasp study` stored in `{store}` "
        f"(units: {units_text}), played on {_simulators(units)}. Do not edit by hand.",
        "",
    ]
    document: dict[str, Any] = {
        "units": {a: [u["name"] for u in us] for a, us in groups.items()},
        "trunk_units": {"/".join(map(str, key)): [u["name"] for u in us] for key, us in trunks.items()},
    }
    for part, build in (("headline", headline), ("vpg_reproduction", vpg_reproduction), ("vpg_tests", vpg_tests), ("table4", table4),
                        ("table2", partial(table2, trunks=trunks)), ("table3", table3),
                        ("table5", table5), ("transfer", transfer_table), ("values", values_check),
                        ("verdicts", partial(verdicts, trunks=trunks)), ("verdicts_by_test", verdicts_by_test),
                        ("targets", targets), ("training_cost", partial(training_cost, trunks=trunks))):  # fmt: skip
        text, data = build(groups)
        lines += text
        document[part] = data
    written = []
    for path in (plot_curves(groups, out / "plots" / "learning-curves.png", WINDOW),
                 plot_bars(document["table4"], out / "plots" / "table4-clutter.png", FIGURES)):  # fmt: skip
        if path is not None:
            written.append(path)
            lines.append(f"![{path.stem}](plots/{path.name})")
    written.append(atomic_write_text(out / "tables.md", "\n".join(lines) + "\n"))
    written.append(atomic_write_json(out / "tables.json", document))
    return written
