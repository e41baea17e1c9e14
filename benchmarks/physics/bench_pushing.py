"""Does pushing pay in this simulator? VPG's heuristic with and without pushes on generated arrangements.

    python -m benchmarks.physics.bench_pushing [--scenes 21] [--kinds pack,grid,side-by-side] [--out benchmarks/results/pushing.json]

The same seeded scenes (``arranged-<kind>``, kinds taking turns, scene ``i`` from reset seed ``seed + i``)
and the same policy seeds run in each setting:

* ``pushes`` — the heuristic as VPG wrote it: grasp where the grasp rule holds, else push where the push
  rule holds;
* ``grasp-only`` — ``HeuristicPolicy(allow_push=False)``: the grasp rule, else a grasp at the highest point;
* ``push-after-miss`` — the heuristic, but the action after a failed grasp is its best push. VPG's heuristic
  has no memory: wherever its grasp rule holds it never pushes, even where the grasp just failed;
* ``clear-grasp-else-push`` — a scripted "push the pack apart, then grasp": grasp where the grasp rule holds
  and the open pads clear the neighbours the heightmap shows (``HeuristicPolicy(clear_grasps=True)``), else
  the push rule's best push.

At most ``--max-actions`` actions per trial. Prints and writes completion, grasp success and action
efficiency (``pushgrasp.evaluation.metrics``, ours, percent), objects cleared, pushes and actions per
trial, VPG's push-then-grasp success (grasps right after a push), overall and per kind, and each pushing
setting's ratios to grasp-only.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.common import machine, write_json
from pushgrasp.agents.heuristic import HeuristicPolicy, heuristic_maps
from pushgrasp.agents.policy import GRASP, PUSH, Action
from pushgrasp.agents.rollout import EpisodeStats, run_episode, summarize
from pushgrasp.evaluation.metrics import push_then_grasp
from pushgrasp.sim.arranged import ARRANGED, ARRANGEMENTS
from pushgrasp.sim.env import PushGraspEnv
from pushgrasp.sim.testcases import vpg_test_case_paths

SETTINGS = ("pushes", "grasp-only", "push-after-miss", "clear-grasp-else-push")
VPG_CASES = "vpg-cases"
"""A kind beside the arrangements: VPG's 11 hard cases, trial i playing case i mod 11."""
RATIO_KEYS = ("completion", "grasp_success", "action_efficiency", "objects_cleared")


class PushAfterMiss:
    """VPG's heuristic, except that right after a failed grasp it takes the best push, where one is valid."""

    def __init__(self, base: HeuristicPolicy) -> None:
        self.base = base
        self.missed = False

    def act(self, obs: dict[str, np.ndarray], rng: np.random.Generator) -> Action:
        if self.missed:
            push, _ = heuristic_maps(obs["depth"], self.base.resolution, self.base.num_rotations)
            if push.max() > 0:
                k, r, c = np.unravel_index(int(np.argmax(push)), push.shape)
                return Action(PUSH, int(k), int(r), int(c))
        return self.base.act(obs, rng)


def make_policy(setting: str, resolution: float, num_rotations: int) -> HeuristicPolicy | PushAfterMiss:
    heuristic = HeuristicPolicy(
        resolution,
        num_rotations,
        allow_push=setting != "grasp-only",
        clear_grasps=setting == "clear-grasp-else-push",
    )
    return PushAfterMiss(heuristic) if setting == "push-after-miss" else heuristic


def run_trial(
    env: PushGraspEnv, policy: HeuristicPolicy | PushAfterMiss, kind: str, seed: int
) -> EpisodeStats:
    """One trial through the evaluator's runner, the same policy stream (seed 10,000 + ``seed``) in every
    setting; ``PushAfterMiss`` learns of each failed grasp from the step's ``info``."""

    def note_miss(action: Action, _obs, _reward: float, info: dict) -> None:
        if isinstance(policy, PushAfterMiss):
            policy.missed = action.primitive == GRASP and not info["grasp_success"]

    if isinstance(policy, PushAfterMiss):
        policy.missed = False
    if kind == VPG_CASES:  # trial i plays VPG's case i mod 11
        path = vpg_test_case_paths()[seed % len(vpg_test_case_paths())]
        scene, options = path.stem, {"scene": "case", "case_file": str(path)}
    else:
        scene = f"{ARRANGED}-{kind}"
        options = {"scene": scene}
    stats, _ = run_episode(
        env, policy, seed, options, policy_seed=10_000 + seed, scene=scene, on_step=note_miss
    )
    return stats


def figures(episodes: list[EpisodeStats]) -> dict[str, float]:
    out = summarize(episodes)
    out["objects_cleared"] = (
        100.0 * sum(e.grasp_successes for e in episodes) / max(1, sum(e.objects for e in episodes))
    )
    out["pushes_per_trial"] = float(np.mean([e.pushes for e in episodes]))
    out["push_then_grasp"], out["grasps_after_pushes"] = push_then_grasp(episodes)
    out["actions_per_trial"] = float(np.mean([e.actions for e in episodes]))
    out["trials"] = len(episodes)
    return out


def parse_list(text: str, valid, what: str, parser: argparse.ArgumentParser) -> list[str]:
    items = [v.strip() for v in text.split(",") if v.strip()]
    bad = [v for v in items if v not in valid]
    if bad or not items:
        parser.error(f"unknown or no {what} {bad}; expected some of {list(valid)}")
    return items


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--scenes", type=int, default=21)
    parser.add_argument("--kinds", default="pack,grid,side-by-side", help=f"of {[*ARRANGEMENTS, VPG_CASES]}")
    parser.add_argument("--settings", default=",".join(SETTINGS), help=f"of {list(SETTINGS)}")
    parser.add_argument("--objects", type=int, default=10)
    parser.add_argument("--max-actions", type=int, default=30)
    parser.add_argument("--resolution", type=float, default=0.002)
    parser.add_argument("--robot", default="floating")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/pushing.json"))
    args = parser.parse_args(argv)
    kinds = parse_list(args.kinds, [*ARRANGEMENTS, VPG_CASES], "kinds", parser)
    settings = parse_list(args.settings, SETTINGS, "settings", parser)

    env = PushGraspEnv(
        robot=args.robot, num_objects=args.objects, resolution=args.resolution, max_actions=args.max_actions
    )
    report: dict = {
        "machine": machine(),
        "command": "python -m benchmarks.physics.bench_pushing "
        + " ".join(sys.argv[1:] if argv is None else argv),
        **{k: getattr(args, k) for k in ("scenes", "objects", "max_actions", "resolution", "robot", "seed")},
        "kinds": kinds,
        "settings": {},
    }
    try:
        for setting in settings:
            policy = make_policy(setting, args.resolution, env.num_rotations)
            start = time.perf_counter()
            trials = [
                run_trial(env, policy, kinds[i % len(kinds)], args.seed + i) for i in range(args.scenes)
            ]
            report["settings"][setting] = {
                **figures(trials),
                "per_kind": {
                    k: figures([t for i, t in enumerate(trials) if kinds[i % len(kinds)] == k]) for k in kinds
                },
                "wall_s": time.perf_counter() - start,
                "trials_detail": [t.as_dict() for t in trials],
            }
    finally:
        env.close()
    if "grasp-only" in report["settings"]:
        base = report["settings"]["grasp-only"]
        report["ratios_over_grasp_only"] = {
            setting: {k: (figs[k] / base[k] if base[k] else None) for k in RATIO_KEYS}
            for setting, figs in report["settings"].items()
            if setting != "grasp-only"
        }
    write_json(args.out, report)

    print(
        f"{args.scenes} scenes ({', '.join(kinds)}), {args.objects} objects, ≤ {args.max_actions} actions, {args.robot}"
    )
    print(
        f"{'setting':<16} {'kind':<13} {'complete %':>10} {'grasp %':>8} {'effic. %':>8} {'cleared %':>9} "
        f"{'pushes':>7} {'actions':>7} {'push→grasp %':>12}"
    )
    for setting, figs in report["settings"].items():
        for kind, f in [("all", figs), *figs["per_kind"].items()]:
            print(
                f"{setting:<16} {kind:<13} {f['completion']:>10.1f} {f['grasp_success']:>8.1f} "
                f"{f['action_efficiency']:>8.1f} {f['objects_cleared']:>9.1f} {f['pushes_per_trial']:>7.2f} "
                f"{f['actions_per_trial']:>7.1f} "
                + (f"{f['push_then_grasp']:>12.1f}" if f["push_then_grasp"] is not None else f"{'–':>12}")
            )
    for setting, ratio in report.get("ratios_over_grasp_only", {}).items():
        shown = ", ".join(f"{k} {v:.2f}" if v is not None else f"{k} n/a" for k, v in ratio.items())
        print(f"{setting} / grasp-only: {shown}")
    print(f"JSON written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
