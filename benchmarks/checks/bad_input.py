"""Careless and hostile inputs, each run as a user runs it: the exit status, the first line the command says,
whether a traceback was printed, and the seconds it took. Writes the table of ``docs/bad-input.md``.

    python -m benchmarks.checks.bad_input --out benchmarks/results/bad_input.json --markdown docs/bad-input-table.md

Every input is made in a temporary directory; nothing outside it is written (a real result there is
checked to survive a dry run).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import machine, write_json

REPO = Path(__file__).resolve().parents[2]
TINY = ["env.num_objects=2", "env.resolution=0.008", "env.max_actions=3", "network.rotations=4",
        "training.checkpoint_every=4", "training.eval_every=0", "training.tensorboard=false"]  # fmt: skip


def _files(root: Path) -> dict[str, Path]:
    """The bad files the rows below read."""
    made = {
        "nan_pose": {"format": "pushgrasp.calibration/1", "camera_pose": [[float("nan")] * 4] * 4},
        "bad_limits": {"limits": "x"},
        "bad_speed": {"speed": "fast"},
    }
    paths = {}
    for name, data in made.items():
        paths[name] = root / f"{name}.json"
        paths[name].write_text(json.dumps(data))
    paths["not_utf8"] = root / "not-utf8.json"
    paths["not_utf8"].write_bytes(b"\xff\xfe{")
    cases = root / "cases"
    cases.mkdir()
    (cases / "empty.txt").write_text("4.obj 0.5 0.5 0.5 -0.9 0.0 0.026 0 0 0\n")
    paths["empty_cases"] = cases
    probe = root / "run" / "probe"
    probe.mkdir(parents=True)
    (probe / "iter-00000010.json").write_text('{"a": 1}')
    paths["probe_run"] = root / "run"
    huge = root / "huge"
    huge.mkdir()
    (huge / "big.obj").write_text("v 0 0 0\nv 100 0 0\nv 0 100 0\nv 0 0 100\nf 1 2 3\nf 1 2 4\n")
    paths["huge_meshes"] = huge
    blocker = root / "a-file"
    blocker.write_text("")
    paths["blocker"] = blocker
    return paths


def rows(root: Path) -> list[tuple[str, list[str]]]:
    f = _files(root)
    out = root / "out"
    return [
        ("real run --dry-run over a real result",
         ["real", "run", "--fake-hardware", "--agent", "heuristic", "--objects", "3", "--max-actions", "2",
          "--out", str(out / "real"), "--dry-run"]),
        ("a replay smaller than learning_starts",
         ["train", "--iterations", "14", "--run-dir", str(out / "never"), "--no-progress", "--set", *TINY,
          "replay.capacity=4", "training.learning_starts=8"]),
        ("a replay.directory that cannot be made",
         ["train", "--iterations", "4", "--run-dir", str(out / "r"), "--no-progress", "--set", *TINY,
          f"replay.directory={f['blocker'] / 'replay'}"]),
        ("a case with no object on the table",
         ["evaluate", "--agent", "heuristic", "--protocol", "cases", "--cases", str(f["empty_cases"]),
          "--no-progress"]),
        ("a calibration file with a NaN pose",
         ["real", "run", "--fake-hardware", "--agent", "heuristic", "--out", str(out / "c"), "--yes",
          "--calibration", str(f["nan_pose"])]),
        ("a calibration file that is not text",
         ["real", "run", "--fake-hardware", "--agent", "heuristic", "--out", str(out / "c"), "--yes",
          "--calibration", str(f["not_utf8"])]),
        ("--cell whose limits are a string",
         ["real", "run", "--fake-hardware", "--agent", "heuristic", "--out", str(out / "c"), "--yes",
          "--cell", str(f["bad_limits"])]),
        ("--cell with a speed of 'fast'",
         ["real", "run", "--fake-hardware", "--agent", "heuristic", "--out", str(out / "c"), "--yes",
          "--cell", str(f["bad_speed"])]),
        ("--cell that is not text",
         ["real", "run", "--fake-hardware", "--agent", "heuristic", "--out", str(out / "c"), "--yes",
          "--cell", str(f["not_utf8"])]),
        ("diagnose --run of a missing run", ["diagnose", "--run", str(root / "missing")]),
        ("diagnose --run with a probe file of {\"a\": 1}", ["diagnose", "--run", str(f["probe_run"])]),
        ("evaluate --device cuda without CUDA",
         ["evaluate", "--checkpoint", "default", "--device", "cuda", "--trials", "1", "--no-progress"]),
        ("evaluate --device bogus",
         ["evaluate", "--checkpoint", "default", "--device", "bogus", "--trials", "1", "--no-progress"]),
        ("export --checkpoint default", ["export", "--checkpoint", "default", "--out", str(out / "m.pt")]),
        ("plot --results of bytes that are not text",
         ["plot", "--results", str(f["not_utf8"]), "--out", str(out / "plots")]),
        ("--ray-address of a closed port",
         ["evaluate", "--agent", "heuristic", "--trials", "2", "--ray-address", "127.0.0.1:1", "--no-progress"]),
        ("a 100 m mesh",
         ["run", "--mesh-dir", str(f["huge_meshes"]), "--episodes", "1", "--objects", "1", "--no-progress"]),
    ]  # fmt: skip


def run(args: list[str]) -> dict:
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "pushgrasp", *args], capture_output=True, text=True, timeout=300
    )
    said = [line for line in (done.stderr + done.stdout).splitlines() if line.strip()]
    message = next((line for line in said if line.startswith(("pushgrasp", "usage", "error", "note"))), None)
    return {
        "rc": done.returncode,
        "message": message or (said[-1] if said else ""),
        "traceback": "Traceback" in done.stderr,
        "seconds": round(time.perf_counter() - start, 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="the JSON report")
    parser.add_argument("--markdown", type=Path, help="also the table as Markdown")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        real = root / "out" / "real"
        subprocess.run([sys.executable, "-m", "pushgrasp", "real", "run", "--fake-hardware", "--agent", "heuristic",
                        "--objects", "3", "--out", str(real), "--yes"], capture_output=True, check=True)  # fmt: skip
        before = (real / "result.json").read_bytes()
        results = []
        for what, command in rows(root):
            outcome = run(command)
            if what.startswith("real run --dry-run"):
                outcome["real_result_kept"] = (real / "result.json").read_bytes() == before
            results.append({"input": what, "command": "pushgrasp " + " ".join(command), **outcome})
            print(
                f"{what}: rc {outcome['rc']}, {outcome['seconds']} s: {outcome['message'][:160]}", flush=True
            )
    shown = [r["message"].replace(str(root), "TMP").replace("|", "\\|") for r in results]
    table = ["| input | exit | what it says | traceback | seconds |", "| --- | --- | --- | --- | --- |"]
    table += [f"| {r['input']} | {r['rc']} | {m} | {'yes' if r['traceback'] else 'no'} | {r['seconds']} |"
              for r, m in zip(results, shown, strict=True)]  # fmt: skip
    if args.markdown is not None:
        args.markdown.write_text("\n".join(table) + "\n")
    write_json(args.out, {"machine": machine(), "command": " ".join(sys.argv), "rows": results})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
