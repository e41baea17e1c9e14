"""Exploration schedules: ε (or any scalar) as a function of the step count.

Each schedule is a frozen dataclass with ``value(step) -> float``; ``step`` is whatever the caller counts
(the ME-DQN agent passes the trainer's environment-step count). The paper starts ε at 0.99 and "gradually
reduce[s] it to 0.01"; it does not say how, so both a linear ramp and VPG-style exponential decay
(``max(end, start·factor^step)``) are offered.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import Protocol

__all__ = [
    "SCHEDULES",
    "ConstantSchedule",
    "ExponentialSchedule",
    "LinearSchedule",
    "Schedule",
    "make_schedule",
]

SCHEDULES = ("constant", "linear", "exponential")


class Schedule(Protocol):
    def value(self, step: int) -> float: ...


def _check_step(step: int) -> int:
    try:
        if isinstance(step, bool):
            raise TypeError
        step = operator.index(step)  # ints and numpy integers, not floats
    except TypeError:
        raise ValueError(f"step must be an integer >= 0, got {step!r}") from None
    if step < 0:
        raise ValueError(f"step must be an integer >= 0, got {step}")
    return step


def _check_unit(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and 0.0 <= value <= 1.0):
        raise ValueError(f"{name} must lie in [0, 1], got {value!r}")


@dataclass(frozen=True)
class ConstantSchedule:
    """The same value at every step."""

    constant: float

    def __post_init__(self) -> None:
        _check_unit("constant", self.constant)

    def value(self, step: int) -> float:
        _check_step(step)
        return float(self.constant)


@dataclass(frozen=True)
class LinearSchedule:
    """``start`` at step 0, linearly to ``end`` at step ``steps``, then ``end`` (either direction)."""

    start: float = 0.99
    end: float = 0.01
    steps: int = 2000
    """Steps over which the value ramps; 0 gives ``end`` from step 0."""

    def __post_init__(self) -> None:
        _check_unit("start", self.start)
        _check_unit("end", self.end)
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 0:
            raise ValueError(f"steps must be an integer >= 0, got {self.steps!r}")

    def value(self, step: int) -> float:
        step = _check_step(step)
        if step >= self.steps:
            return float(self.end)
        return float(self.start + (self.end - self.start) * (step / self.steps))


@dataclass(frozen=True)
class ExponentialSchedule:
    """``max(end, start·factor^step)``: multiply by ``factor`` per step until ``end`` (VPG: 0.5·0.9998^t ≥ 0.1)."""

    start: float = 0.99
    end: float = 0.01
    factor: float = 0.998
    """Per-step multiplier in (0, 1]."""

    def __post_init__(self) -> None:
        _check_unit("start", self.start)
        _check_unit("end", self.end)
        if self.end > self.start:
            raise ValueError(f"end ({self.end}) must not exceed start ({self.start}) for exponential decay")
        if not (isinstance(self.factor, int | float) and 0.0 < self.factor <= 1.0):
            raise ValueError(f"factor must lie in (0, 1], got {self.factor!r}")

    @classmethod
    def over_steps(cls, start: float, end: float, steps: int) -> ExponentialSchedule:
        """The schedule that reaches ``end`` (> 0) after exactly ``steps`` (> 0) steps."""
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
        if not 0.0 < end <= start:
            raise ValueError(f"exponential decay needs 0 < end <= start, got start={start}, end={end}")
        return cls(start=start, end=end, factor=(end / start) ** (1.0 / steps))

    def value(self, step: int) -> float:
        step = _check_step(step)
        return float(max(self.end, self.start * self.factor**step))


def make_schedule(
    kind: str, start: float, end: float, steps: int, factor: float | None = None
) -> ConstantSchedule | LinearSchedule | ExponentialSchedule:
    """Build a schedule by name. ``"exponential"`` uses ``factor`` if given, else reaches ``end`` at ``steps``;
    ``"constant"`` holds ``start``."""
    if kind == "constant":
        return ConstantSchedule(start)
    if kind == "linear":
        return LinearSchedule(start=start, end=end, steps=steps)
    if kind == "exponential":
        if factor is not None:
            return ExponentialSchedule(start=start, end=end, factor=factor)
        return ExponentialSchedule.over_steps(start, end, steps)
    raise ValueError(f"schedule kind must be one of {SCHEDULES}, got {kind!r}")
