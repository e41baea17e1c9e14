"""Calibration accuracy on synthetic data: how far the fitted camera pose and depth scale land from the truth
for the noise a RealSense and a checkerboard detector give, over many random draws.

    python benchmarks/bench_calibration.py [--draws 200] [--out benchmarks/results/calibration.json]

A camera 0.55 m over VPG's workspace, tilted 12°, whose depth reads 3 % short; the board's centre at a
4 × 4 × 3 grid (48 poses); per noise level (pixel σ, depth σ) and draw: the translation error (mm), the
rotation error (°) and the depth-scale error of :func:`pushgrasp.real.calibration.fit_calibration`. The
target (issue 13): within 1 mm and 0.1° at the expected noise (0.2 px, 0.5 mm).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_json
from pushgrasp.real.calibration import fit_calibration, synthetic_observations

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


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--draws", type=int, default=200)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/calibration.json"))
    args = parser.parse_args()
    truth = camera_pose()
    rows = []
    for pixel_noise, depth_noise in NOISE:
        rng = np.random.default_rng(0)
        mm, deg, scale = [], [], []
        for _ in range(args.draws):
            obs = synthetic_observations(truth, K, rng, DEPTH_ERROR, pixel_noise, depth_noise)
            fit = fit_calibration(*obs, K)
            mm.append(1000 * float(np.linalg.norm(fit.pose[:3, 3] - truth[:3, 3])))
            cos = (np.trace(fit.pose[:3, :3].T @ truth[:3, :3]) - 1) / 2
            deg.append(math.degrees(math.acos(min(1.0, max(-1.0, cos)))))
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
    write_json(args.out, {"machine": machine(), "command": " ".join(sys.argv), "draws": args.draws,
                          "poses": 48, "depth_error": DEPTH_ERROR, "rows": rows})  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
