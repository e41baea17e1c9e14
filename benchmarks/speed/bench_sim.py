"""Simulator benchmark: scene reset, heightmaps, primitives per second, scripted grasp success.

    python -m benchmarks.speed.bench_sim [--quick] [--out benchmarks/results/sim.json]

Prints a table and writes JSON. Targets on the 2-core development machine: floating gripper ≥ 5
primitives per second including the heightmap, UR5 ≥ 2 per second; scripted centroid grasps on VPG's
blocks ≥ 95 % success.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.common import machine, time_calls, write_json
from pushgrasp.agents.heuristic import HeuristicPolicy
from pushgrasp.agents.policy import GRASP, PUSH
from pushgrasp.sim import primitives
from pushgrasp.sim.camera_render import heightmap_from_camera, render_orthographic_heightmap
from pushgrasp.sim.objects import extents, spawn_object
from pushgrasp.sim.scenes import remove_objects, settle
from pushgrasp.sim.workcell import WorkCell, WorkCellConfig


def bench_robot(robot: str, resolution: float, scenes: int, actions_per_scene: int, seed: int) -> dict:
    """Reset, heightmap and primitive timings for one robot on 10-object random scenes."""
    cell = WorkCell(WorkCellConfig(robot=robot, resolution=resolution))
    rng = np.random.default_rng(seed)
    policy = HeuristicPolicy(resolution=resolution)
    try:
        reset = time_calls(lambda: cell.reset_scene(rng, num_objects=10), scenes)
        ortho = time_calls(lambda: render_orthographic_heightmap(cell.client, cell.workspace), 10)
        camera = time_calls(lambda: heightmap_from_camera(cell.client, cell.camera, cell.workspace), 5)
        per_primitive: dict[int, list[float]] = {PUSH: [], GRASP: []}
        sim_seconds: dict[int, list[float]] = {PUSH: [], GRASP: []}
        grasp_successes = 0
        for _ in range(scenes):
            cell.reset_scene(rng, num_objects=10)
            color, depth = cell.observe()
            for _ in range(actions_per_scene):
                action = policy.act({"color": color, "depth": depth}, rng)
                # Alternate forced pushes with the heuristic's choice so both primitives get timed.
                primitive = (
                    action.primitive if len(per_primitive[PUSH]) >= len(per_primitive[GRASP]) else PUSH
                )
                start = time.perf_counter()
                outcome = cell.execute(primitive, action.rotation, action.row, action.col, depth)
                color, depth = cell.observe()  # the next decision's heightmap is part of the cost
                per_primitive[primitive].append(time.perf_counter() - start)
                sim_seconds[primitive].append(outcome.sim_seconds)
                grasp_successes += int(outcome.grasp_success)
                if cell.objects_left == 0:
                    break
        all_times = per_primitive[PUSH] + per_primitive[GRASP]
        return {
            "robot": robot,
            "resolution_m": resolution,
            "heightmap_shape": list(cell.workspace.shape),
            "reset_10_objects": reset,
            "heightmap_ortho": ortho,
            "heightmap_camera": camera,
            "grasp_wall_s": float(np.mean(per_primitive[GRASP])) if per_primitive[GRASP] else None,
            "push_wall_s": float(np.mean(per_primitive[PUSH])) if per_primitive[PUSH] else None,
            "grasp_sim_s": float(np.mean(sim_seconds[GRASP])) if sim_seconds[GRASP] else None,
            "push_sim_s": float(np.mean(sim_seconds[PUSH])) if sim_seconds[PUSH] else None,
            "primitives": len(all_times),
            "primitives_per_second": len(all_times) / sum(all_times),
            "heuristic_grasp_success": grasp_successes / max(1, len(per_primitive[GRASP])),
        }
    finally:
        cell.close()


def minor_axis_angle(spec, yaw: float) -> float | None:
    """World angle across the narrower horizontal side of an upright object rotated by ``yaw``."""
    size = extents(spec)
    if size is None:
        return None
    return yaw + (0.0 if size[0] <= size[1] else math.pi / 2)


def bench_scripted_grasps(robot: str, object_set: str, yaws: int, seed: int, resolution: float) -> dict:
    """Grasp each object of a set alone on the table, at its centroid across its minor axis."""
    cell = WorkCell(WorkCellConfig(robot=robot, object_set=object_set, resolution=resolution))
    rng = np.random.default_rng(seed)
    results: dict[str, list[bool]] = {}
    try:
        cx, cy = cell.workspace.center
        for spec in cell.object_set:
            size = extents(spec)
            if size is None:
                continue
            for k in range(yaws):
                yaw = k * math.pi / yaws + rng.uniform(-0.1, 0.1)
                quat = cell.client.getQuaternionFromEuler([0.0, 0.0, yaw])
                body = spawn_object(cell.client, spec, (cx, cy, size[2] / 2 + 0.002), quat)
                settle(cell.client, [body], max_steps=240)
                cell.robot.park()
                _, depth = render_orthographic_heightmap(cell.client, cell.workspace)
                position = cell.client.getBasePositionAndOrientation(body)[0]
                angle = minor_axis_angle(spec, yaw)
                result = primitives.grasp(
                    cell.client, cell.robot, cell.workspace, depth, position[:2], angle, [body]
                )
                results.setdefault(spec.name, []).append(bool(result.success))
                cell.client.removeBody(body)
                cell.robot.park()
        total = [ok for oks in results.values() for ok in oks]
        return {
            "robot": robot,
            "object_set": object_set,
            "per_object": {name: float(np.mean(oks)) for name, oks in results.items()},
            "success": float(np.mean(total)) if total else None,
            "attempts": len(total),
        }
    finally:
        remove_objects(cell.client, cell.objects)
        cell.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/sim.json"))
    parser.add_argument("--quick", action="store_true", help="fewer scenes (a smoke run)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resolution", type=float, default=0.002)
    args = parser.parse_args(argv)
    scenes, actions, yaws = (1, 4, 2) if args.quick else (5, 10, 8)

    report = {
        "machine": machine(),
        "command": "python -m benchmarks.speed.bench_sim" + (" --quick" if args.quick else ""),
    }
    report["robots"] = [
        bench_robot(r, args.resolution, scenes, actions, args.seed) for r in ("floating", "ur5")
    ]
    report["scripted_grasps"] = [
        bench_scripted_grasps(r, "blocks", yaws, args.seed, args.resolution) for r in ("floating", "ur5")
    ]
    write_json(args.out, report)

    print(
        f"{'robot':<9} {'reset10 s':>9} {'ortho ms':>9} {'camera ms':>9} {'grasp s':>8} {'push s':>8} {'prim/s':>7}"
    )
    for r in report["robots"]:
        print(
            f"{r['robot']:<9} {r['reset_10_objects']['mean_s']:>9.3f} {1000 * r['heightmap_ortho']['mean_s']:>9.1f} "
            f"{1000 * r['heightmap_camera']['mean_s']:>9.1f} {r['grasp_wall_s'] or 0:>8.3f} {r['push_wall_s'] or 0:>8.3f} "
            f"{r['primitives_per_second']:>7.2f}"
        )
    for g in report["scripted_grasps"]:
        print(
            f"scripted centroid grasps, {g['robot']}, {g['object_set']}: {100 * g['success']:.1f} % of {g['attempts']}"
        )
    print(f"JSON written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
