"""The tables of a comparison: per evaluation Table 4's figures over seeds, Table 5's iterations to reach
each level, the markdown, the settings record and the plots (:mod:`pushgrasp.study.compare` runs the plan)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from pushgrasp.evaluation.metrics import push_then_grasp
from pushgrasp.evaluation.plots import (
    THRESHOLDS,
    iterations_to_reach,
    plot_all,
    read_training_log,
    table5_rule,
)
from pushgrasp.evaluation.report import VPG_NOTE, markdown_table, trial_stats
from pushgrasp.study.plan import ComparePlan, trials_text

__all__ = [
    "METRICS",
    "VPG_METRICS",
    "comparison_markdown",
    "comparison_plots",
    "comparison_settings",
    "summarize_comparison",
]


def _ratio(document: dict[str, Any]) -> float | None:
    """VPG's grasp-to-push ratio: grasps / actions over all trials."""
    grasps = sum(t["grasp_attempts"] for t in document["trials"])
    pushes = sum(t["pushes"] for t in document["trials"])
    return None if grasps + pushes == 0 else grasps / (grasps + pushes)


def _push_then_grasp(document: dict[str, Any]) -> float | None:
    """VPG's push-then-grasp success over the document's trials (``None`` without a grasp after a push)."""
    return push_then_grasp([trial_stats(t) for t in document["trials"]])[0]


def _spread(values: Sequence[float | None]) -> dict[str, Any]:
    """Mean and range over seeds of the values that exist."""
    have = [float(v) for v in values if v is not None]
    if not have:
        return {"mean": None, "min": None, "max": None, "values": list(values)}
    return {"mean": float(np.mean(have)), "min": min(have), "max": max(have), "values": list(values)}


METRICS = ("completion", "grasp_success", "action_efficiency")
VPG_METRICS = ("vpg_completion", "vpg_grasp_success", "vpg_action_efficiency")
"""The same three under VPG's rules (:mod:`pushgrasp.evaluation.metrics`)."""


def _truncated_log(run_dir: Path, iterations: int, label: str):
    """The run's training log cut at ``iterations`` (a reused longer run is read at the compared budget)."""

    log = read_training_log(run_dir, label)
    keep = log.iteration < iterations
    return replace(
        log,
        iteration=log.iteration[keep],
        primitive=log.primitive[keep],
        grasp_success=log.grasp_success[keep],
        reward=log.reward[keep],
        episode=None if log.episode is None else log.episode[keep],
    )


def _table4(docs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    table4 = {m: _spread([d[m] for d in docs]) for m in METRICS + VPG_METRICS}
    table4["grasp_to_push"] = _spread([_ratio(d) for d in docs])
    table4["push_then_grasp"] = _spread([_push_then_grasp(d) for d in docs])
    return table4


def summarize_comparison(
    plan: ComparePlan, documents: dict[str, dict[str, Any]], iterations: dict[str, int]
) -> dict[str, Any]:
    """Per agent: Table 4's figures over seeds under each evaluation and Table 5's iterations to reach each
    level per seed (``documents`` by :attr:`~pushgrasp.study.plan.EvalJob.key`; agents stored whole before
    this comparison, and so not in its plan, are left out)."""

    c = plan.config
    agents: dict[str, Any] = {}
    for name in c.agents:
        jobs = [job for job in plan.runs if job.agent == name]
        evals = [e for e in plan.evals if e.agent == name and e.key in documents]
        if not evals:
            continue
        per = {e: [job for job in evals if job.evaluation == e] for e in plan.evaluations}
        reach: dict[str, list[int | None]] = {f"{t:g}": [] for t in THRESHOLDS}
        for job in jobs:
            try:
                log = _truncated_log(job.run_dir, c.iterations, job.name)
                reached = iterations_to_reach(log, THRESHOLDS, c.window)
            except ValueError:  # no log: a run that never wrote a row (cannot happen after training)
                reached = dict.fromkeys(THRESHOLDS)
            for t in THRESHOLDS:
                reach[f"{t:g}"].append(reached[t])
        agents[name] = {
            "kind": "rule" if evals[0].run is None else "learned",
            "seeds": list(c.seeds),
            "runs": [str(job.run_dir) for job in jobs],
            "iterations": [iterations[job.name] for job in jobs if job.name in iterations],
            "results": {e: [str(j.result_path) for j in js] for e, js in per.items()},
            "trials": {e: [len(documents[j.key]["trials"]) for j in js] for e, js in per.items()},
            "table4": {e: _table4([documents[j.key] for j in js]) for e, js in per.items()},
            "table5": reach,
        }
    settings = {e: {"protocol": s.protocol, "eval_seed": s.seed} for e, s in plan.evaluations.items()}
    return {"evaluations": settings, "window": c.window, "agents": agents}


def _cell(stat: dict[str, Any], digits: int = 1) -> str:
    """``62.5 (60.0–65.0)``: mean over seeds (range); one value alone; ``–`` for none."""
    if stat["mean"] is None:
        return "–"
    text = f"{stat['mean']:.{digits}f}"
    if len([v for v in stat["values"] if v is not None]) > 1:
        text += f" ({stat['min']:.{digits}f}–{stat['max']:.{digits}f})"
    return text


def _reach_cell(values: list[int | None]) -> str:
    """Mean over seeds when every seed reached the level, with the per-seed values."""
    text = [("–" if v is None else str(v)) for v in values]
    if not values:  # no run: a rule agent evaluated only
        return "–"
    if len(values) == 1:
        return text[0]
    head = "–" if any(v is None for v in values) else f"{np.mean(values):.0f}"
    return f"{head} ({', '.join(text)})"


def _table4_lines(evaluation: str, summary: dict[str, Any]) -> list[str]:
    lines = [
        f"## Table 4 form ({evaluation}): mean over seeds (range over seeds)",
        "",
        "| Agent | Kind | Runs | Evaluations | Iterations | Completion (%) | Grasp success (%) "
        "| Action efficiency (%) | Grasp-to-push | Push-then-grasp (%) | VPG's rules: completion (%) "
        "| VPG's rules: GS (%) | VPG's rules: action efficiency (%) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, entry in summary["agents"].items():
        t4 = entry["table4"][evaluation]
        its = sorted(set(entry["iterations"]))
        cells = [
            name,
            entry["kind"],
            str(len(entry["seeds"])),
            str(len(entry["results"][evaluation])),
            ", ".join(str(i) for i in its) or "–",
            _cell(t4["completion"]),
            _cell(t4["grasp_success"]),
            _cell(t4["action_efficiency"]),
            _cell(t4["grasp_to_push"], 2),
            _cell(t4["push_then_grasp"]),
            *(_cell(t4[m]) for m in VPG_METRICS),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return [*lines, ""]


def comparison_markdown(
    plan: ComparePlan, summary: dict[str, Any], documents: dict[str, dict[str, Any]]
) -> str:
    c = plan.config
    seeds = ", ".join(str(s) for s in c.seeds)
    under = ", ".join(
        f"`{name}` (protocol `{s.protocol}`, {trials_text(plan.trials[name])}, evaluation seed {s.seed})"
        for name, s in plan.evaluations.items()
    )
    lines = [
        f"# Comparison: {', '.join(c.agents)}",
        "",
        f"Training: preset `{c.preset}`, {c.iterations} iterations, seeds {seeds}"
        + (f", trunks {', '.join(c.trunks)}" if c.trunks else "")
        + (f", overrides `{' '.join(c.overrides)}`" if c.overrides else "")
        + ".",
        f"Evaluation: {under}: the same scenes for every agent; learned agents act greedily from their run's "
        "newest checkpoint"
        + (
            f", skipping actions within {c.repeat_radius:g} m of those already tried on an unchanged scene"
            if c.repeat_radius > 0
            else " (plain argmax)"
        )
        + "; rule agents are evaluated once (they depend on no training seed).",
        "",
    ]
    if plan.stored:
        lines += [
            f"Stored whole before, not run again (see the store's tables): {', '.join(plan.stored)}.",
            "",
        ]
    for evaluation in plan.evaluations:
        lines += _table4_lines(evaluation, summary)
    lines += [
        VPG_NOTE,
        "",
        f"## Table 5 form: iterations to reach a {table5_rule(c.window)} (training logs cut at "
        f"{c.iterations} iterations); mean over seeds (per seed), – never",
        "",
        "| Agent | " + " | ".join(f"{t:g}%" for t in THRESHOLDS) + " |",
        "| --- | " + " | ".join("---" for _ in THRESHOLDS) + " |",
    ]
    for name, entry in summary["agents"].items():
        cells = [_reach_cell(entry["table5"][f"{t:g}"]) for t in THRESHOLDS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "## Per evaluation (95 % CI over trials)", "", markdown_table(list(documents.values()))]
    lines += [
        "",
        "Plots: `plots/` (grasp_success.png, reward.png, action_efficiency.png, table5.md, tables.md).",
    ]
    return "\n".join(lines)


def comparison_settings(plan: ComparePlan) -> dict[str, Any]:
    c = plan.config
    return {
        "agents": list(c.agents),
        "iterations": c.iterations,
        "seeds": list(c.seeds),
        "preset": c.preset,
        "overrides": list(c.overrides),
        "trunks": None if c.trunks is None else list(c.trunks),
        "evaluations": {name: asdict(s) for name, s in plan.evaluations.items()},
        "trials": plan.trials,
        "window": c.window,
    }


def comparison_plots(plan: ComparePlan, results: dict[str, Path], say: Callable[[str], None]) -> list[Path]:
    """Training curves of every run (overlaid) and the evaluations' bars, into ``OUT/plots``."""

    directory = plan.out / "plots"
    written: list[Path] = []
    runs = [job.run_dir for job in plan.runs]
    labels = [f"{job.agent} s{job.seed}" for job in plan.runs]
    try:
        written += plot_all(runs, [], directory, labels=labels, window=plan.config.window)
    except ValueError as error:  # e.g. no run grasped at all in a tiny budget: say so, keep the rest
        say(f"compare: no training curves plotted: {error}")
    written += plot_all([], list(results.values()), directory)
    return written
