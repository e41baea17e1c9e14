"""Calibration accuracy on synthetic data: how far the fitted camera pose and depth scale land from the truth
for the noise a RealSense and a checkerboard detector give, over many random draws.

    python -m benchmarks.speed.bench_calibration [--draws 200] [--parts synthetic,fake-cell]
        [--out benchmarks/results/calibration.json]

A camera 0.55 m over VPG's workspace, tilted 12°, whose depth reads 3 % short; the board's centre at a
4 × 4 × 3 grid (48 poses); per noise level (pixel σ, depth σ) and draw: the translation error (mm), the
rotation error (°) and the depth-scale error of :func:`pushgrasp.real.calibration.fit_calibration`. The
target (the real work cell's): within 1 mm and 0.1° at the expected noise (0.2 px, 0.5 mm).

``fake-cell``: the whole of ``pushgrasp real calibrate`` on the fake cell — the simulated UR5 carries the
rendered 4 × 4 board through the default grid past the simulated D435, the corner detector finds it, the fit
runs — against the simulated camera's true pose: with the board where the plan says, and with the board
mis-measured by (6, −8) mm, fitted (ours, the tool turning) and taken as measured at one yaw (VPG's way).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.common import machine, write_json
from pushgrasp.real.calibration import fit_calibration, pose_error, synthetic_observations

K = np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])  # a D435's colour stream, 640×480
DEPTH_ERROR = 1.03
NOISE = [(0.1, 0.00025), (0.2, 0.0005), (0.5, 0.001), (1.0, 0.002)]  # (px, m); the second is the expected


def camera_pose() -> np.ndarray:
    axis = np.array([1.0, 0.3, 0.0]) / math.hypot(1.0, 0.3)
    a = math.radians(12)
    x = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    pose = np.eye(4)
    pose[:3, :3] = (np.eye(3) + math.sin(a) * x + (1 - math.cos(a)) * x @ x) @ np.diag([1.0, -1.0, -1.0])
    pose[:3, 3] = [-0.5, 0.05, 0.55]
    return pose


def bench_synthetic(draws: int) -> list[dict]:
    truth = camera_pose()
    rows = []
    for pixel_noise, depth_noise in NOISE:
        rng = np.random.default_rng(0)
        mm, deg, scale = [], [], []
        for _ in range(draws):
            obs = synthetic_observations(truth, K, rng, DEPTH_ERROR, pixel_noise, depth_noise)
            fit = fit_calibration(*obs, K)
            t, r = pose_error(fit.pose, truth)
            mm.append(1000 * t)
            deg.append(r)
            scale.append(abs(fit.depth_scale - DEPTH_ERROR) / DEPTH_ERROR)
        row = {
            "pixel_noise_px": pixel_noise,
            "depth_noise_mm": 1000 * depth_noise,
            "translation_mm": {
                "mean": float(np.mean(mm)),
                "p95": float(np.percentile(mm, 95)),
                "max": max(mm),
            },
            "rotation_deg": {
                "mean": float(np.mean(deg)),
                "p95": float(np.percentile(deg, 95)),
                "max": max(deg),
            },
            "depth_scale_rel_error": {"mean": float(np.mean(scale)), "max": max(scale)},
        }
        rows.append(row)
        print(
            f"noise {pixel_noise} px, {1000 * depth_noise:g} mm: translation mean {row['translation_mm']['mean']:.3f} "
            f"/ max {row['translation_mm']['max']:.3f} mm, rotation mean {row['rotation_deg']['mean']:.4f} / max "
            f"{row['rotation_deg']['max']:.4f} °, depth scale max error {100 * row['depth_scale_rel_error']['max']:.3f} %"
        )
    return rows


def bench_fake_cell() -> list[dict]:
    from pushgrasp.real.arm import URArm
    from pushgrasp.real.calibrate import CalibrationPlan, calibrate
    from pushgrasp.real.camera import RealSenseCamera
    from pushgrasp.real.fakes.world import BOARD_OFFSET, FakeWorld
    from pushgrasp.real.safety import SafetyLimits

    error = np.array([0.006, -0.008, 0.0])
    turns = CalibrationPlan(BOARD_OFFSET).yaws
    cases = [("board where the plan says", np.zeros(3), turns, True),
             ("board mis-measured by (6, -8) mm, offset fitted", error, turns, True),
             ("board mis-measured by (6, -8) mm, one yaw, offset as measured (VPG)", error, (0.0,), False)]  # fmt: skip
    rows = []
    for name, shift, yaws, fit_offset in cases:
        world = FakeWorld(num_objects=0, board_offset=np.add(BOARD_OFFSET, shift))
        try:
            arm = URArm("127.0.0.1", SafetyLimits(), rtde=world.ur.modules(), report=lambda _: None)
            skipped: list[str] = []
            start = time.perf_counter()
            fit = calibrate(arm, RealSenseCamera(rs=world.realsense), CalibrationPlan(BOARD_OFFSET, yaws=yaws, fit_offset=fit_offset),
                            report=skipped.append)  # fmt: skip
            wall = time.perf_counter() - start
            metres, deg = pose_error(fit.pose, world.calibration.pose)
            mm = 1000 * metres
        finally:
            world.close()
        offset_mm = 1000 * float(np.linalg.norm(np.subtract(fit.board_offset, np.add(BOARD_OFFSET, shift))))
        rows.append({"case": name, "poses": fit.points, "skipped": len(skipped), "translation_mm": mm,
                     "rotation_deg": deg, "depth_scale": fit.depth_scale, "rmse_mm": 1000 * fit.rmse,
                     "board_offset_error_mm": offset_mm, "wall_s": wall})  # fmt: skip
        print(f"fake cell, {name}: {fit.points} poses ({len(skipped)} skipped), translation {mm:.2f} mm, rotation "
              f"{deg:.3f}°, depth scale {fit.depth_scale:.4f}, residual {1000 * fit.rmse:.2f} mm, board offset off "
              f"by {offset_mm:.2f} mm, {wall:.0f} s")  # fmt: skip
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--draws", type=int, default=200)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/calibration.json"))
    parser.add_argument(
        "--parts", default="synthetic,fake-cell", help="synthetic, fake-cell (comma-separated)"
    )
    args = parser.parse_args()
    parts = args.parts.split(",")
    unknown = sorted(set(parts) - {"synthetic", "fake-cell"})
    if unknown:
        parser.error(f"--parts: unknown {unknown}; expected synthetic, fake-cell")
    report = {"machine": machine(), "command": " ".join(sys.argv), "draws": args.draws, "poses": 48,
              "depth_error": DEPTH_ERROR}  # fmt: skip
    if "synthetic" in parts:
        report["rows"] = bench_synthetic(args.draws)
    if "fake-cell" in parts:
        report["fake_cell"] = bench_fake_cell()
    write_json(args.out, report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
