"""Runs' final-checkpoint evaluations side by side, per seed and across seeds (mean ± sd, range), from the
result JSONs each run directory holds (``pushgrasp evaluate --out RUN/NAME.json``): VPG's cases by VPG's
rules and the cases with a push, the tight packs, clutter at plain argmax and the 30 random blocks.

    python -m benchmarks.study.seed_table docs/results/contact --out benchmarks/results/contact-seeds.json

A run directory is ``AGENT-sSEED`` (the agent's name may hold dashes); results it lacks show as "–".
"""

from __future__ import annotations

import argparse
import json
import re
from collections import defaultdict
from pathlib import Path
from typing import Any

from benchmarks.common import write_report
from pushgrasp.study.units import cell, spread

RUN_NAME = re.compile(r"^(?P<agent>.+)-s(?P<seed>\d+)$")


def _trials(document: dict[str, Any], key: str) -> int:
    return int(sum(t[key] for t in document["trials"]))


def _with_push(document: dict[str, Any]) -> int:
    return sum(1 for t in document["trials"] if t["pushes"] > 0)


# figure name → (result file, how to read it from the document)
FIGURES: dict[str, tuple[str, Any]] = {
    "cases completion (VPG's rules)": ("cases", lambda d: d["vpg_completion"]),
    "cases GS (VPG's rules)": ("cases", lambda d: d["vpg_grasp_success"]),
    "cases efficiency (VPG's rules)": ("cases", lambda d: d["vpg_action_efficiency"]),
    "cases with a push": ("cases", _with_push),
    "tight completion": ("tight", lambda d: d["completion"]),
    "tight pushes": ("tight", lambda d: _trials(d, "pushes")),
    "clutter argmax completion": ("clutter-argmax", lambda d: d["completion"]),
    "clutter argmax GS": ("clutter-argmax", lambda d: d["grasp_success"]),
    "random-30 completion": ("random-30", lambda d: d["completion"]),
}


def read_runs(store: Path) -> dict[str, dict[int, dict[str, float | None]]]:
    """agent → seed → figure → value (None where the run lacks that result)."""
    runs: dict[str, dict[int, dict[str, float | None]]] = defaultdict(dict)
    for path in sorted(p for p in store.iterdir() if p.is_dir()):
        match = RUN_NAME.match(path.name)
        if match is None:
            continue
        figures: dict[str, float | None] = {}
        for name, (result, read) in FIGURES.items():
            file = path / f"{result}.json"
            value = read(json.loads(file.read_text())) if file.is_file() else None
            figures[name] = None if value is None else float(value)
        runs[match["agent"]][int(match["seed"])] = figures
    return dict(runs)


def markdown(runs: dict[str, dict[int, dict[str, float | None]]]) -> str:
    names = list(FIGURES)
    lines = ["| run | " + " | ".join(names) + " |", "| --- |" + " --- |" * len(names)]
    for agent, seeds in runs.items():
        for seed, figures in sorted(seeds.items()):
            shown = ["–" if figures[n] is None else f"{figures[n]:.1f}" for n in names]
            lines.append(f"| {agent} seed {seed} | " + " | ".join(shown) + " |")
        if len(seeds) > 1:
            stats = [cell(spread([f[n] for f in seeds.values()])) for n in names]
            lines.append(f"| **{agent}, {len(seeds)} seeds** | " + " | ".join(stats) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("store", type=Path, help="a folder of AGENT-sSEED run folders")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    if not args.store.is_dir():
        parser.error(f"store {str(args.store)!r} is not a folder")
    runs = read_runs(args.store)
    if not runs:
        parser.error(f"no AGENT-sSEED run folders in {str(args.store)!r}")
    print(markdown(runs))
    if args.out:
        stats = {a: {n: spread([f[n] for f in s.values()]) for n in FIGURES} for a, s in runs.items()}
        write_report(
            args.out, runs={a: {str(k): v for k, v in s.items()} for a, s in runs.items()}, over_seeds=stats
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
