"""Learning benchmark: decision and training-step latency per preset network, full training iterations,
and the replay figures (from bench_replay.py).

    python benchmarks/bench_learning.py [--quick] [--presets fast,cpu,paper] [--keep-others] [--out FILE]

1. For each preset's network as configured (paper: DenseNet-121 on a 640 canvas for 224² zoomed ×2; cpu:
   DenseNet-121 at 112²; fast: the small trunk at 112²) in fp32 and bf16, each without and with
   channels_last: one decision (``MEDQNAgent.act``: Q-maps for all rotations + sampling) and one training
   step (``train_step`` on a batch of ``agent.batch_size``: next-state maps of the online and target
   networks, forward and backward of the executed rotations, Adam). The paper network is slow on a CPU:
   1–2 repeats.
2. Seconds per full iteration (10-object scene, simulator + decision + learning, logging included) for the
   ``fast`` and ``cpu`` presets as configured (precision ``auto``: bf16 only where the CPU computes it
   natively), measured by running :func:`pushgrasp.training.train` past ``learning_starts``; the targets
   are ≤ 0.5 s (fast) and ≤ 1.5 s (cpu).
3. The replay's SumTree batch-of-32 sample + update at capacity 580,000, write/read rates and RSS vs
   capacity (``bench_replay.bench_sum_tree``, ``bench_storage``, ``bench_rss``).

Refuses to start while the 1-minute load average is ≥ 1.5 (other work would skew the timings) unless
``--force``. Threads: torch's default unless ``--threads``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_replay
from _common import machine, write_json
from pushgrasp.models import resolve_precision
from pushgrasp.replay import ReplaySample
from pushgrasp.training.envs import make_env
from pushgrasp.training.learners import build_agent
from pushgrasp.training.logging import read_csv_rows
from pushgrasp.training.loop import train
from pushgrasp.training.presets import apply_overrides, preset

PRECISIONS = (("fp32", False), ("fp32", True), ("bf16", False), ("bf16", True))
MAX_LOAD = 1.5


def _times(fn, repeats: int, warmup: int) -> dict:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return {"median_s": statistics.median(times), "min_s": min(times), "n": repeats, "warmup": warmup}


def _observation(config) -> dict[str, np.ndarray]:
    """A real 10-object scene at the preset's resolution (what the network sees in training)."""
    env = make_env(config)
    try:
        obs, _ = env.reset(seed=0)
    finally:
        env.close()
    return obs


def _batch(obs: dict[str, np.ndarray], batch_size: int, rotations: int, h: int, w: int) -> ReplaySample:
    """A training batch from one scene: half pushes, half grasps (a grasp trains two rotations)."""
    b = batch_size
    color = np.repeat(obs["color"][None], b, axis=0)
    depth = np.repeat(obs["depth"][None], b, axis=0)
    actions = np.array([[i % 2, (3 * i) % rotations, (h // 3 + i) % h, (w // 2 + i) % w] for i in range(b)])
    return ReplaySample(
        obs_color=color,
        obs_depth=depth,
        actions=actions,
        rewards=np.full(b, 0.5, np.float32),
        next_obs_color=color.copy(),
        next_obs_depth=depth.copy(),
        terminated=np.zeros(b, bool),
        truncated=np.zeros(b, bool),
        indices=np.arange(b),
        weights=np.ones(b, np.float32),
        extras={},
    )


def bench_network(name: str, precision: str, channels_last: bool, repeats: int, warmup: int) -> dict:
    """Decision and training-step latency of preset ``name``'s network at this precision."""
    config = apply_overrides(
        preset(name),
        {"network.precision": precision, "network.channels_last": channels_last, "training.device": "cpu"},
    )
    h, w = config.heightmap_shape
    agent = build_agent(config, "cpu")
    geometry = agent.online.geometry(h, w)
    obs = _observation(config)
    rng = np.random.default_rng(0)
    # A late step: ε is at its end value, so the decision is the Boltzmann sample over the whole map.
    decision = _times(lambda: agent.act(obs, rng, step=10**7), repeats, warmup)
    batch = _batch(obs, config.agent.batch_size, config.network.rotations, h, w)
    step = _times(lambda: agent.train_step(batch), repeats, warmup)
    params = sum(p.numel() for p in agent.online.parameters())
    return {
        "preset": name,
        "trunk": config.network.trunk,
        "precision": precision,
        "channels_last": channels_last,
        "heightmap": [h, w],
        "canvas": geometry.canvas,
        "rotations": config.network.rotations,
        "batch_size": config.agent.batch_size,
        "parameters": params,
        "decision": decision,
        "train_step": step,
    }


def bench_iteration(name: str, iterations: int, learning_starts: int) -> dict:
    """Seconds per full training iteration of preset ``name`` (10 objects), from a real run's CSV."""
    root = Path(tempfile.mkdtemp(prefix=f"bench-learning-{name}-"))
    try:
        config = apply_overrides(
            preset(name),
            {
                "training.iterations": iterations,
                "training.learning_starts": learning_starts,
                "training.checkpoint_every": iterations // 2,
                "training.eval_every": 0,
                "training.device": "cpu",
            },
        )
        start = time.perf_counter()
        result = train(config, root / "run", progress=False, report=lambda _m: None)
        wall = time.perf_counter() - start
        rows = read_csv_rows(root / "run" / "log.csv")
        learning = [r for r in rows if r["loss"]]

        def med(key: str, subset: list) -> float:
            return statistics.median(float(r[key]) for r in subset)

        return {
            "preset": name,
            "iterations": iterations,
            "learning_iterations": len(learning),
            "episodes": result.episodes,
            "seconds_per_iteration_learning": {
                "median_s": med("seconds", learning),
                "mean_s": statistics.fmean(float(r["seconds"]) for r in learning),
                "act_median_s": med("act_seconds", learning),
                "env_median_s": med("env_seconds", learning),
                "learn_median_s": med("learn_seconds", learning),
            },
            "seconds_per_iteration_before_learning_median_s": med(
                "seconds", rows[: len(rows) - len(learning)]
            )
            if len(learning) < len(rows)
            else None,
            "checkpoint_seconds": result.checkpoint_seconds,
            "wall_s": wall,
            "target_s": {"fast": 0.5, "cpu": 1.5}.get(name),
            "meets_target": med("seconds", learning) <= {"fast": 0.5, "cpu": 1.5}.get(name, float("inf")),
        }
    finally:
        shutil.rmtree(root, ignore_errors=True)


def run(presets: list[str], quick: bool = False) -> dict:
    results: dict = {
        "machine": machine(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "ld_preload": os.environ.get("LD_PRELOAD", ""),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        # What the CPU presets' precision "auto" runs here (the full-iteration rows use it).
        "auto_precision": resolve_precision("auto", "cpu"),
        "load_average_at_start": os.getloadavg()[0],
        "networks": [],
        "iterations": [],
    }
    for name in presets:
        heavy = name == "paper"
        for precision, channels_last in PRECISIONS:
            # The paper network takes tens of seconds per call here: one cold measurement (warmup 0).
            repeats, warmup = (1, 0) if heavy else ((2, 1) if name == "cpu" or quick else (5, 2))
            row = bench_network(name, precision, channels_last, repeats, warmup)
            results["networks"].append(row)
            print(
                f"{name:5s} {row['trunk']:11s} {precision} cl={int(channels_last)} canvas {row['canvas']}: "
                f"decision {row['decision']['median_s']:.3f} s, train step {row['train_step']['median_s']:.3f} s",
                flush=True,
            )
    print(f"CPU {results['cpu_capability']}: precision auto runs {results['auto_precision']}", flush=True)
    for name, iterations, starts in (("fast", 40, 10), ("cpu", 24, 8)):
        if name not in presets:
            continue
        if quick:
            iterations, starts = iterations // 2, starts // 2
        row = bench_iteration(name, iterations, starts)
        results["iterations"].append(row)
        s = row["seconds_per_iteration_learning"]
        print(
            f"{name:5s} full iteration (learning): median {s['median_s']:.3f} s "
            f"(act {s['act_median_s']:.3f}, env {s['env_median_s']:.3f}, learn {s['learn_median_s']:.3f}); "
            f"target {row['target_s']} s: {'met' if row['meets_target'] else 'NOT met'}; "
            f"checkpoints {', '.join(f'{c:.2f}' for c in row['checkpoint_seconds'])} s",
            flush=True,
        )
    scale = 4 if quick else 1
    rss = bench_replay.bench_rss()
    results["replay"] = {
        "sum_tree": bench_replay.bench_sum_tree(repeats=2000 // scale),
        "storage": [
            bench_replay.bench_storage(224, 224, writes=2000 // scale, reads=300 // scale),
            bench_replay.bench_storage(112, 112, writes=4000 // scale, reads=600 // scale),
        ],
        "rss": rss,
    }
    tree = results["replay"]["sum_tree"]["sample_plus_update"]
    print(f"SumTree @ 580,000: batch-32 sample + update median {tree['median_us']:.1f} µs")
    for row in results["replay"]["storage"]:
        print(
            f"replay {row['height']}²: write {row['write_transitions_per_s']:.0f} transitions/s, read "
            f"{row['read_transitions_per_s_raw']:.0f}/s raw, {row['read_transitions_per_s_decoded']:.0f}/s decoded"
        )
    for row in rss:
        if "skipped" not in row:
            print(f"replay RSS @ {row['capacity']:,}: +{row['rss_growth_after_writes_bytes'] / 1e6:.1f} MB")
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--presets", default="fast,cpu,paper", help="comma-separated presets")
    parser.add_argument("--quick", action="store_true", help="fewer repeats and iterations")
    parser.add_argument("--threads", type=int, help="torch.set_num_threads")
    parser.add_argument("--force", action="store_true", help=f"run even if the load average is ≥ {MAX_LOAD}")
    parser.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "learning.json"))
    parser.add_argument(
        "--keep-others",
        action="store_true",
        help="carry over the network rows of presets not measured now from an existing --out file",
    )
    args = parser.parse_args(argv)
    presets = [p.strip() for p in args.presets.split(",") if p.strip()]
    unknown = [p for p in presets if p not in ("fast", "cpu", "paper")]
    if unknown:
        parser.error(f"unknown presets {unknown}; expected fast, cpu, paper")
    load = os.getloadavg()[0]
    if load >= MAX_LOAD and not args.force:
        print(f"load average {load:.2f} ≥ {MAX_LOAD}: timings would be skewed; retry later or pass --force")
        return 1
    if args.threads:
        torch.set_num_threads(args.threads)
    results = run(presets, quick=args.quick)
    if args.keep_others and Path(args.out).exists():
        # e.g. the paper network's minutes-long rows, measured once; each row keeps its own measure date
        old = json.loads(Path(args.out).read_text())
        date = old.get("machine", {}).get("date")
        kept = [{**row, "measured": row.get("measured", date)} for row in old.get("networks", [])]
        results["networks"] += [row for row in kept if row["preset"] not in presets]
    print(f"wrote {write_json(args.out, results)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
