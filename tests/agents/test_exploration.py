"""Exploration schedules: endpoints, monotonicity, exponential factors, validation."""

from __future__ import annotations

import numpy as np
import pytest

from pushgrasp.agents.exploration import (
    ConstantSchedule,
    ExponentialSchedule,
    LinearSchedule,
    make_schedule,
)


def test_linear_endpoints_and_monotone() -> None:
    s = LinearSchedule(start=0.99, end=0.01, steps=100)
    values = [s.value(t) for t in range(150)]
    assert values[0] == 0.99
    assert values[100] == 0.01 and values[149] == 0.01
    assert values[50] == pytest.approx(0.5)
    assert (np.diff(values) <= 0).all()
    assert s.value(np.int64(10)) == s.value(10)


def test_linear_zero_steps_and_rising() -> None:
    assert LinearSchedule(0.9, 0.1, steps=0).value(0) == 0.1
    rising = LinearSchedule(0.0, 1.0, steps=10)
    assert rising.value(5) == pytest.approx(0.5) and rising.value(10) == 1.0


def test_exponential_factor_and_clamp() -> None:
    s = ExponentialSchedule(start=0.5, end=0.1, factor=0.9998)  # VPG's schedule
    assert s.value(0) == 0.5
    assert s.value(1000) == pytest.approx(0.5 * 0.9998**1000)
    assert s.value(100_000) == 0.1
    values = [s.value(t) for t in range(0, 20_000, 100)]
    assert (np.diff(values) <= 0).all()


def test_exponential_over_steps_reaches_end() -> None:
    s = ExponentialSchedule.over_steps(0.99, 0.01, 500)
    assert s.value(0) == 0.99
    assert s.value(499) > 0.01
    assert s.value(500) == pytest.approx(0.01, rel=1e-9)
    assert s.value(10_000) == 0.01


def test_make_schedule() -> None:
    assert make_schedule("linear", 0.99, 0.01, 10) == LinearSchedule(0.99, 0.01, 10)
    assert make_schedule("exponential", 0.99, 0.01, 10, factor=0.5) == ExponentialSchedule(0.99, 0.01, 0.5)
    assert make_schedule("exponential", 0.99, 0.01, 10).value(10) == pytest.approx(0.01)
    assert make_schedule("constant", 0.3, 0.0, 0).value(123) == 0.3
    assert ConstantSchedule(0.2).value(0) == 0.2


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: LinearSchedule(start=1.5), "start"),
        (lambda: LinearSchedule(end=-0.1), "end"),
        (lambda: LinearSchedule(steps=-1), "steps"),
        (lambda: ExponentialSchedule(factor=0.0), "factor"),
        (lambda: ExponentialSchedule(factor=1.1), "factor"),
        (lambda: ExponentialSchedule(start=0.1, end=0.5), "end"),
        (lambda: ExponentialSchedule.over_steps(0.99, 0.0, 10), "end"),
        (lambda: ExponentialSchedule.over_steps(0.99, 0.01, 0), "steps"),
        (lambda: make_schedule("cosine", 0.9, 0.1, 10), "kind"),
        (lambda: ConstantSchedule(2.0), "constant"),
    ],
)
def test_bad_values_raise(factory, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        factory()


@pytest.mark.parametrize("step", [-1, 1.5, True])
def test_bad_step_raises(step) -> None:
    with pytest.raises(ValueError, match="step"):
        LinearSchedule().value(step)
