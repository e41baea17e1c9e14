"""Evaluation results: the JSON document, its aggregates with 95 % confidence intervals, Markdown tables.

**The JSON** (:func:`build_result`, format :data:`RESULT_FORMAT` ``pushgrasp.result/3``) has exactly the keys
of :data:`RESULT_KEYS`: ``format``, ``protocol``, ``agent``, ``checkpoint`` (path or ``null``), ``seed``,
``trials``, the ten figures of :data:`FIGURE_KEYS` as plain numbers (percent, grasps per hour, seconds;
``null`` when undefined), then ``intervals`` and ``by_group``. Each trial has exactly the keys of
:data:`TRIAL_KEYS` (``outcomes``: one letter per action, what VPG's rules need;
:data:`pushgrasp.evaluation.metrics.OUTCOME_CODES`)::

    "grasp_success": 83.2, ...,
    "intervals": {"grasp_success": {"ci95": [74.0, 92.4], "n": 20}, ...},
    "by_group": {"cube": {"grasp_success": {"value": 90.0, "ci95": [...], "n": 5}, ...}, ...}

so ``jq .grasp_success`` gives the figure a table prints and ``jq .by_group.cube.grasp_success.value`` one
row's. ``intervals`` has every figure's ``ci95`` (``[lo, hi]``, or ``null`` when the trial count does not
allow one) and ``n`` (the number of trials averaged: all trials, except for the two VPG means, which average
the trials complete under VPG's rules). ``by_group`` has, per group, every figure as ``{"value", "ci95",
"n"}`` (a trial's group is its ``scene`` label up to the first ``/``, see
:mod:`pushgrasp.evaluation.protocols`; a group without trials is left out). ``grasps_per_hour`` and
``seconds_per_object`` measure simulated robot time (the sum of ``info["sim_seconds"]``);
``wall_grasps_per_hour`` and ``wall_seconds_per_object`` are the same figures in wall-clock time (decisions +
primitives + heightmaps, resets excluded).

**Older files** still load: :func:`validate_result` (and so :func:`load_result`) converts one in memory, so
every reader sees the one shape above. ``pushgrasp.result/2`` trials lack ``pushed_out`` (they were played
before objects pushed out of the workspace were taken away, so none was: 0); ``pushgrasp.result/1`` (no
``format`` key: each of the eight aggregates an object ``{"value", "ci95", "n", "by_group"}``, the two time
ones with their wall-clock figures under ``"wall"``) also has its figures moved (:func:`upgrade_result`).

**Formulas** (percentages 0–100; see :mod:`pushgrasp.evaluation.metrics`; the intervals'
maths: :mod:`pushgrasp.evaluation.intervals`). Ours, over all trials:

* ``completion``: trials that cleared the table by grasping (none pushed out) / trials; interval: Wilson
  score (n ≥ 1);
* ``grasp_success``: mean over trials of successful grasps / grasp attempts (a trial without a grasp
  counts 0); interval: Student t on the per-trial rates (n ≥ 2), clipped to [0, 100];
* ``action_efficiency``: mean over trials of min(objects − pushed out, actions) / actions; interval as above.

VPG's rules (its ``evaluate.py``; a trial is cut where VPG's ``main.py`` would have reset the scene after
more than 10 actions that changed nothing, and is *complete* when at least N = ``objects`` objects were
grasped in it):

* ``vpg_completion``: complete trials / trials; interval: Wilson score (n ≥ 1);
* ``vpg_grasp_success``: mean over complete trials of successful grasps / grasp attempts; ``null`` when no
  trial is complete; interval: Student t over the complete trials (n ≥ 2), clipped to [0, 100];
* ``vpg_action_efficiency``: mean over complete trials of N / actions; ``null`` and interval as above.

Time, over all trials:

* ``grasps_per_hour``: 3600 · Σ successful grasps / Σ seconds (the paper's GE; 3600 / GE = GT);
* ``seconds_per_object``: Σ seconds / Σ successful grasps (GT: time per object removed; ``null`` with no
  successful grasp). Intervals of both ratios: the delta method (ratio estimator) with a Student t
  quantile over trials (n ≥ 2), lower end clipped at 0.

A t interval of identical per-trial values has zero width: it says the trials agreed, not that the true
rate is known; read it with ``n``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from pushgrasp.evaluation.intervals import (
    AGGREGATE_KEYS,
    FIGURE_KEYS,
    TIME_KEYS,
    VPG_RATE_KEYS,
    figure_stat,
)
from pushgrasp.evaluation.metrics import EpisodeStats, push_then_grasp

TRIAL_KEYS = (
    "scene",
    "objects",
    "actions",
    "grasp_attempts",
    "grasp_successes",
    "pushes",
    "pushed_out",
    "cleared",
    "sim_seconds",
    "wall_seconds",
    "outcomes",
)
"""The keys of every trial record, exactly."""
OLD_TRIAL_KEYS = tuple(k for k in TRIAL_KEYS if k != "pushed_out")
"""The keys of a trial record before ``pushgrasp.result/3``."""
RESULT_FORMAT = "pushgrasp.result/3"
"""The ``format`` of a result document."""
OLD_FORMATS = ("pushgrasp.result/2",)
"""Formats read and converted (trials without ``pushed_out``); ``pushgrasp.result/1`` has no ``format``."""
RESULT_KEYS = (
    "format",
    "protocol",
    "agent",
    "checkpoint",
    "seed",
    "trials",
    *FIGURE_KEYS,
    "intervals",
    "by_group",
)
"""The top-level keys of a result document, exactly, in this order."""
OLD_RESULT_KEYS = ("protocol", "agent", "checkpoint", "seed", "trials", *AGGREGATE_KEYS)
"""The top-level keys of a ``pushgrasp.result/1`` document (:func:`upgrade_result`)."""
STAT_KEYS = ("value", "ci95", "n")
"""The keys of one figure of one group in ``by_group``."""
INTERVAL_KEYS = ("ci95", "n")
"""The keys of one figure in ``intervals``."""


def group_of(scene: str) -> str:
    """The table row a trial belongs to: its scene label up to the first ``/``."""
    return scene.split("/", 1)[0]


# ------------------------------------------------------------------------------------------ aggregates


def _grouped(trials: Sequence[EpisodeStats], groups: Sequence[str] | None) -> dict[str, list[EpisodeStats]]:
    order = list(groups or [])
    for t in trials:
        if group_of(t.scene) not in order:
            order.append(group_of(t.scene))
    return {g: [t for t in trials if group_of(t.scene) == g] for g in order}


def _shaped(overall: dict[str, dict[str, Any]], by_group: dict[str, dict[str, dict]]) -> dict[str, Any]:
    """The figures of a result document from each figure's stat overall and per group."""
    return {
        **{key: overall[key]["value"] for key in FIGURE_KEYS},
        "intervals": {key: {k: overall[key][k] for k in INTERVAL_KEYS} for key in FIGURE_KEYS},
        "by_group": by_group,
    }


def aggregate(trials: Sequence[EpisodeStats], groups: Sequence[str] | None = None) -> dict[str, Any]:
    """The figures, ``intervals`` and ``by_group`` of a result (the module docstring); ``groups`` orders
    ``by_group``."""
    grouped = {g: ts for g, ts in _grouped(trials, groups).items() if ts}
    return _shaped(
        {key: figure_stat(trials, key) for key in FIGURE_KEYS},
        {g: {key: figure_stat(ts, key) for key in FIGURE_KEYS} for g, ts in grouped.items()},
    )


def result_stat(result: dict[str, Any], key: str, group: str | None = None) -> dict[str, Any] | None:
    """``{"value", "ci95", "n"}`` of figure ``key`` of a result, overall or of ``group`` (``None`` if the
    result has no such group)."""
    if group is None:
        return {"value": result[key], **result["intervals"][key]}
    return result["by_group"].get(group, {}).get(key)


# ------------------------------------------------------------------------------------------ documents


def trial_record(stats: EpisodeStats) -> dict[str, Any]:
    """One trial as its JSON record: exactly :data:`TRIAL_KEYS`."""
    return {
        "scene": str(stats.scene),
        "objects": int(stats.objects),
        "actions": int(stats.actions),
        "grasp_attempts": int(stats.grasp_attempts),
        "grasp_successes": int(stats.grasp_successes),
        "pushes": int(stats.pushes),
        "pushed_out": int(stats.pushed_out),
        "cleared": bool(stats.cleared),
        "sim_seconds": float(stats.sim_seconds),
        "wall_seconds": float(stats.wall_seconds),
        "outcomes": str(stats.outcomes),
    }


def trial_stats(record: dict[str, Any]) -> EpisodeStats:
    """A trial record back as :class:`EpisodeStats`."""
    return EpisodeStats(**{k: record[k] for k in TRIAL_KEYS})


def build_result(
    protocol: str,
    agent: str,
    checkpoint: str | None,
    seed: int,
    trials: Sequence[EpisodeStats],
    groups: Sequence[str] | None = None,
) -> dict[str, Any]:
    """The result document: exactly :data:`RESULT_KEYS`, in that order."""
    return {
        "format": RESULT_FORMAT,
        "protocol": protocol,
        "agent": agent,
        "checkpoint": None if checkpoint is None else str(checkpoint),
        "seed": int(seed),
        "trials": [trial_record(t) for t in trials],
        **aggregate(trials, groups),
    }


def _old_entries(document: dict[str, Any], source: str) -> dict[str, dict[str, Any]]:
    """The ten figures' objects of a ``pushgrasp.result/1`` document (``"value"``, ``"ci95"``, ``"n"``,
    ``"by_group"``), the wall-clock ones taken from under ``"wall"``; every one with the same groups."""
    entries = {key: document[key] for key in AGGREGATE_KEYS}
    for key in TIME_KEYS:
        entries[f"wall_{key}"] = entries[key].get("wall") if isinstance(entries[key], dict) else None
    groups = None
    for key, entry in entries.items():
        rows = entry.get("by_group") if isinstance(entry, dict) else None
        if not isinstance(rows, dict) or not set(STAT_KEYS) <= set(entry):
            raise ValueError(
                f"{source}: old-format aggregate {key!r} must be an object with {[*STAT_KEYS, 'by_group']}"
            )
        if groups is not None and list(rows) != groups:
            raise ValueError(f"{source}: old-format aggregate {key!r} has groups {list(rows)}, not {groups}")
        groups = list(rows)
    return entries


def upgrade_result(document: dict[str, Any], source: str = "result") -> dict[str, Any]:
    """A ``pushgrasp.result/1`` document (each aggregate a ``"value"`` object) in the current form: the
    same figures, moved, nothing recomputed; ``document`` itself is left as it was."""
    if set(document) != set(OLD_RESULT_KEYS):
        raise ValueError(
            f"{source}: keys {sorted(document)} differ from the old format's {sorted(OLD_RESULT_KEYS)}"
        )
    entries = _old_entries(document, source)
    by_group = {
        g: {key: {k: entries[key]["by_group"][g][k] for k in STAT_KEYS} for key in FIGURE_KEYS}
        for g in entries["completion"]["by_group"]
    }
    return {
        "format": RESULT_FORMAT,
        **{k: document[k] for k in ("protocol", "agent", "checkpoint", "seed")},
        "trials": [_upgrade_trial(t) for t in document["trials"]],
        **_shaped({key: {k: entries[key][k] for k in STAT_KEYS} for key in FIGURE_KEYS}, by_group),
    }


def _upgrade_trial(trial: dict[str, Any]) -> dict[str, Any]:
    """A trial record of an older format in the current form: nothing was pushed out then."""
    return {k: 0 if k == "pushed_out" else trial[k] for k in TRIAL_KEYS}


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_stat(stat: Any, keys: Sequence[str], where: str) -> None:
    if not isinstance(stat, dict) or set(stat) != set(keys):
        raise ValueError(f"{where} must be an object with exactly {list(keys)}")
    if stat.get("value") is not None and not _is_number(stat["value"]):
        raise ValueError(f"{where}: 'value' must be a number or null, got {stat['value']!r}")
    ci = stat["ci95"]
    if ci is not None and not (isinstance(ci, list) and len(ci) == 2 and all(_is_number(v) for v in ci)):
        raise ValueError(f"{where}: 'ci95' must be [lo, hi] or null, got {ci!r}")
    if not isinstance(stat["n"], int) or isinstance(stat["n"], bool) or stat["n"] < 0:
        raise ValueError(f"{where}: 'n' must be a count, got {stat['n']!r}")


def validate_result(document: Any, source: str = "result") -> dict[str, Any]:
    """``document`` if it is a result: exactly the keys of :data:`RESULT_KEYS`, of its trials and of its
    figures; a ``pushgrasp.result/1`` document comes back converted (:func:`upgrade_result`);
    ``ValueError`` otherwise."""
    if not isinstance(document, dict):
        raise ValueError(f"{source}: expected a JSON object, got {type(document).__name__}")
    old = "format" not in document and set(document) == set(OLD_RESULT_KEYS)
    if not old and set(document) != set(RESULT_KEYS):
        raise ValueError(f"{source}: keys {sorted(document)} differ from the expected {sorted(RESULT_KEYS)}")
    if not isinstance(document["trials"], list):
        raise ValueError(f"{source}: 'trials' must be a list")
    formats = (RESULT_FORMAT, *OLD_FORMATS)
    if not old and document["format"] not in formats:
        raise ValueError(f"{source}: format {document['format']!r} is not one of {list(formats)}")
    keys = TRIAL_KEYS if not old and document["format"] == RESULT_FORMAT else OLD_TRIAL_KEYS
    for i, trial in enumerate(document["trials"]):
        if not isinstance(trial, dict) or set(trial) != set(keys):
            raise ValueError(f"{source}: trial {i} keys differ from the expected {sorted(keys)}")
    if old:
        document = upgrade_result(document, source)
    elif document["format"] != RESULT_FORMAT:
        document = {**document, "format": RESULT_FORMAT}
        document["trials"] = [_upgrade_trial(t) for t in document["trials"]]
    for key in FIGURE_KEYS:
        if document[key] is not None and not _is_number(document[key]):
            raise ValueError(f"{source}: {key!r} must be a number or null, got {document[key]!r}")
    intervals = document["intervals"]
    if not isinstance(intervals, dict) or set(intervals) != set(FIGURE_KEYS):
        raise ValueError(f"{source}: 'intervals' must have exactly the keys {list(FIGURE_KEYS)}")
    for key in FIGURE_KEYS:
        _check_stat(intervals[key], INTERVAL_KEYS, f"{source}: intervals[{key!r}]")
    if not isinstance(document["by_group"], dict):
        raise ValueError(f"{source}: 'by_group' must be an object of groups")
    for group, row in document["by_group"].items():
        if not isinstance(row, dict) or set(row) != set(FIGURE_KEYS):
            raise ValueError(f"{source}: by_group[{group!r}] must have exactly the keys {list(FIGURE_KEYS)}")
        for key in FIGURE_KEYS:
            _check_stat(row[key], STAT_KEYS, f"{source}: by_group[{group!r}][{key!r}]")
    return document


def load_result(path: str | Path) -> dict[str, Any]:
    """A result JSON, checked with :func:`validate_result`."""
    path = Path(path)
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"result file {str(path)!r} does not exist") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"result file {str(path)!r} is not JSON text: {error}") from None
    except OSError as error:
        raise ValueError(f"cannot read result file {str(path)!r}: {error}") from None
    return validate_result(document, source=str(path))


# ------------------------------------------------------------------------------------------ tables


def _fmt(stat: dict[str, Any] | None, digits: int = 1) -> str:
    """``83.2 [74.0, 92.4]``, ``83.2`` without an interval, ``–`` for no value."""
    if stat is None or stat.get("value") is None:
        return "–"
    text = f"{stat['value']:.{digits}f}"
    if stat.get("ci95") is not None:
        lo, hi = stat["ci95"]
        text += f" [{lo:.{digits}f}, {hi:.{digits}f}]"
    return text


def _row(cells: Iterable[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _header(names: Sequence[str]) -> list[str]:
    return [_row(names), _row(["---"] * len(names))]


def _label(result: dict[str, Any]) -> str:
    return (
        str(result["agent"])
        if not result.get("checkpoint")
        else f"{result['agent']} ({result['checkpoint']})"
    )


def _groups(result: dict[str, Any]) -> list[str]:
    return list(result["by_group"])


def _g(result: dict[str, Any], key: str, group: str) -> dict[str, Any] | None:
    return result_stat(result, key, group)


def _trials_in(result: dict[str, Any], group: str | None = None) -> list[EpisodeStats]:
    return [trial_stats(t) for t in result["trials"] if group is None or group_of(t["scene"]) == group]


def grasp_to_push(trials: Sequence[EpisodeStats]) -> str:
    """VPG's grasp-to-push ratio (grasps / actions, as its ``plot.py``) with the counts."""
    grasps = sum(t.grasp_attempts for t in trials)
    pushes = sum(t.pushes for t in trials)
    if grasps + pushes == 0:
        return "–"
    return f"{grasps / (grasps + pushes):.2f} ({grasps} g : {pushes} p)"


def push_then_grasp_cell(trials: Sequence[EpisodeStats]) -> str:
    """VPG's push-then-grasp success with the grasps it is over (``pushgrasp.evaluation.metrics``)."""
    rate, grasps = push_then_grasp(trials)
    return "–" if rate is None else f"{rate:.1f} (n {grasps})"


VPG_COLUMNS = ("VPG's rules: completion (%)", "VPG's rules: GS (%)", "VPG's rules: action efficiency (%)")
"""Column names of the figures under VPG's rules."""
VPG_NOTE = (
    "VPG's rules (its evaluate.py): a trial is complete when it grasped as many objects as the scene held "
    "before VPG's reset rule (push + grasp no-change counters > 10) would have ended it; GS and action "
    "efficiency (objects / actions) are means over the complete trials only (n of them; – when none is). "
    "The other columns are ours, over all trials: completion = table cleared by grasping (none pushed out), "
    "GS = successes / attempts, action efficiency = min(objects − pushed out, actions) / actions."
)
"""Printed under every table with :data:`VPG_COLUMNS`."""


def _vpg_cells(
    result: dict[str, Any], group: str | None = None, keys: Sequence[str] = VPG_RATE_KEYS
) -> list[str]:
    """The cells of ``keys`` (of :data:`VPG_RATE_KEYS`) for the whole ``result`` or one ``group``."""
    cells = []
    for key in keys:
        stat = result_stat(result, key, group)
        text = _fmt(stat)
        if key != "vpg_completion" and stat is not None and stat.get("value") is not None:
            text += f" (n {stat['n']})"  # a mean over the complete trials only: say how many
        cells.append(text)
    return cells


def table_single(results: Sequence[dict[str, Any]]) -> str:
    """Table 2's form: GS, GE (grasps per hour) and GT (seconds per grasp) per object class."""
    classes = ("cube", "cylinder", "other")
    lines = ["Grasping a single held-out object (Table 2 form; simulated robot time, 95 % CI):", ""]
    short = {"cube": "cub", "cylinder": "cy", "other": "o"}
    names = ["Agent"]
    for metric in ("GS (%)", "GE (/h)", "GT (s)"):
        names += [f"{metric} {short[c]}" for c in classes]
    lines += _header(names)
    for r in results:
        cells = [_label(r)]
        cells += [_fmt(_g(r, "grasp_success", c)) for c in classes]
        cells += [_fmt(_g(r, "grasps_per_hour", c), 0) for c in classes]
        cells += [_fmt(_g(r, "seconds_per_object", c), 2) for c in classes]
        lines.append(_row(cells))
    lines += ["", "Per class: trials, table cleared within the action budget, wall-clock GE and GT:", ""]
    lines += _header(
        ["Agent", "Class", "Trials", "Cleared (%)", "GE wall (/h)", "GT wall (s)", *VPG_COLUMNS[:2]]
    )
    for r in results:
        for c in classes:
            if _g(r, "completion", c) is None:
                continue
            lines.append(
                _row(
                    [
                        _label(r),
                        c,
                        str(_g(r, "completion", c)["n"]),
                        _fmt(_g(r, "completion", c)),
                        _fmt(_g(r, "wall_grasps_per_hour", c), 0),
                        _fmt(_g(r, "wall_seconds_per_object", c), 2),
                        *_vpg_cells(r, c, VPG_RATE_KEYS[:2]),
                    ]
                )
            )
    lines += ["", VPG_NOTE]
    return "\n".join(lines)


def table_structure(results: Sequence[dict[str, Any]]) -> str:
    """Table 3's form: GS, GE, GT for same-structure and different-structure scenes."""
    names = {"same": "Same structure", "different": "Different structure"}
    lines = ["Same vs different structure (Table 3 form; GE/GT in simulated robot time, 95 % CI):", ""]
    lines += _header(
        [
            "Agent",
            "Scene",
            "Trials",
            "GS (%)",
            "GE (/h)",
            "GT (s)",
            "GE wall (/h)",
            "GT wall (s)",
            "Completion (%)",
            *VPG_COLUMNS[:2],
        ]
    )
    for r in results:
        for g in _groups(r):
            lines.append(
                _row(
                    [
                        _label(r),
                        names.get(g, g),
                        str(_g(r, "completion", g)["n"]),
                        _fmt(_g(r, "grasp_success", g)),
                        _fmt(_g(r, "grasps_per_hour", g), 0),
                        _fmt(_g(r, "seconds_per_object", g), 2),
                        _fmt(_g(r, "wall_grasps_per_hour", g), 0),
                        _fmt(_g(r, "wall_seconds_per_object", g), 2),
                        _fmt(_g(r, "completion", g)),
                        *_vpg_cells(r, g, VPG_RATE_KEYS[:2]),
                    ]
                )
            )
    lines += ["", VPG_NOTE]
    return "\n".join(lines)


def _outcome_row(label: str, group: str, result: dict[str, Any], key_group: str | None) -> str:
    """One row of the outcome tables: ``key_group`` ``None`` for the whole result (the mean row)."""

    def stat(key: str) -> dict[str, Any] | None:
        return result_stat(result, key, key_group)

    trials = _trials_in(result, key_group)

    return _row(
        [
            label,
            group,
            str(stat("completion")["n"]),
            _fmt(stat("completion")),
            _fmt(stat("grasp_success")),
            _fmt(stat("action_efficiency")),
            grasp_to_push(trials),
            push_then_grasp_cell(trials),
            *_vpg_cells(result, key_group),
        ]
    )


def _outcome_table(
    results: Sequence[dict[str, Any]], title: str, group: str, count: str, total: str | None
) -> list[str]:
    """Completion, grasp success, action efficiency and grasp-to-push per group, ours then under VPG's
    rules; ``total`` adds a row over all groups."""
    lines = [title, ""]
    lines += _header(
        [
            "Agent",
            group,
            count,
            "Completion (%)",
            "GS (%)",
            "Action efficiency (%)",
            "Grasp-to-push",
            "Push-then-grasp (%)",
            *VPG_COLUMNS,
        ]
    )
    for r in results:
        for g in _groups(r):
            lines.append(_outcome_row(_label(r), g, r, g))
        if total is not None:
            lines.append(_outcome_row(f"**{_label(r)}**", f"**{total}**", r, None))
    lines += ["", VPG_NOTE]
    return lines


def table_clutter(results: Sequence[dict[str, Any]]) -> str:
    """Table 4's form (+ Figure 12's action efficiency and VPG's grasp-to-push ratio)."""
    title = "Clutter (Table 4 form, mean %, 95 % CI):"
    return "\n".join(_outcome_table(results, title, "Scene", "Trials", total=None))


def table_cases(results: Sequence[dict[str, Any]]) -> str:
    """VPG's test-case table: completion, grasp success and action efficiency per case, then the mean."""
    title = "Arranged test cases (VPG form, mean %, 95 % CI):"
    return "\n".join(_outcome_table(results, title, "Case", "Runs", total="all cases"))


TABLES = {
    "single": table_single,
    "structure": table_structure,
    "clutter": table_clutter,
    "cases": table_cases,
}


def markdown_table(results: dict[str, Any] | Sequence[dict[str, Any]]) -> str:
    """The Markdown table(s) of one result or several (one block per protocol, one row set per agent)."""
    if isinstance(results, dict):
        results = [results]
    blocks = []
    for protocol in dict.fromkeys(r["protocol"] for r in results):
        same = [r for r in results if r["protocol"] == protocol]
        blocks.append(TABLES.get(protocol, table_clutter)(same))
    return "\n\n".join(blocks)
