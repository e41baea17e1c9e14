"""The evaluation figures with their 95 % confidence intervals: the interval maths, and one figure's
``{"value", "ci95", "n"}`` over trials (:func:`figure_stat`; :mod:`pushgrasp.evaluation.report` shapes them
into a result document and states the formulas).

* :func:`wilson_interval`: a proportion (completion), Wilson score, from one trial;
* :func:`mean_interval`: a mean of per-trial rates, Student t, from two trials, clipped to a range;
* :func:`ratio_interval`: a ratio of sums over trials (grasps per hour, seconds per object), the delta
  method with a Student t quantile, from two trials.

Each returns ``(lo, hi)``, or ``None`` where the trial count does not allow an interval. A t interval of
identical per-trial values has zero width: it says the trials agreed, not that the true rate is known.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from pushgrasp.agents.rollout import trial_action_efficiency, trial_grasp_success
from pushgrasp.evaluation.metrics import (
    EpisodeStats,
    action_efficiency,
    completion,
    grasp_success,
    vpg_trials,
)

CONFIDENCE = 0.95
RATE_KEYS = ("completion", "grasp_success", "action_efficiency")
"""Ours: means over all trials."""
VPG_RATE_KEYS = ("vpg_completion", "vpg_grasp_success", "vpg_action_efficiency")
"""VPG's rules: complete trials / trials, and means over the complete trials."""
TIME_KEYS = ("grasps_per_hour", "seconds_per_object")
"""Simulated robot time."""
AGGREGATE_KEYS = RATE_KEYS + VPG_RATE_KEYS + TIME_KEYS
"""The eight aggregates (both formats have them)."""
WALL_KEYS = ("wall_grasps_per_hour", "wall_seconds_per_object")
""":data:`TIME_KEYS` in wall-clock time."""
FIGURE_KEYS = AGGREGATE_KEYS + WALL_KEYS
"""The plain numbers of a result; each has its interval in ``intervals`` and its rows in ``by_group``."""


NORMAL_QUANTILE_95 = 1.959963984540054
"""``scipy.stats.norm.ppf(0.975)``, bit for bit (a test checks it): the Wilson interval at the default confidence
needs no scipy.stats, whose import (≈ 0.75 s on a 2-core AVX2 CPU) would otherwise come with the CLI's parser and
cost ``pushgrasp demo`` a tenth of its time."""


def _ppf(dist: str, q: float, *args: float) -> float:
    """``scipy.stats.<dist>.ppf(q, *args)``, imported when first needed (see :data:`NORMAL_QUANTILE_95`)."""
    from scipy import stats

    return float(getattr(stats, dist).ppf(q, *args))


def wilson_interval(successes: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float] | None:
    """Wilson score interval of a proportion, in percent; ``None`` for ``n == 0``."""
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return None
    z = NORMAL_QUANTILE_95 if confidence == CONFIDENCE else _ppf("norm", 0.5 + confidence / 2)
    p = successes / n
    denominator = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    return (100.0 * max(0.0, centre - half), 100.0 * min(1.0, centre + half))


def mean_interval(
    values: Sequence[float],
    confidence: float = CONFIDENCE,
    low: float | None = None,
    high: float | None = None,
) -> tuple[float, float] | None:
    """Student t interval of the mean of ``values`` (clipped to [low, high]); ``None`` below 2 values."""
    x = np.asarray(values, dtype=np.float64)
    if x.size < 2:
        return None
    half = _ppf("t", 0.5 + confidence / 2, x.size - 1) * float(x.std(ddof=1)) / math.sqrt(x.size)
    lo, hi = float(x.mean()) - half, float(x.mean()) + half
    if low is not None:
        lo = max(lo, low)
    if high is not None:
        hi = min(hi, high)
    return (lo, hi)


def ratio_interval(
    numerators: Sequence[float],
    denominators: Sequence[float],
    scale: float = 1.0,
    confidence: float = CONFIDENCE,
) -> tuple[float, float] | None:
    """Interval of ``scale · Σ num / Σ den`` by the delta method over trials; ``None`` if undefined.

    Var(R) ≈ Σ (num_i − R·den_i)² / ((n − 1) · n · mean(den)²), the ratio estimator's linearisation.
    """
    y = np.asarray(numerators, dtype=np.float64)
    x = np.asarray(denominators, dtype=np.float64)
    if y.shape != x.shape:
        raise ValueError(f"numerators and denominators differ in length: {y.shape} vs {x.shape}")
    if y.size < 2 or x.sum() <= 0:
        return None
    ratio = y.sum() / x.sum()
    residual = y - ratio * x
    se = math.sqrt(float((residual**2).sum()) / ((y.size - 1) * y.size)) / float(x.mean())
    half = _ppf("t", 0.5 + confidence / 2, y.size - 1) * se
    return (scale * max(0.0, ratio - half), scale * (ratio + half))


# ------------------------------------------------------------------------------------------ figures


def _stat(value: float | None, ci: tuple[float, float] | None, n: int) -> dict[str, Any]:
    if value is not None and ci is not None:  # float rounding must not put the value outside its interval
        ci = (min(ci[0], value), max(ci[1], value))
    return {
        "value": None if value is None else float(value),
        "ci95": None if ci is None else [float(ci[0]), float(ci[1])],
        "n": int(n),
    }


def _per_trial(trials: Sequence[EpisodeStats], key: str) -> list[float]:
    if key == "grasp_success":
        return [trial_grasp_success(t, scale=100.0) for t in trials]
    if key == "action_efficiency":
        return [trial_action_efficiency(t, scale=100.0) for t in trials]
    raise ValueError(f"no per-trial rate for {key!r}")


def vpg_rate_stat(trials: Sequence[EpisodeStats], key: str) -> dict[str, Any]:
    """``{"value", "ci95", "n"}`` of one of :data:`VPG_RATE_KEYS`; the two means' ``n``: complete trials."""
    judged = vpg_trials(trials)
    complete = [t for t in judged if t.complete]
    if key == "vpg_completion":
        value = 100.0 * len(complete) / len(judged) if judged else 0.0
        return _stat(value, wilson_interval(len(complete), len(judged)), len(judged))
    if key == "vpg_grasp_success":
        rates = [100.0 * t.grasp_rate for t in complete]
    elif key == "vpg_action_efficiency":
        rates = [100.0 * t.efficiency for t in complete]
    else:
        raise ValueError(f"unknown VPG aggregate {key!r}; expected one of {VPG_RATE_KEYS}")
    value = float(np.mean(rates)) if rates else None  # VPG prints nan when no trial is complete
    return _stat(value, mean_interval(rates, low=0.0, high=100.0), len(rates))


def rate_stat(trials: Sequence[EpisodeStats], key: str) -> dict[str, Any]:
    """``{"value", "ci95", "n"}`` of one of :data:`RATE_KEYS` or :data:`VPG_RATE_KEYS`."""
    if key in VPG_RATE_KEYS:
        return vpg_rate_stat(trials, key)
    trials = list(trials)
    n = len(trials)
    if key == "completion":
        return _stat(completion(trials), wilson_interval(sum(bool(t.cleared) for t in trials), n), n)
    value = grasp_success(trials) if key == "grasp_success" else action_efficiency(trials)
    return _stat(value, mean_interval(_per_trial(trials, key), low=0.0, high=100.0), n)


def time_stat(trials: Sequence[EpisodeStats], key: str, clock: str = "sim") -> dict[str, Any]:
    """``{"value", "ci95", "n"}`` of one of :data:`TIME_KEYS` in ``sim`` or ``wall`` seconds."""
    if clock not in ("sim", "wall"):
        raise ValueError(f"clock must be 'sim' or 'wall', got {clock!r}")
    trials = list(trials)
    seconds = [t.sim_seconds if clock == "sim" else t.wall_seconds for t in trials]
    grasps = [float(t.grasp_successes) for t in trials]
    if key == "grasps_per_hour":
        value = 3600.0 * sum(grasps) / sum(seconds) if sum(seconds) > 0 else None
        ci = ratio_interval(grasps, seconds, scale=3600.0)
    elif key == "seconds_per_object":
        value = sum(seconds) / sum(grasps) if sum(grasps) > 0 else None
        ci = ratio_interval(seconds, grasps)
    else:
        raise ValueError(f"unknown time aggregate {key!r}; expected one of {TIME_KEYS}")
    return _stat(value, ci, len(trials))


def figure_stat(trials: Sequence[EpisodeStats], key: str) -> dict[str, Any]:
    """``{"value", "ci95", "n"}`` of one of :data:`FIGURE_KEYS` over ``trials``."""
    if key in RATE_KEYS + VPG_RATE_KEYS:
        return rate_stat(trials, key)
    if key in TIME_KEYS:
        return time_stat(trials, key, "sim")
    if key in WALL_KEYS:
        return time_stat(trials, key.removeprefix("wall_"), "wall")
    raise ValueError(f"unknown figure {key!r}; expected one of {FIGURE_KEYS}")
