"""pushgrasp.checks.config_from_args: a command's options into its config by field name."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import pytest

from pushgrasp.checks import config_from_args
from pushgrasp.cli import build_parser
from pushgrasp.evaluation.demo import DemoConfig
from pushgrasp.evaluation.evaluate import EvaluationConfig
from pushgrasp.study.compare import CompareConfig


@dataclasses.dataclass(frozen=True)
class Settings:
    out: str | None = None
    trials: int = 5
    progress: bool = True


def test_fields_by_name_paths_as_text_and_given_over_them() -> None:
    args = argparse.Namespace(out=Path("a/b.json"), trials=3, progress=True, handler=print, no_progress=True)
    assert config_from_args(Settings, args, progress=False) == Settings(
        out="a/b.json", trials=3, progress=False
    )
    assert config_from_args(Settings, args, out=Path("c")).out == "c"  # a given path becomes text too
    # an option it lacks keeps the default
    assert config_from_args(Settings, argparse.Namespace()) == Settings()
    with pytest.raises(TypeError):
        config_from_args(Settings, args, colour="red")  # given names a field the config lacks


@pytest.mark.parametrize(
    ("argv", "config", "given"),
    [
        (["evaluate", "--agent", "heuristic"], EvaluationConfig, {"cases_dir", "progress"}),
        (["demo"], DemoConfig, {"progress"}),
        (
            ["compare", "--agents", "dqn", "--iterations", "1", "--out", "x"],
            CompareConfig,
            {"cases_dir", "progress"},
        ),
    ],
)
def test_each_command_option_meets_its_config_field(argv: list[str], config: type, given: set[str]) -> None:
    """What a command sets by name and what it gives by hand cover the fields it meant to set: an option
    renamed on one side only would leave its field at the default without a word."""
    options = set(vars(build_parser().parse_args(argv)))
    fields = {f.name for f in dataclasses.fields(config)}
    by_name = options & fields
    assert not by_name & given
    expected = {
        EvaluationConfig: fields,
        DemoConfig: fields,
        # compare's evaluations, probe, store, trunks and rule runs come from `pushgrasp study`, not its options
        CompareConfig: fields - {"evaluations", "probe", "store", "trunks", "rule_runs"},
    }[config]
    assert by_name | given == expected
