"""The ``pushgrasp`` command line: ``pushgrasp run`` runs a policy in the simulated work cell."""

from __future__ import annotations

import argparse
import json
import sys
from functools import partial
from pathlib import Path

from tqdm import tqdm

from pushgrasp.agents import POLICIES
from pushgrasp.agents.rollout import EpisodeStats, summarize
from pushgrasp.checks import positive_int_arg
from pushgrasp.io import check_writable
from pushgrasp.sim.objects import OBJECT_SETS
from pushgrasp.sim.robots import ROBOTS
from pushgrasp.sim.workcell import DROP_SCENES, HEIGHTMAP_SOURCES


def _object_count(text: str) -> int:
    value = int(text)
    if not 1 <= value <= 30:
        raise argparse.ArgumentTypeError(f"expected 1..30 objects, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pushgrasp", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a policy for a few episodes and print what happened")
    run.add_argument("--policy", default="heuristic", choices=list(POLICIES))
    run.add_argument("--scene", default="random", choices=[*DROP_SCENES, "case"])
    run.add_argument("--objects", type=_object_count, default=10, help="objects per random scene (1–30)")
    run.add_argument("--episodes", type=positive_int_arg, default=3)
    run.add_argument("--robot", default="floating", help=f"robot by name: {', '.join(ROBOTS)}")
    run.add_argument("--object-set", default="blocks", help=f"object set by name ({', '.join(OBJECT_SETS)})")
    run.add_argument("--case", type=Path, help="a test-case file in VPG's format (implies --scene case)")
    run.add_argument("--mesh-dir", type=Path, help="directory with the meshes the objects or case file name")
    run.add_argument(
        "--resolution", type=float, default=0.002, help="heightmap cell in metres (0.002 or 0.004)"
    )
    run.add_argument(
        "--max-actions", type=positive_int_arg, default=30, help="actions before an episode is cut off"
    )
    run.add_argument(
        "--heightmap",
        default="ortho",
        choices=HEIGHTMAP_SOURCES,
        help="heightmap source: orthographic render, the RGB-D camera, or two cameras fused",
    )
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    run.add_argument("--save-gif", type=Path, help="write a GIF of the heightmaps with each action drawn")
    run.add_argument("--gui", action="store_true", help="open PyBullet's window")
    run.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    run.set_defaults(handler=cmd_run)

    from pushgrasp.training.cli import add_train_parser, cmd_train

    add_train_parser(sub).set_defaults(handler=partial(cmd_train, distributed=_train_on_ray))

    from pushgrasp.evaluation.cli import (
        add_demo_parser,
        add_evaluate_parser,
        add_export_parser,
        add_plot_parser,
    )
    from pushgrasp.evaluation.diagnose import add_diagnose_parser
    from pushgrasp.real.cli import add_real_parser
    from pushgrasp.study.cli import add_compare_parser, add_study_parser

    add_demo_parser(sub)
    add_evaluate_parser(sub)
    add_plot_parser(sub)
    add_compare_parser(sub)
    add_study_parser(sub)
    add_export_parser(sub)
    add_diagnose_parser(sub)
    add_real_parser(sub)
    return parser


def _train_on_ray(config, run_dir: Path, *, ray_address: str | None, **options):
    """``pushgrasp train --workers N``: the Ape-X actor–learner (imported only then: it needs torch)."""
    from pushgrasp.distributed.apex import train_distributed
    from pushgrasp.distributed.runtime import RayNotInstalledError, RayOptions

    ray = RayOptions(
        workers=config.distributed.actors, address=ray_address, max_restarts=config.distributed.max_restarts
    )
    try:
        return train_distributed(config, run_dir, ray=ray, **options)
    except (RayNotInstalledError, RuntimeError) as error:  # no Ray; an actor that kept dying
        raise SystemExit(f"pushgrasp train: {error}") from error


def cmd_run(args: argparse.Namespace) -> int:
    from pushgrasp.agents import make_policy
    from pushgrasp.evaluation.evaluate import run_trial
    from pushgrasp.evaluation.pictures import save_gif
    from pushgrasp.evaluation.protocols import TrialSpec

    scene = "case" if args.case else args.scene
    if scene == "case":
        if args.case is None:
            raise SystemExit("pushgrasp run: --scene case needs --case FILE")
        if not args.case.is_file():
            raise SystemExit(f"pushgrasp run: case file {str(args.case)!r} does not exist")
    if args.mesh_dir is not None and not args.mesh_dir.is_dir():
        raise SystemExit(f"pushgrasp run: mesh directory {str(args.mesh_dir)!r} does not exist")
    if args.resolution <= 0:
        raise SystemExit(f"pushgrasp run: --resolution must be > 0 metres, got {args.resolution}")
    if args.save_gif is not None:  # before the episodes, not after them
        try:
            check_writable(args.save_gif, "--save-gif")
        except ValueError as error:
            raise SystemExit(f"pushgrasp run: {error}") from error
    if args.case is not None:
        _check_case_file(args.case, args.mesh_dir)

    try:
        env = _make_env(args, scene)
    except (ValueError, KeyError, FileNotFoundError) as error:
        raise SystemExit(f"pushgrasp run: {error}") from error
    policy = make_policy(args.policy, resolution=args.resolution, num_rotations=env.num_rotations)
    label = f"case:{args.case}" if scene == "case" else scene
    frames = [] if args.save_gif else None
    episodes: list[EpisodeStats] = []
    bar = tqdm(
        total=args.episodes,
        desc=f"{args.policy} ({args.robot})",
        unit="episode",
        disable=args.no_progress,
        file=sys.stderr,
        leave=False,
    )
    try:
        for index in range(args.episodes):
            # Episode i: scene seed and policy seed both seed + i, so any episode can be rerun alone.
            trial = TrialSpec(index, label, {}, seed=args.seed + index, policy_seed=args.seed + index)
            stats = run_trial(env, policy, trial, frames=frames)
            bar.update(1)
            episodes.append(stats)
            if not args.json:
                bar.write(_episode_line(index, stats))
    finally:
        bar.close()
        env.close()
    summary = summarize(episodes)
    if args.save_gif and frames:
        save_gif(frames, args.save_gif)
    if args.json:
        print(json.dumps({"episodes": [e.as_dict() for e in episodes], **summary}, indent=2))
    else:
        print(_totals(episodes, summary))
        if args.save_gif:
            print(f"GIF written to {args.save_gif}")
    return 0


def _make_env(args: argparse.Namespace, scene: str):
    """The work cell ``pushgrasp run`` asks for, built where every simulator is (``training.envs``; imported
    here, not at the top, so that ``pushgrasp --help`` does not load torch)."""
    from pushgrasp.sim.settings import EnvConfig, env_from

    settings = EnvConfig(
        robot=args.robot,
        object_set=args.object_set,
        scene=scene,
        num_objects=args.objects,
        resolution=args.resolution,
        max_actions=args.max_actions,
        heightmap_source=args.heightmap,
    )
    return env_from(
        settings,
        16,  # VPG's rotations: pushgrasp run has no flag for them
        case_file=str(args.case) if args.case else None,
        mesh_dir=str(args.mesh_dir) if args.mesh_dir else None,
        gui=args.gui,
    )


def _check_case_file(path: Path, mesh_dir: Path | None) -> None:
    """Parse the case file before any simulator starts, so a bad line is reported at once."""
    from pushgrasp.sim.objects import get_object_set, object_set_from_mesh_dir
    from pushgrasp.sim.testcases import load_test_case

    try:
        specs = object_set_from_mesh_dir(mesh_dir) if mesh_dir else get_object_set("blocks")
        load_test_case(path, mesh_names=set(specs.names))
    except (ValueError, FileNotFoundError) as error:  # TestCaseError and an unusable mesh included
        raise SystemExit(f"pushgrasp run: {error}") from error


def _episode_line(index: int, s: EpisodeStats) -> str:
    return (
        f"episode {index + 1}: objects {s.objects}, actions {s.actions}, grasps {s.grasp_successes}/{s.grasp_attempts}, "
        f"pushes {s.pushes}, cleared {'yes' if s.cleared else 'no'}"
        + (f", sim faults {s.sim_faults}" if s.sim_faults else "")
        + f" ({s.wall_seconds:.1f} s)"
    )


def _totals(episodes: list[EpisodeStats], summary: dict[str, float]) -> str:
    objects = sum(e.objects for e in episodes)
    actions = sum(e.actions for e in episodes)
    attempts = sum(e.grasp_attempts for e in episodes)
    successes = sum(e.grasp_successes for e in episodes)
    pushes = sum(e.pushes for e in episodes)
    cleared = sum(e.cleared for e in episodes)
    return (
        f"total: {len(episodes)} episodes, objects {objects}, actions {actions}, grasps {successes}/{attempts}, "
        f"pushes {pushes}, cleared {cleared}/{len(episodes)}\n"
        f"completion {summary['completion']:.1f} %, grasp success {summary['grasp_success']:.1f} %, "
        f"action efficiency {summary['action_efficiency']:.1f} %"
    )


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
