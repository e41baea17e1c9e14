"""Replay benchmark: priority sampling/updating at the paper's capacity, storage rates, RSS vs capacity.

    python -m benchmarks.speed.bench_replay [--quick] [--dir TMP] [--out benchmarks/results/replay.json]

Prints a table and writes JSON. Target: a stratified batch of 32 plus its priority update in < 1 ms at
capacity 580,000 (proportional mode). Storage rates are measured through PrioritizedReplay with the page
cache warm (data just written), in a temporary directory that is removed afterwards. The functions are
importable (e.g. by bench_learning.py).
"""

from __future__ import annotations

import argparse
import gc
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import machine, write_json
from pushgrasp.replay import (
    InsufficientDiskSpaceError,
    PrioritizedReplay,
    PriorityConfig,
    StorageSpec,
    SumTree,
)
from pushgrasp.replay.prioritized import RankPriorities

PAPER_CAPACITY = 580_000


def rss_bytes() -> int:
    """Resident set size (anonymous + file-backed pages) of this process."""
    with open("/proc/self/statm") as handle:
        return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def rss_anon_bytes() -> int:
    """Anonymous resident memory (heap, numpy arrays): what cannot be dropped under memory pressure."""
    with open("/proc/self/status") as handle:
        for line in handle:
            if line.startswith("RssAnon:"):
                return int(line.split()[1]) * 1024
    return 0


def _micro_stats(times: list[float]) -> dict:
    us = [t * 1e6 for t in times]
    return {
        "mean_us": statistics.fmean(us),
        "median_us": statistics.median(us),
        "p99_us": float(np.percentile(us, 99)),
        "n": len(us),
    }


def bench_sum_tree(
    capacity: int = PAPER_CAPACITY, batch_size: int = 32, repeats: int = 2000, seed: int = 0
) -> dict:
    """Stratified batch sample + batch priority update on a full SumTree."""
    rng = np.random.default_rng(seed)
    tree = SumTree(capacity)
    start = time.perf_counter()
    tree.set_all(rng.exponential(size=capacity))
    build_s = time.perf_counter() - start
    sample_t, update_t, both_t = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        indices = tree.sample(batch_size, rng)
        t1 = time.perf_counter()
        tree.update_batch(indices, rng.exponential(size=batch_size))
        t2 = time.perf_counter()
        sample_t.append(t1 - t0)
        update_t.append(t2 - t1)
        both_t.append(t2 - t0)
    return {
        "capacity": capacity,
        "batch_size": batch_size,
        "build_s": build_s,
        "sample": _micro_stats(sample_t),
        "update": _micro_stats(update_t),
        "sample_plus_update": _micro_stats(both_t),
        "target_us": 1000.0,
        "meets_target": statistics.median(both_t) * 1e6 < 1000.0,
    }


def bench_rank(
    capacity: int = PAPER_CAPACITY, batch_size: int = 32, repeats: int = 50, seed: int = 0
) -> dict:
    """Rank mode: sample (includes the lazy re-sort after the previous update) + update, at full capacity."""
    rng = np.random.default_rng(seed)
    ranks = RankPriorities(capacity, PriorityConfig(mode="rank"))
    ranks.load_state(
        {"keys": rng.exponential(size=capacity), "order": np.arange(capacity, dtype=np.int32)},
        {"max_priority": 1.0},
    )
    start = time.perf_counter()
    ranks.sample(batch_size, rng)  # first sort from scratch
    first_sort_s = time.perf_counter() - start
    both_t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        indices, _ = ranks.sample(batch_size, rng)
        ranks.update(indices, rng.exponential(size=batch_size))
        both_t.append(time.perf_counter() - t0)
    return {
        "capacity": capacity,
        "batch_size": batch_size,
        "first_sort_s": first_sort_s,
        "sample_plus_update": _micro_stats(both_t),
    }


def _observations(
    height: int, width: int, count: int, rng: np.random.Generator
) -> list[tuple[np.ndarray, np.ndarray]]:
    return [
        (
            rng.integers(0, 256, (height, width, 3), dtype=np.uint8),
            rng.uniform(0.0, 0.3, (height, width)).astype(np.float32),
        )
        for _ in range(count)
    ]


def bench_storage(
    height: int,
    width: int,
    writes: int,
    reads: int,
    batch_size: int = 8,
    directory: str | Path | None = None,
    episode_length: int = 10,
    seed: int = 0,
) -> dict:
    """Write rate (start_episode/add_step, incl. validation and quantisation) and sample rate (decoded and raw)."""
    rng = np.random.default_rng(seed)
    pool = _observations(height, width, 16, rng)
    root = Path(tempfile.mkdtemp(prefix="bench-replay-", dir=directory))
    try:
        replay = PrioritizedReplay(root / "replay", StorageSpec(capacity=writes, height=height, width=width))
        start = time.perf_counter()
        for t in range(writes):
            if t % episode_length == 0:
                replay.start_episode(*pool[t % 16])
            action = (t % 2, t % 16, t % height, t % width)
            replay.add_step(action, 0.5, *pool[(t + 1) % 16], (t + 1) % episode_length == 0, False)
        write_s = time.perf_counter() - start
        rates = {}
        for raw in (False, True):
            start = time.perf_counter()
            for _ in range(reads):
                batch = replay.sample(batch_size, rng, raw=raw)
                replay.update_priorities(batch.indices, rng.normal(size=batch_size))
            rates["raw" if raw else "decoded"] = reads * batch_size / (time.perf_counter() - start)
        obs_bytes = height * width * 3 + height * width * 2
        replay.close()
        return {
            "height": height,
            "width": width,
            "bytes_per_observation": obs_bytes,
            "writes": writes,
            "write_transitions_per_s": writes / write_s,
            "write_mb_per_s": writes * obs_bytes / write_s / 1e6,
            "sample_batch_size": batch_size,
            "read_transitions_per_s_decoded": rates["decoded"],
            "read_transitions_per_s_raw": rates["raw"],
            "note": "page cache warm (just written); includes update_priorities",
        }
    finally:
        shutil.rmtree(root, ignore_errors=True)


def bench_rss(
    height: int = 112,
    width: int = 112,
    capacities: tuple[int, ...] = (10_000, 100_000, PAPER_CAPACITY),
    directory: str | Path | None = None,
    writes: int = 100,
) -> list[dict]:
    """RSS growth from creating a replay of each capacity (sparse files) and writing ``writes`` transitions."""
    rows = []
    color = np.zeros((height, width, 3), np.uint8)
    depth = np.zeros((height, width), np.float32)
    for capacity in capacities:
        spec = StorageSpec(capacity=capacity, height=height, width=width)
        root = Path(tempfile.mkdtemp(prefix="bench-replay-rss-", dir=directory))
        row = {"capacity": capacity, "file_bytes": spec.bytes_needed(), "tree_bytes": 32 * capacity}
        try:
            gc.collect()
            rss0, anon0 = rss_bytes(), rss_anon_bytes()
            replay = PrioritizedReplay(root / "replay", spec)
            row["rss_growth_create_bytes"] = rss_bytes() - rss0
            row["rss_anon_growth_create_bytes"] = rss_anon_bytes() - anon0
            replay.start_episode(color, depth)
            for t in range(writes):
                replay.add_step((0, 0, 0, 0), 0.0, color, depth + 1e-4 * t, False, False)
            row["rss_growth_after_writes_bytes"] = rss_bytes() - rss0
            row["rss_anon_growth_after_writes_bytes"] = rss_anon_bytes() - anon0
            row["writes"] = writes
            replay.close()
            del replay
        except InsufficientDiskSpaceError as error:
            row["skipped"] = str(error)
        finally:
            shutil.rmtree(root, ignore_errors=True)
        rows.append(row)
    return rows


def run(quick: bool = False, directory: str | Path | None = None) -> dict:
    """All replay figures as one JSON-able dict."""
    scale = 4 if quick else 1
    # RSS first, before other benchmarks leave freed-but-resident heap pages that would hide growth.
    rss = bench_rss(directory=directory)
    return {
        "machine": machine(),
        "sum_tree": bench_sum_tree(repeats=2000 // scale),
        "rank": bench_rank(repeats=50 // scale),
        "storage": [
            bench_storage(224, 224, writes=2000 // scale, reads=300 // scale, directory=directory),
            bench_storage(112, 112, writes=4000 // scale, reads=600 // scale, directory=directory),
        ],
        "rss": rss,
    }


def _mb(value: float) -> str:
    return f"{value / 1e6:9.1f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="fewer repeats (about 4× faster)")
    parser.add_argument("--dir", default=None, help="where temporary replay files go (default: system temp)")
    parser.add_argument("--out", default="benchmarks/results/replay.json", help="JSON output path")
    args = parser.parse_args(argv)
    results = run(quick=args.quick, directory=args.dir)

    tree = results["sum_tree"]
    both = tree["sample_plus_update"]
    print(
        f"SumTree @ {tree['capacity']:,}, batch {tree['batch_size']}: sample+update mean {both['mean_us']:.0f} µs, "
        f"median {both['median_us']:.0f} µs, p99 {both['p99_us']:.0f} µs (target < 1000 µs: "
        f"{'met' if tree['meets_target'] else 'MISSED'}); sample {tree['sample']['median_us']:.0f} µs, "
        f"update {tree['update']['median_us']:.0f} µs; build {tree['build_s'] * 1e3:.0f} ms"
    )
    rank = results["rank"]["sample_plus_update"]
    print(
        f"Rank mode @ {results['rank']['capacity']:,}: sample (incl. re-sort) + update median "
        f"{rank['median_us'] / 1e3:.1f} ms; first sort {results['rank']['first_sort_s'] * 1e3:.0f} ms"
    )
    print("\nStorage            write tr/s   write MB/s   read tr/s (decoded)   read tr/s (raw)")
    for row in results["storage"]:
        print(
            f"  {row['height']}×{row['width']:<10} {row['write_transitions_per_s']:10.0f} {row['write_mb_per_s']:12.0f} "
            f"{row['read_transitions_per_s_decoded']:21.0f} {row['read_transitions_per_s_raw']:17.0f}"
        )
    print(
        "\nRSS vs capacity (112×112)   files GB   trees MB   RSS +MB create   RSS +MB after writes   anon +MB"
    )
    for row in results["rss"]:
        if "skipped" in row:
            print(f"  {row['capacity']:>9,}  skipped: {row['skipped']}")
            continue
        print(
            f"  {row['capacity']:>9,}  {row['file_bytes'] / 1e9:17.1f} {_mb(row['tree_bytes']):>10} "
            f"{_mb(row['rss_growth_create_bytes']):>16} "
            f"{_mb(row['rss_growth_after_writes_bytes']):>22} {_mb(row['rss_anon_growth_after_writes_bytes']):>10}"
        )
    path = write_json(args.out, results)
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
