"""Learning benchmark: what a decision and a training step cost (seconds and counted FLOPs) per preset
network and option, serial training iterations, and the replay figures (from bench_replay.py).

    python -m benchmarks.speed.bench_learning [--presets fast,cpu,paper] [--variants preset,wide,features]
        [--numerics configured] [--iterations 300] [--threads 1,2] [--network-threads N] [--quick]
        [--skip-replay] [--out FILE]

1. The machine's peak: an fp32 matmul (2048², as many repeats as fill ~1 s) at each thread count, and bf16
   where the CPU computes it natively — the ceiling "share of peak" is measured against, in the same run.
2. For each preset's network (paper: DenseNet-121 on a 640 canvas for 224² zoomed ×2; cpu: DenseNet-121 at
   112²; fast: the small trunk at 112²), each option of :data:`VARIANTS` (``preset``: as configured;
   ``wide``: the ``fast`` trunks at their earlier widths 32/64/128; ``features``: ``network.rotate=
   "features"``, the trunks once per state) and each numerics (``configured``: the preset's precision as
   ``auto`` resolves it here and its channels_last; ``all``: fp32 and bf16, each without and with
   channels_last): one decision (``MEDQNAgent.act``: Q-maps for all rotations + sampling) and one training
   step (``train_step`` on a batch of ``agent.batch_size``: next-state maps of the online and target
   networks, forward and backward of the executed rotations, Adam, the priorities' forward), each timed and
   its FLOPs counted (``torch.utils.flop_counter.FlopCounterMode``), so GFLOP, achieved GFLOP/s and the share
   of the matmul peak print beside the seconds. The paper network rotating its input takes minutes per
   training step on a CPU: its decision only (``--paper-train-step`` adds it).
3. Seconds per full training iteration (10-object scenes, simulator + decision + learning, logging
   included) of the ``fast`` preset with each option on each ``--threads`` count: a real
   :func:`pushgrasp.training.train` run of ``--iterations`` (learning from ``learning_starts`` = a third of
   them, at most the preset's), median over the iterations that learned; the options other than ``preset``
   run a fifth of the iterations (the median needs no more).
4. The replay's SumTree batch-of-32 sample + update at capacity 580,000, write/read rates and RSS vs
   capacity (``bench_replay``); ``--skip-replay`` leaves it out.

Refuses to start while the 1-minute load average is ≥ 1.5 (other work would skew the timings) unless
``--force``.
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
from torch.utils.flop_counter import FlopCounterMode

from benchmarks.common import machine, write_json
from benchmarks.speed import bench_replay
from pushgrasp.config.presets import PRESETS, apply_overrides, preset
from pushgrasp.models import native_bf16, resolve_precision
from pushgrasp.replay import ReplaySample
from pushgrasp.runs.logs import read_csv_rows
from pushgrasp.sim.settings import env_from
from pushgrasp.training.learners import build_agent
from pushgrasp.training.loop import train

ALL_NUMERICS = (("fp32", False), ("fp32", True), ("bf16", False), ("bf16", True))
VARIANTS: dict[str, dict] = {
    "preset": {},
    "wide": {"network.trunk_kwargs": {"widths": [32, 64, 128], "blocks": [1, 2]}},
    "features": {"network.rotate": "features"},
    "median": {"network.depth_median": 3},
    "branch": {"network.attention_at": "branch"},
}
"""Network options compared per preset: the preset as configured; ``wide``, the ``fast`` trunks' widths before
the cheaper learning iteration (32/64/128; fast only); ``features``, the trunks once per state
(``network.rotate="features"``); ``median``, the depth heightmap through a 3-cell median over the cells depth
reached before the network (``network.depth_median=3``); ``branch``, CBAM on each residual branch instead of
each stage's output (``network.attention_at="branch"``: three attention modules a ``fast`` trunk instead of two)."""
MAX_LOAD = 1.5
TARGETS_S = {1: 0.8, 2: 0.4}
"""Targets for the ``fast`` preset's median iteration, by thread count (2-core AVX2 CPU): BENCHMARKS.md,
*A cheaper learning iteration*."""


def _times(fn, repeats: int, warmup: int) -> dict:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return {"median_s": statistics.median(times), "min_s": min(times), "n": repeats, "warmup": warmup}


def _flops(fn) -> float:
    """FLOPs of one call of ``fn`` (convolutions and matmuls, forward and backward), counted."""
    with FlopCounterMode(display=False) as counter:
        fn()
    return float(counter.get_total_flops())


def matmul_peak(threads: int, dtype: torch.dtype = torch.float32, n: int = 2048) -> dict:
    """GFLOP/s of an ``n×n`` matmul on ``threads`` threads: the best of repeats filling about a second."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        a = torch.randn(n, n).to(dtype)
        b = torch.randn(n, n).to(dtype)
        torch.mm(a, b)
        start = time.perf_counter()
        torch.mm(a, b)
        repeats = max(3, int(1.0 / max(time.perf_counter() - start, 1e-4)))
        best = min(_times(lambda: torch.mm(a, b), repeats, 1)["min_s"], time.perf_counter() - start)
        return {"threads": threads, "dtype": str(dtype).removeprefix("torch."), "n": n,
                "gflops_per_s": 2 * n**3 / best / 1e9}  # fmt: skip
    finally:
        torch.set_num_threads(before)


def _observation(config) -> dict[str, np.ndarray]:
    """A real 10-object scene at the preset's resolution (what the network sees in training)."""
    env = env_from(config.env, config.network.rotations)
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


def _rate(flops: float, seconds: float, peak: float) -> dict:
    gflops_per_s = flops / seconds / 1e9
    return {"gflop": flops / 1e9, "gflops_per_s": gflops_per_s, "share_of_peak": gflops_per_s / peak}


def bench_network(
    name: str, variant: str, precision: str, channels_last: bool, repeats: int, warmup: int, peak: float,
    train_step: bool = True,
) -> dict:  # fmt: skip
    """Decision and training-step cost of preset ``name``'s network with ``variant`` at this precision."""
    config = apply_overrides(
        preset(name),
        {
            **VARIANTS[variant],
            "network.precision": precision,
            "network.channels_last": channels_last,
            "training.device": "cpu",
        },
    )
    h, w = config.heightmap_shape
    agent = build_agent(config, "cpu")
    geometry = agent.online.geometry(h, w)
    obs = _observation(config)
    rng = np.random.default_rng(0)
    # A late step: ε is at its end value, so the decision is the Boltzmann sample over the whole map.
    act = lambda: agent.act(obs, rng, step=10**7)  # noqa: E731
    decision = _times(act, repeats, warmup)
    decision.update(_rate(_flops(act), decision["median_s"], peak))
    row = {
        "preset": name,
        "trunk": config.network.trunk,
        "variant": variant,
        "rotate": config.network.rotate,
        "trunk_kwargs": config.network.trunk_kwargs,
        "precision": precision,
        "runs_as": resolve_precision(precision, "cpu"),
        "channels_last": channels_last,
        "heightmap": [h, w],
        "canvas": geometry.canvas,
        "rotations": config.network.rotations,
        "batch_size": config.agent.batch_size,
        "parameters": sum(p.numel() for p in agent.online.parameters()),
        "decision": decision,
        "train_step": None,
    }
    if train_step:
        batch = _batch(obs, config.agent.batch_size, config.network.rotations, h, w)
        step = _times(lambda: agent.train_step(batch), repeats, warmup)
        step.update(_rate(_flops(lambda: agent.train_step(batch)), step["median_s"], peak))
        row["train_step"] = step
    return row


def bench_iteration(name: str, variant: str, iterations: int, threads: int) -> dict:
    """Seconds per full training iteration of preset ``name`` with ``variant`` on ``threads`` threads (10
    objects at most), from a real run's CSV."""
    root = Path(tempfile.mkdtemp(prefix=f"bench-learning-{name}-"))
    base = preset(name)
    starts = min(base.training.learning_starts, iterations // 3)
    try:
        config = apply_overrides(
            base,
            {
                **VARIANTS[variant],
                "training.iterations": iterations,
                "training.learning_starts": starts,
                "training.checkpoint_every": iterations // 2,
                "training.eval_every": 0,
                "training.device": "cpu",
                "training.torch_threads": threads,
            },
        )
        start = time.perf_counter()
        result = train(config, root / "run", progress=False, report=lambda _m: None)
        wall = time.perf_counter() - start
        rows = read_csv_rows(root / "run" / "log.csv")
        learning = [r for r in rows if r["loss"]]

        def med(key: str) -> float:
            return statistics.median(float(r[key]) for r in learning)

        target = TARGETS_S.get(threads) if name == "fast" else None
        return {
            "preset": name,
            "variant": variant,
            "threads": threads,
            "iterations": iterations,
            "learning_starts": starts,
            "learning_iterations": len(learning),
            "episodes": result.episodes,
            "seconds_per_iteration_learning": {
                "median_s": med("seconds"),
                "mean_s": statistics.fmean(float(r["seconds"]) for r in learning),
                "act_median_s": med("act_seconds"),
                "env_median_s": med("env_seconds"),
                "learn_median_s": med("learn_seconds"),
            },
            "checkpoint_seconds": result.checkpoint_seconds,
            "wall_s": wall,
            "target_s": target,
            "meets_target": None if target is None else med("seconds") <= target,
        }
    finally:
        shutil.rmtree(root, ignore_errors=True)


def run(
    presets: list[str],
    variants: list[str],
    numerics: str,
    iterations: int,
    threads: list[int],
    quick: bool = False,
    paper_train_step: bool = False,
    replay: bool = True,
) -> dict:
    threads_now = torch.get_num_threads()
    results: dict = {
        "machine": machine(),
        "torch": torch.__version__,
        "torch_threads": threads_now,
        "ld_preload": os.environ.get("LD_PRELOAD", ""),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        # What the presets' precision "auto" runs here.
        "auto_precision": resolve_precision("auto", "cpu"),
        "load_average_at_start": os.getloadavg()[0],
        "peak": [],
        "networks": [],
        "iterations": [],
    }
    for t in sorted({*threads, threads_now}):
        results["peak"].append(matmul_peak(t))
        if native_bf16("cpu"):
            results["peak"].append(matmul_peak(t, torch.bfloat16))
    for row in results["peak"]:
        print(f"peak: {row['dtype']} matmul {row['n']}² on {row['threads']} thread(s): "
              f"{row['gflops_per_s']:.1f} GFLOP/s", flush=True)  # fmt: skip
    peak = next(r["gflops_per_s"] for r in results["peak"] if r["threads"] == threads_now)
    results["peak_fp32_gflops_per_s"] = peak
    print(f"CPU {results['cpu_capability']}: precision auto runs {results['auto_precision']}; networks on "
          f"{threads_now} thread(s)", flush=True)  # fmt: skip
    for name in presets:
        heavy = name == "paper"
        for variant in variants:
            if variant == "wide" and name != "fast":
                continue
            if numerics == "all":
                combos = ALL_NUMERICS
            else:
                network = preset(name).network
                combos = ((resolve_precision(network.precision, "cpu"), network.channels_last),)
            for precision, channels_last in combos:
                # The paper network takes tens of seconds per call here: one cold measurement (warmup 0).
                repeats, warmup = (1, 0) if heavy else ((2, 1) if name == "cpu" or quick else (5, 2))
                step = not heavy or variant == "features" or paper_train_step
                row = bench_network(name, variant, precision, channels_last, repeats, warmup, peak, step)
                results["networks"].append(row)
                d, s = row["decision"], row["train_step"]
                line = (
                    f"{name:5s} {row['trunk']:11s} {variant:8s} {precision} cl={int(channels_last)} "
                    f"canvas {row['canvas']}: decision {d['median_s']:.3f} s, {d['gflop']:.2f} GFLOP "
                    f"({d['gflops_per_s']:.1f} GFLOP/s, {100 * d['share_of_peak']:.0f} % of peak)"
                )
                if s is not None:
                    line += (
                        f"; train step {s['median_s']:.3f} s, {s['gflop']:.2f} GFLOP "
                        f"({s['gflops_per_s']:.1f} GFLOP/s, {100 * s['share_of_peak']:.0f} % of peak)"
                    )
                print(line, flush=True)
    if "fast" in presets:
        n = max(30, iterations // 8) if quick else iterations
        for variant in variants:
            for t in threads:
                # The other options' medians need fewer iterations (wide is ~3× slower per iteration).
                row = bench_iteration("fast", variant, n if variant == "preset" else max(30, n // 5), t)
                results["iterations"].append(row)
                s = row["seconds_per_iteration_learning"]
                met = "" if row["target_s"] is None else (
                    f"; target {row['target_s']} s: {'met' if row['meets_target'] else 'NOT met'}"
                )  # fmt: skip
                print(
                    f"fast {variant:8s} {t} thread(s), {row['iterations']} iterations "
                    f"({row['learning_iterations']} learning): median {s['median_s']:.3f} s "
                    f"(act {s['act_median_s']:.3f}, env {s['env_median_s']:.3f}, learn {s['learn_median_s']:.3f})"
                    + met,
                    flush=True,
                )
    if replay:
        scale = 4 if quick else 1
        results["replay"] = {
            "sum_tree": bench_replay.bench_sum_tree(repeats=2000 // scale),
            "storage": [
                bench_replay.bench_storage(224, 224, writes=2000 // scale, reads=300 // scale),
                bench_replay.bench_storage(112, 112, writes=4000 // scale, reads=600 // scale),
            ],
            "rss": bench_replay.bench_rss(),
        }
        tree = results["replay"]["sum_tree"]["sample_plus_update"]
        print(f"SumTree @ 580,000: batch-32 sample + update median {tree['median_us']:.1f} µs")
        for row in results["replay"]["storage"]:
            print(
                f"replay {row['height']}²: write {row['write_transitions_per_s']:.0f} transitions/s, read "
                f"{row['read_transitions_per_s_raw']:.0f}/s raw, {row['read_transitions_per_s_decoded']:.0f}/s decoded"
            )
        for row in results["replay"]["rss"]:
            if "skipped" not in row:
                print(
                    f"replay RSS @ {row['capacity']:,}: +{row['rss_growth_after_writes_bytes'] / 1e6:.1f} MB"
                )
    return results


def _names(text: str, allowed: tuple[str, ...] | list[str], what: str, parser) -> list[str]:
    names = [p.strip() for p in text.split(",") if p.strip()]
    unknown = [p for p in names if p not in allowed]
    if unknown or not names:
        parser.error(f"unknown {what} {unknown or text!r}; expected some of {', '.join(allowed)}")
    return names


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--presets", default="fast,cpu,paper", help="comma-separated presets")
    parser.add_argument(
        "--variants", default=",".join(VARIANTS), help="network options to compare (VARIANTS)"
    )
    parser.add_argument("--numerics", choices=("configured", "all"), default="configured",
                        help="configured: the preset's precision and channels_last; all: fp32/bf16 × "
                             "channels_last")  # fmt: skip
    parser.add_argument(
        "--iterations", type=int, default=300, help="the fast preset's training run (other options: a fifth)"
    )
    parser.add_argument("--threads", default="1,2", help="thread counts of the training runs")
    parser.add_argument(
        "--network-threads", type=int, help="torch threads of the network rows (default: torch's)"
    )
    parser.add_argument("--quick", action="store_true", help="fewer repeats and iterations")
    parser.add_argument("--paper-train-step", action="store_true", help="also time the paper network's "
                        "input-rotating training step (minutes on a CPU)")  # fmt: skip
    parser.add_argument("--skip-replay", action="store_true", help="leave out the replay figures")
    parser.add_argument("--force", action="store_true", help=f"run even if the load average is ≥ {MAX_LOAD}")
    parser.add_argument(
        "--out", default=str(Path(__file__).resolve().parents[1] / "results" / "learning.json")
    )
    parser.add_argument(
        "--keep-others",
        action="store_true",
        help="carry over the network rows of presets not measured now from an existing --out file",
    )
    args = parser.parse_args(argv)
    presets = _names(args.presets, list(PRESETS), "presets", parser)
    variants = _names(args.variants, list(VARIANTS), "variants", parser)
    try:
        threads = [int(t) for t in args.threads.split(",") if t.strip()]
    except ValueError:
        parser.error(f"--threads must be comma-separated integers, got {args.threads!r}")
    if not threads or min(threads) < 1:
        parser.error(f"--threads must be integers >= 1, got {args.threads!r}")
    if args.iterations < 30:
        parser.error(f"--iterations must be >= 30, got {args.iterations}")
    if args.network_threads is not None:
        if args.network_threads < 1:
            parser.error(f"--network-threads must be >= 1, got {args.network_threads}")
        torch.set_num_threads(args.network_threads)
    load = os.getloadavg()[0]
    if load >= MAX_LOAD and not args.force:
        print(f"load average {load:.2f} ≥ {MAX_LOAD}: timings would be skewed; retry later or pass --force")
        return 1
    results = run(
        presets, variants, args.numerics, args.iterations, threads, args.quick, args.paper_train_step,
        not args.skip_replay,
    )  # fmt: skip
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
