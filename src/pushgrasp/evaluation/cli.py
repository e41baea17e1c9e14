"""``pushgrasp evaluate`` and ``pushgrasp plot``: subcommand parsers and handlers."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

PROTOCOL_CHOICES = ("single", "clutter", "structure", "cases")


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _seed(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a seed >= 0, got {text!r}")
    return value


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
        "--checkpoint", type=Path, help="checkpoint dir, run dir or agent .pt file (acts greedily)"
    )
    who.add_argument("--agent", choices=["heuristic", "random"], help="a non-learning agent by name")
    parser.add_argument("--protocol", required=True, choices=PROTOCOL_CHOICES)
    parser.add_argument(
        "--trials",
        type=_positive_int,
        help="trials (cases: runs per case file); default single 48, clutter 20, structure 20, cases 1",
    )
    parser.add_argument(
        "--objects", type=_positive_int, help="objects per scene for clutter/structure (default 10)"
    )
    parser.add_argument(
        "--seed", type=_seed, default=0, help="scenes depend on this and the trial index only"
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
        "--max-actions", type=_positive_int, help="actions per trial (default 3 single, else 30)"
    )
    parser.add_argument(
        "--heightmap",
        choices=["ortho", "camera", "rig"],
        help="heightmap source (default: the checkpoint's, else ortho)",
    )
    parser.add_argument("--device", default="cpu", help="torch device for a checkpoint's network")
    parser.add_argument(
        "--torch-threads", type=_positive_int, help="torch CPU threads for a checkpoint (default: torch's)"
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(handler=cmd_evaluate)
    return parser


def cmd_evaluate(args: argparse.Namespace) -> int:
    from pushgrasp.evaluation.evaluate import EvaluationConfig, evaluate
    from pushgrasp.evaluation.report import markdown_table, write_json_atomic

    config = EvaluationConfig(
        protocol=args.protocol,
        agent=args.agent,
        checkpoint=None if args.checkpoint is None else str(args.checkpoint),
        trials=args.trials,
        objects=args.objects,
        seed=args.seed,
        object_set=args.object_set,
        max_actions=args.max_actions,
        cases_dir=None if args.cases is None else str(args.cases),
        mesh_dir=None if args.mesh_dir is None else str(args.mesh_dir),
        robot=args.robot,
        resolution=args.resolution,
        heightmap=args.heightmap,
        device=args.device,
        torch_threads=args.torch_threads,
        save_pictures=None if args.save_pictures is None else str(args.save_pictures),
        progress=not args.no_progress,
    )
    try:
        result = evaluate(config)
    except (ValueError, KeyError, FileNotFoundError) as error:
        raise SystemExit(f"pushgrasp evaluate: {error}") from error
    print(markdown_table(result))
    if args.out is not None:
        write_json_atomic(args.out, result)
        print(f"\nresult written to {args.out}")
    if args.save_pictures is not None:
        print(f"pictures written to {args.save_pictures}")
    return 0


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
        "--window", type=_positive_int, default=200, help="rolling window in grasps (VPG: 200)"
    )
    parser.set_defaults(handler=cmd_plot)
    return parser


def cmd_plot(args: argparse.Namespace) -> int:
    from pushgrasp.evaluation import plots

    if not args.runs and not args.results:
        raise SystemExit("pushgrasp plot: give at least one RUN_DIR or --results JSON")
    if args.labels and len(args.labels) != len(args.runs):
        raise SystemExit(f"pushgrasp plot: {len(args.labels)} labels for {len(args.runs)} runs")
    try:
        written = plots.plot_all(args.runs, args.results, args.out, labels=args.labels, window=args.window)
    except (ValueError, FileNotFoundError) as error:
        raise SystemExit(f"pushgrasp plot: {error}") from error
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":  # pragma: no cover - the package's main CLI registers these
    root = argparse.ArgumentParser(prog="pushgrasp")
    sub = root.add_subparsers(dest="command", required=True)
    add_evaluate_parser(sub)
    add_plot_parser(sub)
    namespace = root.parse_args()
    sys.exit(namespace.handler(namespace))
