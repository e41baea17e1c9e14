"""Training curves (Figures 6, 10, 11), Table 5, and action-efficiency bars (Figure 12) as PNGs.

**Reading a run** (:func:`read_training_log`). A run directory holds a per-iteration CSV written by the
training loop (``pushgrasp.runs.logs.CsvLog``). The first of :data:`LOG_NAMES` that exists is read,
else the only ``*.csv`` in the directory; a CSV path may be given directly. The reader is tolerant: a torn
last line (a run killed mid-write) is dropped; column names are matched case-insensitively with aliases
(:data:`COLUMN_ALIASES`); ``primitive`` may be ``push``/``grasp`` or ``0``/``1``; ``grasp_success`` may be
``0``/``1``/``true``/``false``; empty or unparsable cells are missing values; without an iteration column
the row number is the iteration; an ``episode`` column, when present, keeps a grasp-after-push from
spanning two episodes. ``primitive`` and ``grasp_success`` are needed for the grasp curves, ``reward`` for
the reward curve; a run lacking them is left out of that figure. A gzip-compressed log (``*.csv.gz``, as
``pushgrasp study`` stores them) is read as the CSV it holds.

**Rolling grasp success** (:func:`rolling_grasp_success`): at iteration ``t``, the success rate, in
percent, over the last min(n, ``window``) grasp attempts up to ``t``, n the grasps so far (``window``
200; NaN before the first grasp). This departs from VPG's ``plot.py``, which divides by ``window`` even
before ``window`` grasps exist (its ``× step / interval`` factor): that makes every curve start at 0 and
ramp up over the first ``window`` grasps, so a policy that succeeds 97 % of the time from its first grasp
appears to learn. ``mode="vpg"`` still gives VPG's fixed denominator; the two agree once ``window`` grasps
exist. *Grasp-after-push* success is the same over grasps whose previous action was a push (VPG's dashed
curve). In the figure a curve is drawn faint until its window is full.

**Table 5** (:func:`iterations_to_reach`): the number of iterations after which the rolling grasp success
first reaches 60/70/80/90 % (``None``, printed ``-``, when it never does), counting only iterations by
which at least ``min_grasps`` grasps exist — by default the full window (200): before that the rate is over
a few grasps, and one lucky first grasp would count as 100 % reached at iteration 1.

Figures are drawn on ``matplotlib.figure.Figure`` objects with the Agg canvas (no pyplot state, no
display) and written atomically.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pushgrasp.io import atomic_save, atomic_write_text
from pushgrasp.runs.logs import read_csv_table

LOG_NAMES = ("log.csv", "training.csv", "train.csv", "iterations.csv", "progress.csv")
"""CSV names tried, in order, inside a run directory."""
COLUMN_ALIASES: dict[str, tuple[str, ...]] = {
    "iteration": ("iteration", "iter", "step", "global_step"),
    "episode": ("episode", "episode_index"),
    "primitive": ("primitive", "action", "primitive_id", "executed_primitive"),
    "grasp_success": ("grasp_success", "grasp_successful", "grasped", "success"),
    "reward": ("reward", "reward_value"),
    "seconds": ("seconds", "iteration_seconds"),
}
THRESHOLDS = (60, 70, 80, 90)
"""Table 5's grasp-success levels, percent."""
TABLEAU = (
    (78, 121, 167),
    (255, 87, 89),
    (89, 169, 79),
    (237, 201, 72),
    (242, 142, 43),
    (176, 122, 161),
    (255, 157, 167),
    (118, 183, 178),
    (156, 117, 95),
    (186, 176, 172),
)
"""VPG's plot colours (Tableau palette), RGB 0–255."""


def _color(i: int, n: int = 0) -> tuple[float, float, float]:
    """Colour of series ``i`` of ``n``: VPG's palette, or matplotlib's 20-colour one when it would repeat."""
    if n > len(TABLEAU):
        from matplotlib import colormaps

        return tuple(colormaps["tab20"](i % 20)[:3])
    r, g, b = TABLEAU[i % len(TABLEAU)]
    return (r / 255, g / 255, b / 255)


def _legend(axes, entries: int) -> None:
    """Beside the axes, never over the data (a curve's tail is where a run's result is read)."""
    axes.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8 if entries > 8 else 9, frameon=False)


# ------------------------------------------------------------------------------------------ reading


@dataclass(frozen=True)
class TrainingLog:
    """The per-iteration series of one run (missing values are NaN / -1)."""

    label: str
    path: Path
    iteration: np.ndarray
    """int, one per row."""
    primitive: np.ndarray
    """int: 0 push, 1 grasp, -1 unknown."""
    grasp_success: np.ndarray
    """float: 1.0 / 0.0, NaN unknown."""
    reward: np.ndarray
    """float, NaN unknown."""
    episode: np.ndarray | None
    """int per row (-1 unknown), or ``None`` without an episode column."""
    seconds: np.ndarray | None = None
    """float: the loop's wall time of each iteration (NaN unknown), or ``None`` without a seconds column."""

    def __len__(self) -> int:
        return len(self.iteration)

    @property
    def has_grasps(self) -> bool:
        return bool(np.any(self.primitive == 1)) and bool(np.any(np.isfinite(self.grasp_success)))

    @property
    def has_reward(self) -> bool:
        return bool(np.any(np.isfinite(self.reward)))


def find_log(run: str | Path) -> Path:
    """The CSV of a run directory (or ``run`` itself if it is a file)."""
    run = Path(run)
    if run.is_file():
        return run
    if not run.is_dir():
        raise ValueError(f"run {str(run)!r} is neither a directory nor a CSV file")
    for name in LOG_NAMES:
        if (run / name).is_file():
            return run / name
    found = sorted(run.glob("*.csv"))
    if len(found) == 1:
        return found[0]
    if not found:
        raise ValueError(f"no training log in {str(run)!r}: expected one of {LOG_NAMES} or a single *.csv")
    raise ValueError(
        f"several CSV files in {str(run)!r} and none named {LOG_NAMES}: {[p.name for p in found]}"
    )


def _rows(path: Path) -> tuple[list[str], list[list[str]]]:
    rows = read_csv_table(path)
    if not rows:
        raise ValueError(f"training log {str(path)!r} is empty")
    header = [h.strip().lower() for h in rows[0]]
    return header, [r for r in rows[1:] if r]


def log_rows(run: str | Path) -> list[dict[str, str]]:
    """Every row of ``run``'s training log (a run directory or its CSV, gzipped or not) as a dict by column."""
    header, rows = _rows(find_log(run))
    return [dict(zip(header, row, strict=False)) for row in rows]


def _column(header: list[str], name: str) -> int | None:
    for alias in COLUMN_ALIASES[name]:
        if alias in header:
            return header.index(alias)
    return None


def _float(cell: str) -> float:
    text = cell.strip().lower()
    if text in ("true", "yes"):
        return 1.0
    if text in ("false", "no"):
        return 0.0
    try:
        value = float(text)
    except ValueError:
        return math.nan
    return value if math.isfinite(value) else math.nan


def _primitive(cell: str) -> int:
    text = cell.strip().lower()
    if text in ("grasp", "1", "1.0"):
        return 1
    if text in ("push", "0", "0.0"):
        return 0
    return -1


def read_training_log(run: str | Path, label: str | None = None) -> TrainingLog:
    """The series of ``run`` (a run directory or its CSV); see the module docstring for what is accepted."""
    path = find_log(run)
    header, rows = _rows(path)

    def cells(name: str) -> list[str] | None:
        index = _column(header, name)
        if index is None:
            return None
        return [row[index] if index < len(row) else "" for row in rows]

    iteration_cells = cells("iteration")
    iteration = np.arange(len(rows), dtype=np.int64)
    if iteration_cells is not None:
        parsed = np.array([_float(c) for c in iteration_cells])
        if np.isfinite(parsed).all():
            iteration = parsed.astype(np.int64)
    primitive_cells = cells("primitive")
    primitive = np.array([_primitive(c) for c in primitive_cells] if primitive_cells else [-1] * len(rows))
    success_cells = cells("grasp_success")
    success = np.array([_float(c) for c in success_cells] if success_cells else [math.nan] * len(rows))
    reward_cells = cells("reward")
    reward = np.array([_float(c) for c in reward_cells] if reward_cells else [math.nan] * len(rows))
    episode_cells = cells("episode")
    episode = None
    if episode_cells is not None:
        values = np.array([_float(c) for c in episode_cells])
        episode = np.where(np.isfinite(values), values, -1).astype(np.int64)
    seconds_cells = cells("seconds")
    seconds = np.array([_float(c) for c in seconds_cells], dtype=np.float64) if seconds_cells else None
    if label is None:
        label = (path.parent.name if path.name in LOG_NAMES or Path(run).is_dir() else path.stem) or str(path)
    return TrainingLog(
        label=label,
        path=path,
        iteration=iteration,
        primitive=primitive.astype(np.int64),
        grasp_success=success.astype(np.float64),
        reward=reward.astype(np.float64),
        episode=episode,
        seconds=seconds,
    )


# ------------------------------------------------------------------------------------------ series


def grasp_after_push_mask(log: TrainingLog) -> np.ndarray:
    """True at grasps whose previous row was a push of the same episode."""
    mask = np.zeros(len(log), dtype=bool)
    if len(log) < 2:
        return mask
    mask[1:] = (log.primitive[1:] == 1) & (log.primitive[:-1] == 0)
    if log.episode is not None:
        mask[1:] &= log.episode[1:] == log.episode[:-1]
    return mask


def _counted(primitive: np.ndarray, success: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """Rows whose grasp counts: ``primitive == 1``, success known, ``mask`` (if given) true."""
    counted = (np.asarray(primitive) == 1) & np.isfinite(np.asarray(success, dtype=np.float64))
    if mask is not None:
        counted &= np.asarray(mask, dtype=bool)
    return counted


def grasps_seen(primitive: np.ndarray, success: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Per iteration, the grasps counted (as :func:`rolling_grasp_success` counts them) up to and at it."""
    return np.cumsum(_counted(primitive, success, mask))


def rolling_grasp_success(
    primitive: np.ndarray,
    success: np.ndarray,
    window: int = 200,
    mask: np.ndarray | None = None,
    mode: str = "rate",
) -> np.ndarray:
    """Per iteration, percent success over the last min(n, ``window``) counted grasps up to it.

    A grasp counts if ``primitive == 1``, its success is known, and ``mask`` (if given) is true there.
    ``mode="rate"`` divides by the grasps in the window (NaN before the first); ``"vpg"`` by ``window``
    always, as VPG's ``plot.py`` (module docstring).
    """
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    if mode not in ("vpg", "rate"):
        raise ValueError(f"mode must be 'vpg' or 'rate', got {mode!r}")
    primitive = np.asarray(primitive)
    success = np.asarray(success, dtype=np.float64)
    grasp_rows = np.flatnonzero(_counted(primitive, success, mask))
    cumulative = np.concatenate([[0.0], np.cumsum(success[grasp_rows] > 0.5)])
    seen = np.searchsorted(grasp_rows, np.arange(len(primitive)), side="right")  # grasps up to each row
    first = np.maximum(seen - window, 0)
    wins = cumulative[seen] - cumulative[first]
    if mode == "vpg":
        return 100.0 * wins / window
    in_window = (seen - first).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(in_window > 0, 100.0 * wins / in_window, np.nan)


def rolling_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` finite values up to each index (NaN before the first)."""
    values = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(values)
    total = np.concatenate([[0.0], np.cumsum(np.where(finite, values, 0.0))])
    count = np.concatenate([[0], np.cumsum(finite)])
    index = np.arange(1, len(values) + 1)
    start = np.maximum(index - window, 0)
    n = count[index] - count[start]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (total[index] - total[start]) / np.maximum(n, 1), np.nan)


def iterations_to_reach(
    log: TrainingLog,
    thresholds: Sequence[float] = THRESHOLDS,
    window: int = 200,
    min_grasps: int | None = None,
) -> dict[float, int | None]:
    """Table 5: per threshold (percent), the iterations done when the rolling grasp success first reaches it.

    Only iterations by which at least ``min_grasps`` grasps exist count (``None``: ``window``, a full
    window), so that a rate over a few early grasps — one lucky first grasp is 100 % — is not credited.
    """
    needed = window if min_grasps is None else min_grasps
    if needed < 1:
        raise ValueError(f"min_grasps must be >= 1, got {min_grasps}")
    curve = rolling_grasp_success(log.primitive, log.grasp_success, window)
    enough = grasps_seen(log.primitive, log.grasp_success) >= needed
    reached: dict[float, int | None] = {}
    for level in thresholds:
        hits = np.flatnonzero(enough & (np.nan_to_num(curve, nan=-1.0) >= level))
        reached[level] = None if hits.size == 0 else int(hits[0]) + 1
    return reached


def table5_rule(window: int = 200, min_grasps: int | None = None) -> str:
    """How Table 5 is computed, in words, for its headings."""
    needed = window if min_grasps is None else min_grasps
    when = f"the window is full ({window} grasps)" if needed == window else f"{needed} grasps exist"
    return f"rolling grasp success (last ≤{window} grasps), counted only once {when}"


def table5_markdown(
    logs: Sequence[TrainingLog],
    window: int = 200,
    thresholds: Sequence[float] = THRESHOLDS,
    min_grasps: int | None = None,
) -> str:
    """Table 5's form: one row per run, iterations to reach each grasp-success level."""
    lines = [
        f"Iterations to reach a {table5_rule(window, min_grasps)} (Table 5 form; - never):",
        "",
        "| Run | " + " | ".join(f"{t:g}%" for t in thresholds) + " |",
        "| --- | " + " | ".join("---" for _ in thresholds) + " |",
    ]
    for log in logs:
        reached = iterations_to_reach(log, thresholds, window, min_grasps)
        cells = ["-" if reached[t] is None else str(reached[t]) for t in thresholds]
        lines.append(f"| {log.label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------ figures


def _figure(width: float = 8.0, height: float = 5.0):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(figure)
    return figure


def _save(figure, path: str | Path) -> Path:
    """``figure`` as a PNG at ``path``, written atomically."""
    return atomic_save(path, lambda tmp: figure.savefig(tmp, format="png", bbox_inches="tight"))


def plot_grasp_success(logs: Sequence[TrainingLog], path: str | Path, window: int = 200) -> Path:
    """Figures 10/11: rolling grasp success (solid) and push-then-grasp success (dashed: grasps right after a
    push, VPG's Fig. 4), runs overlaid."""
    usable = [log for log in logs if log.has_grasps]
    if not usable:
        raise ValueError("no run has grasp attempts with a known grasp_success to plot")
    figure = _figure(width=10.0 if len(usable) + 2 > 8 else 8.0)
    axes = figure.add_subplot(1, 1, 1)
    for i, log in enumerate(usable):
        color = _color(i, len(usable))
        for mask, style, label in ((None, "-", log.label), (grasp_after_push_mask(log), "--", "_nolegend_")):
            curve = rolling_grasp_success(log.primitive, log.grasp_success, window, mask=mask)
            full = grasps_seen(log.primitive, log.grasp_success, mask) >= window
            # faint while the window is not full: a rate over few grasps, which Table 5 does not credit
            early = np.where(full, np.nan, curve)
            if full.any():
                early[np.argmax(full)] = curve[np.argmax(full)]  # join the two parts
            axes.plot(
                log.iteration,
                early,
                color=color,
                linewidth=2,
                linestyle=style,
                alpha=0.35,
                label="_nolegend_",
            )
            axes.plot(
                log.iteration,
                np.where(full, curve, np.nan),
                color=color,
                linewidth=2,
                linestyle=style,
                label=label,
            )
    axes.plot([], [], color="black", linewidth=2, label="grasp success")
    axes.plot([], [], color="black", linewidth=2, linestyle="--", label="push-then-grasp success")
    axes.plot([], [], color="black", linewidth=2, alpha=0.35, label=f"faint: fewer than {window} grasps yet")
    axes.set_ylim(0, 100)
    axes.set_xlabel("Training iterations")
    axes.set_ylabel(f"Grasp success (%, last ≤{window} grasps)")
    axes.grid(True, color=(0.85, 0.85, 0.85))
    _legend(axes, len(usable) + 3)
    figure.tight_layout()
    return _save(figure, path)


def plot_reward(logs: Sequence[TrainingLog], path: str | Path, window: int = 200) -> Path:
    """Figure 6: the reward of every iteration (faint) and its rolling mean over ``window`` iterations."""
    usable = [log for log in logs if log.has_reward]
    if not usable:
        raise ValueError("no run has a reward column to plot")
    figure = _figure(width=10.0 if len(usable) > 8 else 8.0)
    axes = figure.add_subplot(1, 1, 1)
    for i, log in enumerate(usable):
        color = _color(i, len(usable))
        axes.plot(log.iteration, log.reward, color=color, linewidth=0.5, alpha=0.2, label="_nolegend_")
        axes.plot(log.iteration, rolling_mean(log.reward, window), color=color, linewidth=2, label=log.label)
    axes.set_xlabel("Training iterations")
    axes.set_ylabel(f"Reward (faint: per iteration; solid: mean of last {window})")
    axes.grid(True, color=(0.85, 0.85, 0.85))
    _legend(axes, len(usable))
    figure.tight_layout()
    return _save(figure, path)


def _result_label(result: dict[str, Any], mixed: bool) -> str:
    label = str(result["agent"])
    if result.get("checkpoint"):
        label += f"\n{Path(result['checkpoint']).name}"
    if mixed:
        label += f"\n({result['protocol']})"
    return label


def plot_action_efficiency(results: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Figure 12: mean action efficiency per evaluated agent, with its 95 % interval as an error bar."""
    if not results:
        raise ValueError("no evaluation results to plot")
    mixed = len({r["protocol"] for r in results}) > 1
    figure = _figure(max(4.0, 1.6 * len(results) + 2), 5.0)
    axes = figure.add_subplot(1, 1, 1)
    values, lower, upper = [], [], []
    for r in results:
        value = r["action_efficiency"] or 0.0
        values.append(value)
        ci = r["intervals"]["action_efficiency"]["ci95"]
        lo, hi = ci if ci else (value, value)
        lower.append(max(0.0, value - lo))
        upper.append(max(0.0, hi - value))
    positions = np.arange(len(results))
    axes.bar(
        positions,
        values,
        yerr=[lower, upper],
        capsize=5,
        color=[_color(i) for i in range(len(results))],
    )
    for x, v, up in zip(positions, values, upper):
        axes.text(x + 0.05, v + up + 1, f"{v:.1f}", ha="left", va="bottom")  # beside the error bar's cap
    axes.set_xticks(positions)
    axes.set_xticklabels([_result_label(r, mixed) for r in results])
    axes.set_ylim(0, 115)
    axes.set_ylabel("Mean action efficiency (%)")
    axes.grid(True, axis="y", color=(0.85, 0.85, 0.85))
    figure.tight_layout()
    return _save(figure, path)


def plot_all(
    runs: Sequence[str | Path],
    results: Sequence[str | Path],
    out: str | Path,
    labels: Sequence[str] | None = None,
    window: int = 200,
) -> list[Path]:
    """Everything ``pushgrasp plot`` writes; returns the paths written.

    Runs → ``grasp_success.png`` (Figs. 10/11), ``reward.png`` (Fig. 6, if any run logs rewards) and
    ``table5.md``; results → ``action_efficiency.png`` (Fig. 12) and ``tables.md`` (their Markdown tables).
    Every input is read before anything is written.
    """
    from pushgrasp.evaluation.report import load_result, markdown_table

    if labels is not None and len(labels) != len(runs):
        raise ValueError(f"{len(labels)} labels for {len(runs)} runs")
    logs = [read_training_log(run, None if labels is None else labels[i]) for i, run in enumerate(runs)]
    documents = [load_result(p) for p in results]
    out = Path(out)
    written: list[Path] = []
    if logs:
        if not any(log.has_grasps for log in logs):
            raise ValueError(
                f"no grasp attempts with a known grasp_success in {[str(log.path) for log in logs]}"
            )
        written.append(plot_grasp_success(logs, out / "grasp_success.png", window))
        if any(log.has_reward for log in logs):
            written.append(plot_reward(logs, out / "reward.png", window))
        written.append(atomic_write_text(out / "table5.md", table5_markdown(logs, window) + "\n"))
    if documents:
        written.append(plot_action_efficiency(documents, out / "action_efficiency.png"))
        written.append(atomic_write_text(out / "tables.md", markdown_table(documents) + "\n"))
    return written
