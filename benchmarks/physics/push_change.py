"""Do pushes change the scene? Two views of VPG's change signal (``push_changed_scene``, the only push reward
VPG's learner gets):

* ``--logs LOG ...``: in training logs (``log.csv`` or ``log.csv.gz``), the pushes that changed the scene per
  bin of ``--bin`` iterations, all and greedy: when (if ever) a learner found pushes that pay;
* ``--probe N``: N scenes of a preset's training mix, 8 random pushes each from a random start — on an
  occupied cell (``--start occupied``, ME-DQN's exploration), beside an object (``--start beside``: free,
  within the agent's ``push_mask_radius`` of one) or anywhere (``--start any``) — at a random
  rotation: how often the primitive itself changes the scene, so a learner's rate has a floor to be read
  against. The simulator is whichever ``pushgrasp`` is imported (``PYTHONPATH`` picks an older one).

    python -m benchmarks.physics.push_change --logs docs/results/contact/vpg-s1/log.csv.gz --bin 250
    python -m benchmarks.physics.push_change --probe 10 --start occupied --out benchmarks/results/push-probe.json
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

import numpy as np

from benchmarks.common import write_report
from pushgrasp.agents.policy import PUSH
from pushgrasp.evaluation.plots import log_rows
from pushgrasp.perception.action_masks import valid_actions

PUSHES_PER_SCENE = 8
STARTS = ("occupied", "beside", "any")


def log_bins(rows: list[dict[str, str]], width: int) -> list[dict[str, int]]:
    """Per bin of ``width`` iterations: pushes, of them changed, greedy pushes, of them changed."""
    bins: dict[int, collections.Counter] = collections.defaultdict(collections.Counter)
    for row in rows:
        if row["primitive"] != "push":
            continue
        b = bins[int(row["iteration"]) // width]
        changed = row["push_changed_scene"] == "1"
        b["pushes"] += 1
        b["changed"] += changed
        if row["explored"] == "0":
            b["greedy"] += 1
            b["greedy_changed"] += changed
    return [{"start": k * width, **dict(bins[k])} for k in sorted(bins)]


def start_cells(depth: np.ndarray, start: str, occupied_height: float, radius_cells: int) -> np.ndarray:
    """Flat indices a random push may start from: any cell, an occupied one, or one beside an object (free,
    within ``radius_cells`` of a cell above ``occupied_height``: the push mask less the objects, as ME-DQN's
    ``"beside"`` ε)."""
    occupied = depth > occupied_height
    if start == "any":
        return np.arange(depth.size)
    if start == "occupied":
        return np.flatnonzero(occupied)
    push = valid_actions(depth, occupied_height, radius_cells)[PUSH]
    return np.flatnonzero(push & ~occupied)


def probe(scenes: int, start: str, preset_name: str, seed: int) -> dict:
    import torch

    from pushgrasp.config.presets import preset
    from pushgrasp.sim.settings import env_from

    torch.set_num_threads(1)
    config = preset(preset_name)
    env = env_from(config.env, config.network.rotations, max_actions=1000)
    push_radius = round(config.agent.push_mask_radius / config.env.resolution)
    rng = np.random.default_rng(seed)
    by_scene: dict[str, list[int]] = collections.defaultdict(lambda: [0, 0])
    reasons: collections.Counter = collections.Counter()
    for episode in range(scenes):
        obs, info = env.reset(seed=100 + episode)
        scene = str(info.get("scene"))
        for _ in range(PUSHES_PER_SCENE):
            depth = obs["depth"]
            cells = start_cells(depth, start, config.agent.occupied_height, push_radius)
            if cells.size == 0:
                break
            row, col = divmod(int(cells[rng.integers(cells.size)]), depth.shape[1])
            action = np.array([0, int(rng.integers(config.network.rotations)), row, col])
            obs, _, terminated, _, info = env.step(action)
            changed = bool(info["push_changed_scene"])
            by_scene[scene][0] += changed
            by_scene[scene][1] += 1
            reasons[f"{info.get('reason')}, {'changed' if changed else 'unchanged'}"] += 1
            if terminated:
                break
    env.close()
    changed = sum(v[0] for v in by_scene.values())
    total = sum(v[1] for v in by_scene.values())
    return {
        "preset": preset_name,
        "start": start,
        "scenes": scenes,
        "seed": seed,
        "pushes": total,
        "changed": changed,
        "changed_pct": 100.0 * changed / total if total else None,
        "by_scene": {k: {"changed": v[0], "pushes": v[1]} for k, v in sorted(by_scene.items())},
        "reasons": dict(reasons),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--logs", nargs="*", type=Path, default=[], help="training logs (log.csv[.gz])")
    parser.add_argument("--bin", type=int, default=250, help="iterations per bin of --logs")
    parser.add_argument("--probe", type=int, default=0, help="scenes of random pushes (0: none)")
    parser.add_argument("--start", choices=STARTS, default="occupied")
    parser.add_argument("--preset", default="fast")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    if args.bin < 1:
        parser.error(f"--bin must be >= 1, got {args.bin}")
    if args.probe < 0:
        parser.error(f"--probe must be >= 0, got {args.probe}")
    if not args.logs and not args.probe:
        parser.error("nothing to do: give --logs and/or --probe N")
    missing = [str(p) for p in args.logs if not p.is_file()]
    if missing:
        parser.error(f"no such log: {', '.join(missing)}")
    report: dict = {"logs": {}}
    for path in args.logs:
        bins = log_bins(log_rows(path), args.bin)
        report["logs"][str(path)] = bins
        cells = " ".join(f"{b.get('changed', 0)}/{b.get('pushes', 0)}" for b in bins)
        print(f"{path}: pushes that changed the scene per {args.bin} iterations: {cells}")
    if args.probe:
        report["probe"] = result = probe(args.probe, args.start, args.preset, args.seed)
        print(
            f"random pushes ({args.start} start, {args.preset} training scenes): "
            f"{result['changed']}/{result['pushes']} changed the scene ({result['changed_pct']:.1f} %)"
        )
        for scene, v in result["by_scene"].items():
            print(f"  {scene:<24} {v['changed']}/{v['pushes']}")
    if args.out:
        write_report(args.out, **report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
