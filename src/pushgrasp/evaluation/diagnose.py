"""``pushgrasp diagnose``: are a model's Q-values honest? The value probe (:mod:`pushgrasp.agents.probe`) on a
checkpoint, with a line of progress on stderr per probe scene, or the probes a training run wrote."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pushgrasp.checks import positive_int_arg, seed_arg
from pushgrasp.evaluation.cli import check_outputs
from pushgrasp.numerics import add_precision_argument
from pushgrasp.perception.action_masks import ACTION_MASKS

if TYPE_CHECKING:  # the simulator is imported when a probe runs, not for --help
    from pushgrasp.sim.settings import EnvConfig

__all__ = ["add_diagnose_parser", "cmd_diagnose", "probe_checkpoint", "probe_env_config"]


def add_diagnose_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``pushgrasp diagnose``."""
    parser = subparsers.add_parser(
        "diagnose",
        help="are a model's Q-values honest? max Q against the achieved discounted return, by objects left",
        description="Run the value probe (pushgrasp.agents.probe): greedy episodes on a fixed set of sparse "
        "and cluttered scenes; per number of objects on the table, the mean greedy max Q, the discounted "
        "return then achieved, their difference and how often max Q exceeded the largest return any policy "
        "could collect. With --run, print the probes a training run wrote (training.probe_every) instead.",
    )
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--checkpoint", default="default", help="default, a pretrained .pt, a checkpoint or run directory"
    )
    source.add_argument("--run", type=Path, help="a run directory: print its probe/iter-*.json series")
    parser.add_argument("--objects", type=positive_int_arg, nargs="+", help="objects per probe scene size")
    parser.add_argument("--scenes-per-size", type=positive_int_arg, default=2, help="scenes of each size (2)")
    parser.add_argument("--object-set", help="object set (default: the model's training set)")
    parser.add_argument(
        "--seed", type=seed_arg, default=2_000_000, help="probe scene seed (the training probe's)"
    )
    parser.add_argument("--out", type=Path, help="write the result JSON here")
    parser.add_argument("--torch-threads", type=positive_int_arg, help="torch CPU threads (default: torch's)")
    parser.add_argument(
        "--action-mask",
        choices=ACTION_MASKS,
        help="the action set greedy max Q ranges over (default: the one the model was trained with)",
    )
    add_precision_argument(parser)
    parser.set_defaults(handler=cmd_diagnose)
    return parser


def cmd_diagnose(args: argparse.Namespace) -> int:
    from pushgrasp.agents.probe import format_probe
    from pushgrasp.io import atomic_write_json

    if args.run is not None:
        if not args.run.is_dir():
            raise SystemExit(
                f"pushgrasp diagnose: --run {str(args.run)!r} is not a directory (a training run)"
            )
        files = sorted((args.run / "probe").glob("iter-*.json"))
        if not files:
            raise SystemExit(
                f"pushgrasp diagnose: no probe/iter-*.json in {str(args.run)!r} (training.probe_every)"
            )
        tables = [_probe_table(path) for path in files]  # all read whole before one is printed
        for table in tables:
            print(table)
            print()
        return 0
    check_outputs("diagnose", (args.out, "--out", False))
    if args.torch_threads:
        import torch

        torch.set_num_threads(args.torch_threads)
    start = time.perf_counter()
    print(f"pushgrasp diagnose: loading {args.checkpoint} ...", file=sys.stderr, flush=True)

    def progress(done: int, total: int, objects: int, actions: int) -> None:
        elapsed = time.perf_counter() - start
        eta = elapsed / done * (total - done)
        print(f"  probe scene {done}/{total}: {objects} object(s), {actions} action(s); {elapsed:.0f} s, "
              f"about {eta:.0f} s to go", file=sys.stderr, flush=True)  # fmt: skip

    try:
        result = probe_checkpoint(
            args.checkpoint,
            action_mask=args.action_mask,
            precision=args.precision,
            object_set=args.object_set,
            objects=None if args.objects is None else tuple(args.objects),
            scenes_per_size=args.scenes_per_size,
            seed=args.seed,
            on_scene=progress,
            report=lambda message: print(f"  {message}", file=sys.stderr, flush=True),
        )
    except (ValueError, KeyError, FileNotFoundError) as error:
        raise SystemExit(f"pushgrasp diagnose: {error}") from error
    print(f"{args.checkpoint} ({result['policy']}, γ = {result['gamma']}, reward {result['reward']}):")
    print(format_probe(result))
    if args.out is not None:
        atomic_write_json(args.out, {"checkpoint": str(args.checkpoint), **result})
        print(f"result: {args.out}")
    return 0


def probe_checkpoint(
    checkpoint: str,
    *,
    action_mask: str | None = None,
    precision: str | None = None,
    object_set: str | None = None,
    objects: tuple[int, ...] | None = None,
    scenes_per_size: int = 2,
    seed: int = 2_000_000,
    on_scene: Callable[[int, int, int, int], None] | None = None,
    report: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """The value probe (:func:`~pushgrasp.agents.probe.probe_values`) of ``checkpoint`` (any ``--checkpoint``
    source) in the simulator it was trained in, with the reward it was trained with: the probe's figures plus
    the policy's name, γ and that reward. ``objects``: the probe's scene sizes (``None``: its own)."""
    from pushgrasp.agents.probe import PROBE_OBJECTS, probe_values
    from pushgrasp.runs.loading import load_policy

    objects = PROBE_OBJECTS if objects is None else objects
    policy = load_policy(checkpoint, action_mask=action_mask, precision=precision)
    env = probe_env_config(policy, object_set)
    if report is not None:
        report(
            f"probing {len(objects) * scenes_per_size} scenes of {', '.join(map(str, objects))} objects greedily"
        )
    result = probe_values(
        policy.agent, env, objects=objects, scenes_per_size=scenes_per_size, seed=seed, on_scene=on_scene
    )
    return {"policy": policy.name, "gamma": policy.agent.config.gamma, "reward": env.reward, **result}


def probe_env_config(policy: Any, object_set: str | None = None) -> EnvConfig:
    """The simulator ``policy`` (a loaded :class:`~pushgrasp.agents.greedy.GreedyAgentPolicy`) was trained in,
    with the reward it was trained with, as an :class:`~pushgrasp.sim.settings.EnvConfig` (``object_set``
    replaces the training set)."""
    from pushgrasp.agents.medqn import MEDQN_VARIANTS
    from pushgrasp.sim.settings import EnvConfig

    defaults = policy.env_defaults
    variant = MEDQN_VARIANTS.get(policy.name)
    return EnvConfig(
        robot=defaults.get("robot", "floating"),
        object_set=object_set or defaults.get("object_set", "blocks"),
        resolution=defaults.get("resolution", 0.004),
        heightmap_source=defaults.get("heightmap", "ortho"),
        reward=variant.reward if variant is not None else "paper",  # the reward it was trained with
    )


PROBE_KEYS = ("iteration", "rows", "steps", "mean_error", "mean_abs_error", "above_bound")
"""What a probe file (``probe/iter-*.json``, the training hook's) holds at the least."""


def _probe_table(path: Path) -> str:
    """One probe file as its table, checked whole; ``SystemExit`` naming the file and what is wrong."""
    import json

    from pushgrasp.agents.probe import format_probe

    try:
        result = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise SystemExit(f"pushgrasp diagnose: cannot read the probe file {str(path)!r}: {error}") from error
    missing = [key for key in PROBE_KEYS if not isinstance(result, dict) or key not in result]
    if missing:
        raise SystemExit(
            f"pushgrasp diagnose: {str(path)!r} is not a value-probe result (it lacks {', '.join(missing)})"
        )
    try:
        return f"iteration {result['iteration']}:\n{format_probe(result)}"
    except (KeyError, TypeError, ValueError) as error:
        raise SystemExit(
            f"pushgrasp diagnose: {str(path)!r}: a malformed value-probe row ({error!r})"
        ) from error
