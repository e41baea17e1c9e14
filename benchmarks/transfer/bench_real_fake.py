"""The real path end to end on the fake cell, as a user rehearses it (docs/REAL_ROBOT.md, First run):

    python -m benchmarks.transfer.bench_real_fake [--checkpoint default] [--objects 10] [--trials 3] [--seed 0]
        [--fake-table grey|wood] [--depth-filter NAME] [--work-dir runs/bench-real-fake]
        [--out benchmarks/results/real_fake.json]

1. ``pushgrasp real calibrate --fake-hardware`` — the simulated UR5 carries the rendered board through the
   default grid; the fitted calibration is compared with the simulated camera's true pose;
2. ``pushgrasp real run --fake-hardware --calibration <that file> --checkpoint default`` — ``--trials`` tables
   of ``--objects`` blocks: RealSense frames → calibrated heightmap → Q-maps → pixel → UR pose → safety checks
   → ``moveL`` over the fake RTDE → gripper commands over the fake URCap socket → grasp detected.

Writes the run's ``result.json`` (evaluate's format) with the calibration's errors and the wall times.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from benchmarks.common import machine, pushgrasp, write_json
from pushgrasp.perception.depth_filter import DEPTH_FILTERS
from pushgrasp.real.calibration import Calibration, pose_error
from pushgrasp.real.fakes.world import FakeWorld


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--checkpoint", default="default")
    parser.add_argument("--objects", type=int, default=10)
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fake-table", default="grey", help="the fake cell's table: grey (default) or wood")
    parser.add_argument(
        "--depth-filter", choices=DEPTH_FILTERS, help="passed to real run (default: the model's)"
    )
    parser.add_argument("--work-dir", type=Path, default=Path("runs/bench-real-fake"))
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/real_fake.json"))
    args = parser.parse_args()
    args.work_dir.mkdir(parents=True, exist_ok=True)
    path = args.work_dir / "calibration.json"
    calibrate = [
        "real",
        "calibrate",
        "--fake-hardware",
        "--fake-table",
        args.fake_table,
        "--out",
        path,
        "--yes",
    ]
    calibrate_s = pushgrasp(*calibrate)
    fitted = Calibration.load(path)
    world = FakeWorld(num_objects=0, table=args.fake_table)
    truth = world.calibration.pose
    world.close()
    metres, degrees = pose_error(fitted.pose, truth)
    calibration = {
        "command": " ".join(map(str, calibrate)),
        "wall_s": calibrate_s,
        "poses": fitted.points,
        "rmse_mm": 1000 * fitted.rmse,
        "translation_error_mm": 1000 * metres,
        "rotation_error_deg": degrees,
        "depth_scale": fitted.depth_scale,
    }
    print(f"calibration: {calibration['translation_error_mm']:.2f} mm, {calibration['rotation_error_deg']:.3f}° "
          f"from the true pose; {calibrate_s:.0f} s")  # fmt: skip
    out = args.work_dir / "run"
    run = ["real", "run", "--fake-hardware", "--fake-table", args.fake_table, "--calibration", path, "--checkpoint", args.checkpoint, "--objects",
           args.objects, "--trials", args.trials, "--seed", args.seed, "--out", out, "--yes"]  # fmt: skip
    if args.depth_filter:
        run += ["--depth-filter", args.depth_filter]
    run_s = pushgrasp(*run)
    result = json.loads((out / "result.json").read_text())
    trials = result["trials"]
    summary = {
        "cleared": sum(t["cleared"] for t in trials),
        "trials": len(trials),
        "grasp_successes": sum(t["grasp_successes"] for t in trials),
        "grasp_attempts": sum(t["grasp_attempts"] for t in trials),
        "actions": sum(t["actions"] for t in trials),
    }
    print(f"run: {summary['cleared']}/{summary['trials']} tables cleared, grasps {summary['grasp_successes']}/"
          f"{summary['grasp_attempts']}, {summary['actions']} actions; {run_s:.0f} s")  # fmt: skip
    write_json(args.out, {"machine": machine(), "calibration": calibration,
                          "run": {"command": " ".join(map(str, run)), "wall_s": run_s, **summary, "result": result}})  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
