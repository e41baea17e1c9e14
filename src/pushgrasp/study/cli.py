"""``pushgrasp compare`` and ``pushgrasp study``: the one study runner's commands (:mod:`pushgrasp.study.compare`).
``compare`` trains and evaluates any agents under one protocol; ``study`` is the paper's study
(:mod:`pushgrasp.study.paper`): every evaluation, value probes, a store, and the paper's tables from it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pushgrasp.checks import add_overrides_argument, config_from_args, positive_int_arg, seed_arg
from pushgrasp.distributed.runtime import RayNotInstalledError, RayOptions
from pushgrasp.evaluation.cli import PROTOCOL_CHOICES, add_ray_arguments, check_outputs, ray_options

__all__ = ["add_compare_parser", "add_study_parser", "cmd_compare", "cmd_study"]

DEFAULT_STORE = Path("docs/results/sim3/study")
"""Where ``pushgrasp study`` keeps its units (the repository's stored study, on today's simulator; the earlier
simulator's units are in ``docs/results/sim2/``)."""
DEFAULT_TABLES = Path("docs/results/sim3")
DEFAULT_WORK = Path("runs/study")
"""Where ``pushgrasp study`` trains and evaluates (checkpoints with their replay: large, not kept)."""


def _comma_list(text: str, item, what: str, example: str) -> tuple:
    """``text`` split at commas, each part through ``item`` (``ValueError``: not one), distinct and non-empty;
    ``ArgumentTypeError`` naming ``what`` and an ``example`` otherwise."""
    try:
        parts = tuple(item(part.strip()) for part in text.split(",") if part.strip())
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected comma-separated {what} like {example}: {error}") from None
    if not parts or len(set(parts)) != len(parts):
        raise argparse.ArgumentTypeError(
            f"expected distinct comma-separated {what} like {example}, got {text!r}"
        )
    return parts


def _seed(text: str) -> int:
    seed = int(text)
    if seed < 0:
        raise ValueError(f"a seed must be >= 0, got {seed}")
    return seed


def _seed_list(text: str) -> tuple[int, ...]:
    return _comma_list(text, _seed, "seeds >= 0", "1,2")


def add_compare_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``pushgrasp compare``."""
    parser = subparsers.add_parser(
        "compare",
        help="train several agents on the same budget and seeds, evaluate them on the same scenes, "
        "tabulate (Tables 4 and 5) and plot",
        description="For each agent and seed: train into OUT/runs/<agent>-s<seed> (reused when it has the "
        "iterations, resumed when shorter), evaluate under one protocol and evaluation seed into "
        "OUT/results/, then write OUT/compare.md, OUT/compare.json and OUT/plots/. Running it again reuses "
        "everything; a killed compare continues where it stopped.",
    )
    parser.add_argument("--agents", help="comma-separated agent names, e.g. medqn,vpg,grasp-only,heuristic")
    parser.add_argument("--iterations", type=positive_int_arg, help="training iterations of every run")
    parser.add_argument(
        "--seeds", type=_seed_list, default=(1,), help="comma-separated training seeds (default 1)"
    )
    parser.add_argument("--protocol", default="clutter", choices=PROTOCOL_CHOICES)
    parser.add_argument("--out", type=Path, help="output directory")
    parser.add_argument(
        "--preset", default="fast", help="training preset (paper, cpu, fast) or a config .json"
    )
    add_overrides_argument(
        parser, "training config overrides shared by every run (see pushgrasp train --list-keys)"
    )
    parser.add_argument(
        "--trials", type=positive_int_arg, help="evaluation trials (cases: runs per case file)"
    )
    parser.add_argument(
        "--objects", type=positive_int_arg, help="objects per evaluation scene (clutter, structure)"
    )
    parser.add_argument(
        "--max-actions", type=positive_int_arg, help="actions per evaluation trial (default 30)"
    )
    parser.add_argument(
        "--eval-seed", type=seed_arg, default=0, help="evaluation seed: the same scenes for all"
    )
    parser.add_argument("--cases", type=Path, metavar="DIR", help="cases: directory of VPG test-case files")
    parser.add_argument("--mesh-dir", type=Path, help="cases: directory with the meshes the case files name")
    parser.add_argument("--device", default="cpu", help="torch device of the learned agents' evaluation")
    parser.add_argument(
        "--repeat-radius",
        type=float,
        default=0.02,
        help="learned agents skip actions within this many metres of those already tried on an unchanged "
        "scene (default 0.02; 0: plain argmax)",
    )
    parser.add_argument(
        "--window",
        type=positive_int_arg,
        default=200,
        help="rolling window in grasps (VPG: 200); Table 5 counts a level once the window is full",
    )
    parser.add_argument(
        "--jobs",
        type=positive_int_arg,
        default=1,
        help="jobs at a time in local processes, without Ray (default 1: one after another in this process)",
    )
    add_ray_arguments(parser, "jobs (a run with its evaluation, or a rule agent's evaluation)")
    parser.add_argument(
        "--cpus-per-run",
        type=positive_int_arg,
        default=1,
        help="with --workers: CPUs Ray reserves per job (set training.torch_threads to match; default 1)",
    )
    parser.add_argument("--list-agents", action="store_true", help="print every agent by name and exit")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    parser.set_defaults(handler=cmd_compare)
    return parser


def cmd_compare(args: argparse.Namespace) -> int:
    from pushgrasp.agents.registry import describe_agents, parse_agent_list

    if args.list_agents:
        print(describe_agents())
        return 0
    missing = [
        flag
        for flag, value in (("--agents", args.agents), ("--iterations", args.iterations), ("--out", args.out))
        if value is None
    ]
    if missing:
        raise SystemExit(f"pushgrasp compare: {', '.join(missing)} required")
    check_outputs("compare", (args.out, "--out", True))

    from pushgrasp.runs.directory import ResumeError, RunLockedError
    from pushgrasp.study.compare import CompareConfig, compare

    try:
        config = config_from_args(
            CompareConfig,
            args,
            agents=parse_agent_list(args.agents),
            seeds=tuple(args.seeds),
            overrides=tuple(args.overrides),
            cases_dir=args.cases,
            progress=not args.no_progress,
        )
        result = compare(config, ray=ray_options(args, "compare", args.cpus_per_run), jobs=args.jobs)
    except (
        ValueError, RunLockedError, ResumeError, FileExistsError, RayNotInstalledError, RuntimeError
    ) as error:  # fmt: skip
        raise SystemExit(f"pushgrasp compare: {error}") from error
    print(result.markdown)
    print(f"\ntable written to {result.table_path}")
    return 0


def _trunk_list(text: str) -> tuple[str, ...]:
    from pushgrasp.models.trunks import TRUNKS

    def trunk(name: str) -> str:
        if name not in TRUNKS:
            raise ValueError(f"unknown {name!r}; the trunks are {', '.join(TRUNKS)}")
        return name

    return _comma_list(text, trunk, "trunks", "densenet121,fast")


def add_study_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``pushgrasp study``."""
    parser = subparsers.add_parser(
        "study",
        help="the paper's study: agents x seeds trained on one budget, every evaluation, value probes, a store "
        "of units, and the paper's tables from it",
        description="Train each learned agent per seed (rule agents: evaluate once), evaluate the final "
        "checkpoint under VPG's tests, clutter, arrangements, tight packs, structures, single objects and "
        "the transfer looks, probe its values, keep the unit in --store, then write the paper's tables from "
        "every stored unit. A unit stored whole is skipped; a killed study continues where it stopped.",
    )
    parser.add_argument("--agents", help="comma-separated agent names (pushgrasp compare --list-agents)")
    parser.add_argument("--seeds", type=_seed_list, default=(1, 2, 3), help="training seeds (default 1,2,3)")
    parser.add_argument(
        "--trunks",
        type=_trunk_list,
        help="Table 2's units instead: the learned agents with each of these trunks, evaluated on single only",
    )
    parser.add_argument(
        "--iterations", type=positive_int_arg, help="training budget (default 4000, or 500 with --trunks)"
    )
    parser.add_argument(
        "--jobs", type=positive_int_arg, default=2, help="units at a time, one CPU each (default 2)"
    )
    parser.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="run the units as --jobs Ray actors on this cluster (auto, or HOST:PORT of `ray start --head`); "
        "its nodes must share the work and store directories",
    )
    parser.add_argument("--work-dir", type=Path, default=DEFAULT_WORK, help="runs and results (large)")
    parser.add_argument("--store", type=Path, default=DEFAULT_STORE, help="where finished units are kept")
    parser.add_argument("--tables-out", type=Path, default=DEFAULT_TABLES, help="where the tables go")
    parser.add_argument("--tables-only", action="store_true", help="only rebuild the tables from --store")
    parser.set_defaults(handler=cmd_study)
    return parser


def cmd_study(args: argparse.Namespace) -> int:
    from pushgrasp.agents.registry import parse_agent_list
    from pushgrasp.study.plan import CompareError, JobsFailed

    if args.tables_only and args.trunks is not None:
        raise SystemExit(
            "pushgrasp study: --trunks plans units to train; --tables-only builds every table from the store "
            "(drop one)"
        )
    check_outputs("study", (args.tables_out, "--tables-out", True))
    failed = False
    if not args.tables_only:
        if args.agents is None:
            raise SystemExit("pushgrasp study: give --agents (or --tables-only)")
        check_outputs("study", (args.work_dir, "--work-dir", True), (args.store, "--store", True))
        from pushgrasp.study.compare import compare
        from pushgrasp.study.paper import study_config

        try:
            config = study_config(
                parse_agent_list(args.agents),
                args.seeds,
                args.store,
                args.work_dir,
                args.trunks,
                args.iterations,
            )
            ray = (
                None if args.ray_address is None else RayOptions(workers=args.jobs, address=args.ray_address)
            )
            compare(config, ray=ray, jobs=args.jobs)
        except JobsFailed as error:
            print(f"pushgrasp study: {error}", file=sys.stderr)
            failed = True  # the others are stored: tabulate them
        except CompareError as error:
            raise SystemExit(f"pushgrasp study: {error}") from error
        except (ValueError, RayNotInstalledError, RuntimeError) as error:
            raise SystemExit(f"pushgrasp study: {error}") from error
    from pushgrasp.study.tables import write_tables

    for path in write_tables(args.store, args.tables_out):
        print(path)
    return 1 if failed else 0
