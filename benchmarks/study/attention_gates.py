"""Did a run's attention close? The mean CBAM gates of each trunk stage beside the run's learning criterion.

    python -m benchmarks.study.attention_gates --models RUN_OR_MODEL [...] [--scenes 3] [--seed 100]
        [--out benchmarks/results/attention-gates.json]

Each model (a run directory, a checkpoint, or an exported ``model.pt`` beside its run's ``log.csv.gz``) sees
``--scenes`` clutter tables of 10 blocks at 4 mm (seeds ``--seed`` …), nominal look, rotations 0 and 4; per
CBAM module the mean of its channel gate (``Mc``, one value a channel) and its spatial gate (``Ms``, one a
cell) over them. Beside it, from the run's training log: the rolling training grasp success's mean over the
last 500 iterations (``benchmarks.study.learning_criteria``) and whether it reached the 60 % a run needs to
count as learned. A gate near 0 in the main path (``network.attention_at="stage"``) passes almost nothing, nor
any gradient, to what follows it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from benchmarks.common import write_report
from benchmarks.study.learning_criteria import run_figures

LEARNED = 60.0
"""The learning criterion: training grasp success over the last 500 iterations ≥ 60 %."""


def _network(source: Path) -> torch.nn.Module:
    from pushgrasp.runs.loading import load_policy

    # load_policy takes any --checkpoint source (a run, a checkpoint, an exported file); gates are read in fp32
    return load_policy(str(source), precision="fp32").agent.online.eval()


def _log(source: Path) -> Path | None:
    for where in (source, source.parent, source.parent.parent):
        for name in ("log.csv.gz", "log.csv"):
            if (where / name).is_file():
                return where / name
    return None


def gates(source: Path, observations: list[dict]) -> dict[str, float]:
    """Mean gate of every CBAM sub-module of ``source``'s network (``depth_trunk.stages.1.2.spatial`` …)."""
    network = _network(source)
    seen: dict[str, list[float]] = {}
    hooks = [
        module.register_forward_hook(lambda _m, _i, out, name=name: seen.setdefault(name, []).append(float(out.mean())))
        for name, module in network.named_modules()
        if name.endswith((".channel", ".spatial"))
    ]  # fmt: skip
    try:
        with torch.inference_mode():
            for obs in observations:
                color = torch.as_tensor(obs["color"])[None]
                depth = torch.as_tensor(obs["depth"]).float()[None]
                network.forward_parts(color, depth.reshape(color.shape[:3]), rotations=[0, 4])
    finally:
        for hook in hooks:
            hook.remove()
    return {name: sum(values) / len(values) for name, values in seen.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--models", nargs="+", type=Path, required=True)
    parser.add_argument("--scenes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/attention-gates.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    from pushgrasp.sim.settings import EnvConfig, env_from

    env = env_from(EnvConfig(resolution=0.004, num_objects=10), 16)
    try:
        observations = [env.reset(seed=args.seed + i)[0] for i in range(args.scenes)]
    finally:
        env.close()
    rows = []
    for source in args.models:
        log = _log(source)
        tail = run_figures(log)["last_500_mean"] if log is not None else None
        row = {"model": str(source), "log": str(log) if log else None, "last_500_mean": tail,
               "learned": None if tail is None else tail >= LEARNED, "gates": gates(source, observations)}  # fmt: skip
        rows.append(row)
        last = {k.split("_trunk")[0]: round(v, 2) for k, v in row["gates"].items() if k.endswith(".spatial")}
        print(
            f"{source}: learned {row['learned']} ({tail}), each trunk's last spatial gate {last}", flush=True
        )
    write_report(args.out, scenes=args.scenes, seed=args.seed, runs=rows)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
