"""The plots of :mod:`pushgrasp.study.tables`: learning curves with a band over seeds, Table 4's bars with intervals."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pushgrasp.evaluation.plots import grasps_seen, rolling_grasp_success
from pushgrasp.study.units import Groups


def _pyplot():
    """matplotlib's pyplot on the file-only backend (no display on a benchmark machine)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(figure, path: Path) -> Path:
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    _pyplot().close(figure)
    return path


def plot_curves(groups: Groups, path: Path, window: int) -> Path | None:
    """Rolling grasp success (last ``window`` grasps) over training, mean over each agent's seeds with the
    per-seed range as a band; ``None`` without a training log."""
    plt = _pyplot()
    learned = {a: [u["log"] for u in us if u["log"] is not None] for a, us in groups.items()}
    learned = {a: logs for a, logs in learned.items() if logs}
    if not learned:
        return None
    figure, axes = plt.subplots(figsize=(8, 5))
    for agent, logs in learned.items():
        length = min(len(log) for log in logs)
        curves = []
        for log in logs:
            curve = rolling_grasp_success(log.primitive, log.grasp_success, window)[:length]
            full = (grasps_seen(log.primitive, log.grasp_success) >= window)[:length]
            curves.append(np.where(full, curve, np.nan))
        stack = np.array(curves)
        with warnings.catch_warnings():  # all-NaN columns before any seed's window is full
            warnings.simplefilter("ignore", RuntimeWarning)
            mean, low, high = np.nanmean(stack, 0), np.nanmin(stack, 0), np.nanmax(stack, 0)
        x = np.arange(1, length + 1)
        (line,) = axes.plot(x, mean, linewidth=2, label=f"{agent} (n={len(logs)})")
        axes.fill_between(x, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
    axes.set_ylim(0, 100)
    axes.set_xlabel("Training iterations")
    axes.set_ylabel(f"Grasp success (%, last {window} grasps)")
    axes.set_title("Mean over seeds; band: per-seed range")
    axes.grid(True, color=(0.85, 0.85, 0.85))
    axes.legend(loc="lower right")
    return _save(figure, path)


def plot_bars(data: dict[str, Any], path: Path, figures: Sequence[tuple[str, str]]) -> Path | None:
    """Table 4's clutter figures (``figures``: key, label) per agent as bars, mean ± sd over seeds;
    ``None`` without a clutter row."""
    plt = _pyplot()
    agents = [key.split("/", 1)[1] for key in data if key.startswith("clutter/")]
    if not agents:
        return None
    figure, axes = plt.subplots(figsize=(8, 4.5))
    width = 0.8 / len(figures)
    for k, (key, label) in enumerate(figures):
        stats = [data[f"clutter/{a}"][key] for a in agents]
        means = [s["mean"] or 0.0 for s in stats]
        errors = [s["sd"] or 0.0 for s in stats]
        axes.bar(np.arange(len(agents)) + k * width, means, width, yerr=errors, capsize=3, label=label)
    axes.set_xticks(np.arange(len(agents)) + width * (len(figures) - 1) / 2, agents, rotation=20)
    axes.set_ylim(0, 105)
    axes.set_ylabel("% (mean over seeds ± sd)")
    axes.set_title("Table 4 form: 20 clutter trials of 10 unknown objects")
    axes.legend(loc="lower right")
    return _save(figure, path)
