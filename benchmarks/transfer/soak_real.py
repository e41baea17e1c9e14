"""A soak of the real path on the fake hardware: ``pushgrasp real run`` again and again with the calibration
file, the ``--cell`` file or the gripper's link spoilt in turn at a random point — a file cut short, a byte
changed, a value replaced; the gripper answering noise or hanging up at its N-th line.

    python -m benchmarks.transfer.soak_real --runs 20 --seed 0 --out benchmarks/results/soak_real.json

Each run starts over an ``--out`` that holds a real result. What must hold, counted per run: no traceback;
an exit of 0 (the spoilt file still made sense, or the link broke after the trials), 1 (a device stopped
the run) or 2 (a bad file, refused); no action taken after a bad file was read (no per-action line); the
earlier result kept unless a trial finished.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.common import machine, write_json

RUN = [
    "real",
    "run",
    "--fake-hardware",
    "--agent",
    "heuristic",
    "--objects",
    "2",
    "--max-actions",
    "4",
    "--yes",
]
CELL = {"speed": 0.2, "descend_speed": 0.05, "push_speed": 0.05, "lift_speed": 0.1, "home": [-0.5, 0.35, 0.3]}
ACTION_LINE = " object(s) left"
"""Each action's stderr line ends so (``grasp at row …: …; 1 object(s) left``)."""


def _pushgrasp(args: list[str], env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pushgrasp", *args], capture_output=True, text=True,
                          timeout=600, env={**os.environ, **(env or {})})  # fmt: skip


def spoil(text: str, rng: random.Random) -> tuple[str, str]:
    """``text`` spoilt one way at a random point, and how."""
    way = rng.choice(("cut", "byte", "value"))
    if way == "cut":
        at = rng.randrange(len(text))
        return text[:at], f"cut at byte {at} of {len(text)}"
    if way == "byte":
        at = rng.randrange(len(text))
        return text[:at] + rng.choice('x]{,"\xff0-') + text[at + 1 :], f"byte {at} changed"
    data = json.loads(text)
    key = rng.choice(sorted(data))
    data[key] = rng.choice(["x", None, [], float("nan"), -1, 1e9, {"a": 1}])
    return json.dumps(data), f"{key!r} replaced with {data[key]!r}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    rng = random.Random(args.seed)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        calibration = root / "calibration.json"
        _pushgrasp(
            ["real", "calibrate", "--fake-hardware", "--out", str(calibration), "--yes"]
        ).check_returncode()
        good_calibration, good_cell = calibration.read_text(), json.dumps(CELL)
        real = root / "real"
        done = _pushgrasp([*RUN, "--calibration", str(calibration), "--out", str(real)])
        done.check_returncode()
        before = (real / "result.json").read_bytes()
        for index in range(args.runs):
            part = ("calibration", "cell", "gripper")[index % 3]
            out = root / f"out-{index:02d}"
            shutil.copytree(real, out)
            cal, cell = root / f"cal-{index:02d}.json", root / f"cell-{index:02d}.json"
            cal.write_text(good_calibration)
            cell.write_text(good_cell)
            env = {}
            if part == "gripper":
                kind, line = rng.choice(("garbage", "drop")), rng.randrange(1, 50)
                env["PUSHGRASP_FAKE_GRIPPER_FAULT"], how = f"{kind}:{line}", f"{kind} at line {line}"
            else:
                target, good = (cal, good_calibration) if part == "calibration" else (cell, good_cell)
                text, how = spoil(good, rng)
                target.write_bytes(text.encode("utf-8", errors="surrogateescape"))
            done = _pushgrasp([*RUN, "--calibration", str(cal), "--cell", str(cell), "--out", str(out)], env)
            kept = (out / "result.json").read_bytes() == before
            acted = ACTION_LINE in done.stderr
            said = [line for line in (done.stderr + done.stdout).splitlines() if line.startswith("pushgrasp")]
            row = {
                "run": index,
                "spoilt": part,
                "how": how,
                "rc": done.returncode,
                "traceback": "Traceback" in done.stderr,
                "acted": acted,
                "result_kept": kept,
                "message": said[-1] if said else "",
            }
            row["ok"] = (
                not row["traceback"]
                and row["rc"] in (0, 1, 2)
                and not (part != "gripper" and row["rc"] == 2 and acted)  # a refused file: nothing moved
                and (row["rc"] == 0 or kept)  # a run that stopped wrote no result over the real one
            )
            results.append(row)
            print(f"{index:2d} {part:11s} {how:40s} rc {row['rc']} {'ok' if row['ok'] else 'NOT OK'}: "
                  f"{row['message'][:110]}", flush=True)  # fmt: skip
    passed = sum(r["ok"] for r in results)
    print(f"{passed} of {len(results)} runs held; tracebacks: {sum(r['traceback'] for r in results)}")
    write_json(
        args.out, {"machine": machine(), "command": " ".join(sys.argv), "passed": passed, "runs": results}
    )
    return 0 if passed == len(results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
