"""``pushgrasp train``: train an agent from a preset plus overrides, with checkpoints and exact resume.

    pushgrasp train --preset fast --agent medqn --iterations 1000 --run-dir runs/fast --seed 1 \\
        --set agent.lr=3e-4 env.num_objects=5        # or the same overrides as positionals
    pushgrasp train --run-dir runs/fast --resume --iterations 2000   # continue (config from the run)
    pushgrasp train --run-dir runs/fast --resume --set training.torch_threads=2   # ... on 2 threads now
    pushgrasp train --run-dir runs/fast --resume --from-scratch      # no usable checkpoint: start it over
    pushgrasp train --preset cpu --list-keys         # every key, its type, value and meaning
    pushgrasp train --agent heuristic --iterations 1000 --run-dir runs/heuristic   # a rule agent's run

``--agent`` takes any name of ``pushgrasp.agents.registry.AGENTS``: a learned variant trains with
``pushgrasp.training.loop.train``; a rule agent (heuristic, random) runs the same episodes and writes the
same log columns and checkpoints without learning (``pushgrasp.training.loop.train_rule_agent``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pushgrasp.checks import add_overrides_argument, positive_int_arg, seed_arg
from pushgrasp.io import INTERRUPTED, TERMINATED, Terminated, check_writable, terminate_as_interrupt

__all__ = ["add_train_parser", "cmd_train"]


def add_train_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``train`` on the ``pushgrasp`` command's subparsers; returns its parser."""
    # Nothing heavy is imported here: building the parser must not slow down the other subcommands.
    train = subparsers.add_parser(
        "train",
        help="train a learning agent (ME-DQN and its ablations) in the simulator",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    train.add_argument(
        "--preset",
        help="starting config: paper, cpu, fast, or a config .json file (default fast; on --resume the run's own)",
    )
    train.add_argument(
        "--agent",
        help="agent by name, default medqn: a learned variant, or a rule agent that runs without learning "
        "(pushgrasp compare --list-agents prints every one)",
    )
    train.add_argument(
        "--iterations", type=positive_int_arg, help="total iterations (environment steps) to reach"
    )
    train.add_argument(
        "--run-dir", type=Path, help="directory for config.json, log.csv, tensorboard/, checkpoints/"
    )
    train.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --run-dir from its newest usable checkpoint; refused (nothing changed) when "
        "it has none, or already has --iterations; an empty or missing --run-dir starts a new run",
    )
    train.add_argument(
        "--from-scratch",
        action="store_true",
        help="with --resume: when the run has no usable checkpoint, start it over from iteration 0 (its "
        "log.csv and config.json are rewritten) instead of refusing",
    )
    train.add_argument("--seed", type=seed_arg, help="training.seed")
    add_overrides_argument(train, "config overrides, e.g. agent.lr=3e-4 env.num_objects=5 (see --list-keys)")
    train.add_argument("positional_overrides", nargs="*", metavar="KEY=VALUE", help="more overrides")
    train.add_argument("--list-keys", action="store_true", help="print every config key and exit")
    train.add_argument(
        "--print-config", action="store_true", help="print the resolved config as JSON and exit"
    )
    train.add_argument(
        "--workers",
        type=positive_int_arg,
        help="Ape-X on Ray: this many actor processes act and simulate while this process learns "
        "(sets distributed.actors; pip install -e '.[ray]')",
    )
    train.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="with --workers: join this Ray cluster (auto, or HOST:PORT of `ray start --head`)",
    )
    train.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    train.set_defaults(handler=cmd_train)
    return train


def _fail(message: str) -> int:
    print(f"pushgrasp train: error: {message}", file=sys.stderr)
    return 2


def _interrupted(run_dir: Path, stop: KeyboardInterrupt) -> int:
    """Ctrl-C or SIGTERM: the run stopped where it was (its logs closed, Ray's actors stopped); say which
    checkpoint a resume continues from."""
    from pushgrasp.runs.checkpoint import latest_checkpoint

    newest = latest_checkpoint(run_dir / "checkpoints", report=lambda _: None)
    where = (
        f"from iteration {newest.iteration} ({newest.path})"
        if newest
        else "from the start (no checkpoint yet)"
    )
    print(
        f"pushgrasp train: {'terminated (SIGTERM)' if isinstance(stop, Terminated) else 'interrupted'}; "
        f"`pushgrasp train --run-dir {run_dir} --resume` continues {where}",
        file=sys.stderr,
    )
    return TERMINATED if isinstance(stop, Terminated) else INTERRUPTED


DistributedTrainer = Callable[..., Any]
"""``(config, run_dir, *, ray_address, resume, progress, from_scratch) -> TrainResult``: the Ray
actor–learner, which the top-level command line passes in (it lives above this floor)."""


def cmd_train(args: argparse.Namespace, distributed: DistributedTrainer | None = None) -> int:
    """Build the config, then train (or list keys / print the config); a config with
    ``distributed.actors`` > 0 (``--workers``) trains with ``distributed``."""
    from pushgrasp.config.presets import describe_keys, make_config
    from pushgrasp.config.schema import ConfigError, config_to_dict, load_config

    overrides = list(args.overrides) + list(args.positional_overrides)
    if args.workers is not None:
        overrides.append(f"distributed.actors={args.workers}")
    if args.from_scratch and not args.resume:
        return _fail("--from-scratch needs --resume (a run without --resume always starts from scratch)")
    if args.run_dir is not None:
        try:
            check_writable(args.run_dir, "--run-dir", directory=True)
        except ValueError as error:
            return _fail(str(error))
    rule = _rule_agent(args)
    if isinstance(rule, int):
        return rule
    if rule is not None:
        return _cmd_train_rule(args, overrides, rule)
    saved = None
    if args.resume:
        if args.run_dir is None:
            return _fail("--resume needs --run-dir")
        if (args.run_dir / "config.json").exists():
            try:
                saved = load_config(args.run_dir / "config.json")
            except ConfigError as error:
                return _fail(str(error))
    try:
        if saved is not None and args.preset is None:
            # The run's own config; the command line may only say where to stop and on how many threads
            # (checked again in train()).
            config = make_config(
                str(args.run_dir / "config.json"),
                agent=args.agent,
                overrides=overrides,
                iterations=args.iterations,
                seed=args.seed,
            )
        else:
            config = make_config(
                args.preset or "fast",
                agent=args.agent,
                overrides=overrides,
                iterations=args.iterations,
                seed=args.seed,
            )
        config.check_names()
    except ValueError as error:  # ConfigError included
        return _fail(str(error))
    if args.list_keys:
        print(describe_keys(config))
        return 0
    if args.print_config:
        print(json.dumps(config_to_dict(config), indent=2))
        return 0
    if args.run_dir is None:
        return _fail("--run-dir is required to train")

    from pushgrasp.training.loop import train

    options = {"resume": args.resume, "progress": not args.no_progress, "from_scratch": args.from_scratch}
    if config.distributed.actors == 0 and args.ray_address is not None:
        return _fail("--ray-address needs --workers N (or a run with distributed.actors > 0)")
    if config.distributed.actors > 0:
        if distributed is None:
            return _fail("distributed.actors > 0 trains on Ray: run it as `pushgrasp train --workers N`")
        return _run_and_report(
            lambda: distributed(config, args.run_dir, ray_address=args.ray_address, **options),
            args.run_dir,
            "trained",
        )
    return _run_and_report(lambda: train(config, args.run_dir, **options), args.run_dir, "trained")


def _run_and_report(work: Callable[[], Any], run_dir: Path, did: str) -> int:
    """Run a training ``work``, SIGTERM stopping it as Ctrl-C does; what it did, or why it stopped, and the
    exit status: 2 for a request it refused, 1 for a checkpoint it could not write, 130/143 when stopped."""
    from pushgrasp.replay import InsufficientDiskSpaceError
    from pushgrasp.runs.checkpoint import CheckpointWriteError
    from pushgrasp.runs.directory import ResumeError, RunLockedError

    try:
        with terminate_as_interrupt():
            result = work()
    except (FileExistsError, RunLockedError, ResumeError, InsufficientDiskSpaceError, ValueError) as error:
        return _fail(str(error))
    except CheckpointWriteError as error:
        print(f"pushgrasp train: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as stop:  # Ctrl-C, or SIGTERM (Terminated)
        return _interrupted(run_dir, stop)
    print(
        f"{did} {result.iterations} iterations ({result.episodes} episodes) in {result.run_dir}"
        + (f", resumed from {result.resumed_from}" if result.resumed_from is not None else "")
        + f"; {result.mean_seconds_per_iteration:.3f} s per iteration; last checkpoint "
        + (str(result.last_checkpoint) if result.last_checkpoint else "none")
    )
    return 0


def _rule_agent(args: argparse.Namespace) -> str | int | None:
    """The rule agent this command runs (``--agent``, or the rule run being resumed), ``None`` for a learned
    agent, or an exit status after an error."""
    from pushgrasp.agents.registry import RULE, get_agent
    from pushgrasp.config.schema import ConfigError
    from pushgrasp.runs.directory import read_rule_run

    if args.agent is not None:
        try:
            spec = get_agent(args.agent)
        except ValueError as error:
            return _fail(str(error))
    saved = None
    if args.resume and args.run_dir is not None:
        try:
            saved = read_rule_run(args.run_dir)
        except ConfigError as error:
            return _fail(str(error))
    if args.agent is None:
        return None if saved is None else saved.agent
    if saved is not None and saved.agent != args.agent:
        return _fail(f"{str(args.run_dir)!r} holds a {saved.agent!r} run, not a {args.agent!r} run")
    return args.agent if spec.kind == RULE else None


def _cmd_train_rule(args: argparse.Namespace, overrides: list[str], agent: str) -> int:
    """``pushgrasp train --agent heuristic|random``: the same config handling, the rule loop."""
    if args.workers is not None or args.ray_address is not None:
        return _fail(f"{agent!r} is a rule agent: it learns nothing, so it runs serially (drop --workers)")
    from pushgrasp.config.presets import apply_overrides, describe_keys, make_config
    from pushgrasp.runs.directory import read_rule_run, rule_run_to_dict

    saved = read_rule_run(args.run_dir) if args.resume and args.run_dir is not None else None
    try:
        if saved is not None and args.preset is None:
            extra = {}
            if args.iterations is not None:
                extra["training.iterations"] = args.iterations
            if args.seed is not None:
                extra["training.seed"] = args.seed
            config = apply_overrides(apply_overrides(saved.config, overrides), extra)
        else:
            config = make_config(
                args.preset or "fast", overrides=overrides, iterations=args.iterations, seed=args.seed
            )
        config.check_names()
    except ValueError as error:
        return _fail(str(error))
    if args.list_keys:
        print(describe_keys(config))
        return 0
    if args.print_config:
        print(json.dumps(rule_run_to_dict(agent, config), indent=2))
        return 0
    if args.run_dir is None:
        return _fail("--run-dir is required to train")

    from pushgrasp.training.loop import train_rule_agent

    return _run_and_report(
        lambda: train_rule_agent(
            agent,
            config,
            args.run_dir,
            resume=args.resume,
            progress=not args.no_progress,
            from_scratch=args.from_scratch,
        ),
        args.run_dir,
        f"ran {agent} (no learning) for",
    )
