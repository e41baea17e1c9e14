"""``pushgrasp evaluate``, ``plot``, ``demo`` and ``export``: subcommand parsers and handlers, and the output and
Ray arguments the other commands share (``diagnose``: :mod:`~pushgrasp.evaluation.diagnose`; ``compare`` and
``study``: :mod:`pushgrasp.study.cli`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pushgrasp.checks import config_from_args, positive_int_arg, seed_arg
from pushgrasp.distributed.runtime import RayNotInstalledError, RayOptions
from pushgrasp.evaluation.protocols import PROTOCOLS
from pushgrasp.io import check_writable
from pushgrasp.numerics import add_precision_argument
from pushgrasp.perception.action_masks import ACTION_MASKS
from pushgrasp.perception.depth_filter import DEPTH_FILTERS
from pushgrasp.sim.appearance import APPEARANCES, HELD_OUT, NOMINAL, TRAINING
from pushgrasp.sim.workcell import HEIGHTMAP_SOURCES

PROTOCOL_CHOICES = tuple(PROTOCOLS)


def check_outputs(command: str, *outputs: tuple[Path | None, str, bool]) -> None:
    """``SystemExit("pushgrasp COMMAND: ...")`` unless every output ``(path, flag, is a directory)`` given
    (``path`` not ``None``) can be written: checked before the work, so none of it is lost at the end."""
    for path, flag, directory in outputs:
        if path is not None:
            try:
                check_writable(path, flag, directory=directory)
            except ValueError as error:
                raise SystemExit(f"pushgrasp {command}: {error}") from error


def add_ray_arguments(parser: argparse.ArgumentParser, what: str) -> None:
    """``--workers`` and ``--ray-address``: spread ``what`` over Ray actors (``pip install -e '.[ray]'``)."""
    parser.add_argument(
        "--workers",
        type=positive_int_arg,
        default=1,
        help=f"run the {what} on this many Ray actors, one CPU each (default 1: serially, without Ray)",
    )
    parser.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="join this Ray cluster (auto, or HOST:PORT of `ray start --head`) instead of starting a local one",
    )


def ray_options(args: argparse.Namespace, command: str, cpus: int | None = None) -> RayOptions | None:
    """The Ray options ``--workers`` / ``--ray-address`` ask for, ``cpus`` per worker (default 1); ``None``:
    serial. ``SystemExit`` for a CPU count given without them."""
    if args.workers == 1 and args.ray_address is None:
        if getattr(args, "cpus_per_run", 1) != 1:
            raise SystemExit(f"pushgrasp {command}: --cpus-per-run needs --workers N (or --ray-address)")
        return None
    return RayOptions(workers=args.workers, address=args.ray_address, cpus_per_worker=cpus or 1)


def add_evaluate_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``pushgrasp evaluate``."""
    parser = subparsers.add_parser(
        "evaluate",
        help="evaluate an agent under a protocol (Tables 2-4, VPG's test cases); JSON + Markdown table",
        description="Run an agent through every trial of an evaluation protocol. The same --seed gives every "
        "agent the same scenes. Prints a Markdown table; --out writes the result JSON atomically.",
    )
    who = parser.add_mutually_exclusive_group(required=True)
    who.add_argument(
        "--checkpoint",
        type=Path,
        help="default (the shipped model), a pretrained .pt (pushgrasp export), a checkpoint dir, a run dir "
        "or an agent .pt file (acts greedily)",
    )
    who.add_argument(
        "--agent", help="a rule agent by name (heuristic, random); a learned one is evaluated by --checkpoint"
    )
    parser.add_argument(
        "--protocol", default="clutter", choices=PROTOCOL_CHOICES,
        help="what to evaluate on (default clutter: the paper's Table 4 and pushgrasp compare's default)",
    )  # fmt: skip
    parser.add_argument(
        "--trials",
        type=positive_int_arg,
        help="trials (cases: runs per case file); default single 48, clutter 20, structure 20, cases 1",
    )
    parser.add_argument(
        "--objects", type=positive_int_arg, help="objects per scene for clutter/structure (default 10)"
    )
    parser.add_argument(
        "--seed", type=seed_arg, default=0, help="scenes depend on this and the trial index only"
    )
    parser.add_argument("--out", type=Path, help="write the result JSON here (atomically)")
    parser.add_argument(
        "--save-pictures", type=Path, metavar="DIR", help="GIFs (and Q-map PNGs) of first trials"
    )
    parser.add_argument(
        "--robot",
        help="robot by name: floating or ur5 (default: the checkpoint's training robot, else floating)",
    )
    parser.add_argument(
        "--resolution", type=float, help="heightmap cell in metres (default: the checkpoint's, else 0.002)"
    )
    parser.add_argument("--cases", type=Path, metavar="DIR", help="cases: directory of VPG test-case files")
    parser.add_argument("--mesh-dir", type=Path, help="cases: directory with the meshes the case files name")
    parser.add_argument(
        "--object-set", help="object set (default: unknown-test for single and clutter, blocks for structure)"
    )
    parser.add_argument(
        "--max-actions", type=positive_int_arg, help="actions per trial (default 3 single, else 30)"
    )
    parser.add_argument("--heightmap", choices=HEIGHTMAP_SOURCES,
                        help="heightmap source (default: the checkpoint's, else ortho)")  # fmt: skip
    parser.add_argument("--appearance", choices=tuple(APPEARANCES), default=NOMINAL,
                        help=f"the cell's look and physics: none (the simulator's own, default), {' or '.join(TRAINING)} (training's draws), or one "
                        f"held out of training: {', '.join(HELD_OUT)}; the result's protocol reads PROTOCOL@APPEARANCE")  # fmt: skip
    parser.add_argument("--depth-filter", choices=DEPTH_FILTERS,
                        help="what each observation's depth goes through (default: the checkpoint's, else none)")  # fmt: skip
    parser.add_argument("--device", default="cpu", help="torch device for a checkpoint's network")
    parser.add_argument(
        "--torch-threads", type=positive_int_arg, help="torch CPU threads for a checkpoint (default: torch's)"
    )
    parser.add_argument(
        "--repeat-radius",
        type=float,
        default=0.02,
        help="a checkpoint skips actions within this many metres of those already tried on an unchanged "
        "scene (default 0.02; 0: plain argmax)",
    )
    parser.add_argument(
        "--action-mask",
        choices=ACTION_MASKS,
        help="a checkpoint's action set: none (every pixel) or occupied (grasps on objects, pushes near "
        "them); default: the one it was trained with",
    )
    add_precision_argument(parser)
    parser.add_argument(
        "--vpg-logs",
        type=Path,
        metavar="DIR",
        help="also write the trials in VPG's session layout (DIR/transitions/*.log.txt), which VPG's "
        "evaluate.py and plot.py read",
    )
    add_ray_arguments(parser, "trials")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(handler=cmd_evaluate)
    return parser


def cmd_evaluate(args: argparse.Namespace) -> int:
    from pushgrasp.evaluation.evaluate import EvaluationConfig, evaluate
    from pushgrasp.evaluation.report import markdown_table
    from pushgrasp.io import atomic_write_json

    _check_agent_arguments(args)
    check_outputs(
        "evaluate",
        (args.out, "--out", False),
        (args.save_pictures, "--save-pictures", True),
        (args.vpg_logs, "--vpg-logs", True),
    )
    config = config_from_args(EvaluationConfig, args, cases_dir=args.cases, progress=not args.no_progress)
    try:
        # an actor runs --torch-threads threads: Ray reserves that many CPUs for it
        result = evaluate(config, ray=ray_options(args, "evaluate", args.torch_threads))
    except (ValueError, KeyError, FileNotFoundError, RayNotInstalledError, RuntimeError) as error:
        raise SystemExit(f"pushgrasp evaluate: {error}") from error
    print(markdown_table(result))
    if args.out is not None:
        try:
            atomic_write_json(args.out, result, allow_nan=False)
        except OSError as error:  # checked above, but the disk may still be full or read-only
            raise SystemExit(f"pushgrasp evaluate: cannot write --out {str(args.out)!r}: {error}") from error
        print(f"\nresult written to {args.out}")
    if args.save_pictures is not None:
        print(f"pictures written to {args.save_pictures}")
    if args.vpg_logs is not None:
        from pushgrasp.evaluation.evaluate import vpg_session_parts
        from pushgrasp.evaluation.report import trial_stats
        from pushgrasp.runs.vpg_session import evaluate_py_cannot_read, read_vpg_session

        sessions = vpg_session_parts([trial_stats(t) for t in result["trials"]])
        where = [str(args.vpg_logs / name / "transitions") for name in sessions]
        shown = where[0] if len(where) == 1 else f"{len(where)} sessions: {where[0]} … {where[-1]}"
        print(f"VPG's session logs written to {shown}")
        why = [evaluate_py_cannot_read(read_vpg_session(args.vpg_logs / name)) for name in sessions]
        if any(why):
            print(
                f"note: VPG's evaluate.py cannot read {sum(map(bool, why))} of these sessions "
                f"({next(w for w in why if w)}; np.loadtxt squeezes a one-line log, VPG's own included): "
                "evaluate with --trials 2 or more for it; pushgrasp reads them all"
            )
    return 0


def _check_agent_arguments(args: argparse.Namespace) -> None:
    """``--agent`` must name a rule agent of the registry; ``--checkpoint`` must not be a rule agent's run."""
    if args.agent is not None:
        from pushgrasp.agents.registry import RULE, get_agent

        try:
            spec = get_agent(args.agent)
        except ValueError as error:
            raise SystemExit(f"pushgrasp evaluate: {error}") from error
        if spec.kind != RULE:
            raise SystemExit(
                f"pushgrasp evaluate: agent {args.agent!r} learns; train it (pushgrasp train --agent "
                f"{args.agent} --run-dir DIR) and evaluate that run with --checkpoint DIR"
            )
    elif args.checkpoint is not None and args.checkpoint.is_dir():
        from pushgrasp.config.schema import ConfigError
        from pushgrasp.runs.directory import read_rule_run

        for run_dir in (args.checkpoint, args.checkpoint.parent, args.checkpoint.parent.parent):
            try:
                rule = read_rule_run(run_dir)
            except ConfigError:
                rule = None
            if rule is not None:
                raise SystemExit(
                    f"pushgrasp evaluate: {str(args.checkpoint)!r} is a run of the rule agent {rule.agent!r}, "
                    f"which has no network; evaluate it with --agent {rule.agent}"
                )


def add_plot_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``pushgrasp plot``."""
    parser = subparsers.add_parser(
        "plot",
        help="plot training runs (Figures 6, 10, 11; Table 5) and evaluation results (Figure 12)",
        description="Save PNGs from training run directories (their per-iteration CSV log) and from "
        "evaluation result JSONs, plus Markdown tables (table5.md, tables.md).",
    )
    parser.add_argument(
        "runs", nargs="*", type=Path, metavar="RUN_DIR", help="training run directories (or CSVs)"
    )
    parser.add_argument(
        "--results", nargs="+", type=Path, default=[], metavar="JSON", help="evaluation results"
    )
    parser.add_argument(
        "--labels", nargs="+", help="legend labels for the runs, in order (default: directory names)"
    )
    parser.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="directory for the PNGs and tables"
    )
    parser.add_argument(
        "--window",
        type=positive_int_arg,
        default=200,
        help="rolling window in grasps (VPG: 200); Table 5 counts a level once the window is full",
    )
    parser.set_defaults(handler=cmd_plot)
    return parser


def cmd_plot(args: argparse.Namespace) -> int:
    from pushgrasp.evaluation import plots

    if not args.runs and not args.results:
        raise SystemExit("pushgrasp plot: give at least one RUN_DIR or --results JSON")
    if args.labels and len(args.labels) != len(args.runs):
        raise SystemExit(f"pushgrasp plot: {len(args.labels)} labels for {len(args.runs)} runs")
    check_outputs("plot", (args.out, "--out", True))
    try:
        written = plots.plot_all(args.runs, args.results, args.out, labels=args.labels, window=args.window)
    except (ValueError, FileNotFoundError) as error:
        raise SystemExit(f"pushgrasp plot: {error}") from error
    for path in written:
        print(path)
    return 0


def add_demo_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``pushgrasp demo``."""
    parser = subparsers.add_parser(
        "demo",
        help="the shipped model clears a random 10-object table; metrics table, GIF and Q-map pictures",
        description="Load a trained model (default: the one shipped in the package), let it clear random "
        "tables in the simulator, print the metrics table and write an episode GIF, Q-map pictures and the "
        "result JSON to --out.",
    )
    parser.add_argument(
        "--checkpoint", default="default", help="default, a pretrained .pt, a checkpoint or run directory"
    )
    parser.add_argument("--out", type=Path, default=Path("pushgrasp-demo"), help="output folder")
    parser.add_argument("--tables", type=positive_int_arg, default=1, help="tables to clear (default 1)")
    parser.add_argument("--objects", type=positive_int_arg, default=10, help="objects per table (1-30)")
    parser.add_argument("--object-set", help="object set (default: the model's training set, blocks)")
    parser.add_argument("--max-actions", type=positive_int_arg, default=30, help="actions per table")
    parser.add_argument("--seed", type=seed_arg, default=0, help="scene seed (clutter protocol's scenes)")
    parser.add_argument("--torch-threads", type=positive_int_arg, help="torch CPU threads (default: torch's)")
    add_precision_argument(parser)
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(handler=cmd_demo)
    return parser


def cmd_demo(args: argparse.Namespace) -> int:
    from pushgrasp.evaluation.demo import DemoConfig, run_demo
    from pushgrasp.evaluation.report import markdown_table

    check_outputs("demo", (args.out, "--out", True))
    try:
        config = config_from_args(DemoConfig, args, progress=not args.no_progress)
        demo = run_demo(config)
    except (ValueError, KeyError, FileNotFoundError) as error:
        raise SystemExit(f"pushgrasp demo: {error}") from error
    for number, trial in enumerate(demo.result["trials"], start=1):
        print(
            f"table {number}: {trial['objects']} objects, {trial['actions']} actions "
            f"({trial['grasp_successes']}/{trial['grasp_attempts']} grasps, {trial['pushes']} pushes), "
            f"{'cleared' if trial['cleared'] else 'not cleared'}"
        )
    print()
    print(markdown_table(demo.result))
    print()
    print(f"episode GIF: {', '.join(str(p) for p in demo.gifs)}")
    print(f"Q-map pictures: {len(demo.qmaps)} in {args.out / 'qmaps'}")
    print(f"result: {demo.result_path}")
    return 0


def add_export_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``pushgrasp export``."""
    parser = subparsers.add_parser(
        "export",
        help="write a training checkpoint's network as a small pretrained file (config embedded)",
        description="Write the online network of a training checkpoint (or a run's newest) with its config "
        "and provenance as one file that --checkpoint accepts everywhere.",
    )
    parser.add_argument("--checkpoint", type=Path, required=True, help="checkpoint or run directory")
    parser.add_argument("--out", type=Path, required=True, help="the pretrained .pt file to write")
    parser.add_argument(
        "--dtype", default="float32", help="weight storage: float32, or float16 / bfloat16 for half the size"
    )
    parser.add_argument("--command", dest="train_command", help="the training command, for the provenance")
    parser.add_argument(
        "--depth-filter",
        choices=DEPTH_FILTERS,
        help="the depth filter the model is deployed with (evaluate and real run apply it); "
        "default: the one it was trained with",
    )
    parser.set_defaults(handler=cmd_export)
    return parser


def _is_pretrained_file(path: Path) -> bool:
    from pushgrasp.agents.pretrained import is_pretrained
    from pushgrasp.runs.loading import load_torch_file

    try:
        return bool(is_pretrained(load_torch_file(path)))
    except (OSError, ValueError):
        return False


def cmd_export(args: argparse.Namespace) -> int:
    from pushgrasp.runs.loading import export_pretrained

    if not args.checkpoint.is_dir():
        from pushgrasp.agents.pretrained import PRETRAINED, pretrained_path

        name = str(args.checkpoint)
        if name in PRETRAINED or (args.checkpoint.is_file() and _is_pretrained_file(args.checkpoint)):
            where = (
                pretrained_path(name)
                if name in PRETRAINED and not args.checkpoint.exists()
                else args.checkpoint
            )
            raise SystemExit(
                f"pushgrasp export: {name!r} is already an exported model ({str(where)!r}); export writes one "
                "from a training run: pass its run or checkpoint directory"
            )
        what = "does not exist" if not args.checkpoint.exists() else "is a file, not a directory"
        raise SystemExit(
            f"pushgrasp export: checkpoint {name!r} {what}; export takes a training run or checkpoint directory"
        )
    check_outputs("export", (args.out, "--out", False))
    try:
        path = export_pretrained(
            args.checkpoint,
            args.out,
            dtype=args.dtype,
            command=args.train_command,
            depth_filter=args.depth_filter,
        )
    except ValueError as error:
        raise SystemExit(f"pushgrasp export: {error}") from error
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":  # pragma: no cover - the package's main CLI registers these
    root = argparse.ArgumentParser(prog="pushgrasp")
    sub = root.add_subparsers(dest="command", required=True)
    add_evaluate_parser(sub)
    add_plot_parser(sub)
    add_demo_parser(sub)
    add_export_parser(sub)
    namespace = root.parse_args()
    sys.exit(namespace.handler(namespace))
