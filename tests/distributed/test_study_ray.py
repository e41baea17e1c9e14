"""The study runner's units in this process, in local worker processes and on Ray actors: the same store."""

import json
from pathlib import Path

from cli_helpers import without_wall_times
from pushgrasp.distributed import RayOptions
from pushgrasp.evaluation.protocols import EvalSettings
from pushgrasp.study.compare import CompareConfig, compare

# One trial of one object, one action: what a unit does, at a test's cost.
TINY = {"clutter": EvalSettings("clutter", trials=1, objects=1, max_actions=1)}


def _study(tmp_path: Path, name: str) -> CompareConfig:
    return CompareConfig(
        agents=("heuristic", "random"),
        iterations=1,
        out=str(tmp_path / name / "work"),
        evaluations=TINY,
        rule_runs=False,
        store=str(tmp_path / name / "store"),
        progress=False,
    )


def _stored(config: CompareConfig) -> dict:
    store = Path(config.store)
    return {
        agent: without_wall_times(json.loads((store / agent / "results" / "clutter.json").read_text()))
        for agent in config.agents
    }


def test_units_on_ray_actors_and_local_processes_store_what_one_process_stores(ray_local, tmp_path):
    notes: list[str] = []
    serial, local, on_ray = (_study(tmp_path, name) for name in ("serial", "local", "ray"))
    compare(serial, report=notes.append)
    compare(local, report=notes.append, jobs=2)
    compare(on_ray, report=notes.append, ray=RayOptions(workers=2, address="auto"))
    assert any("2 jobs in 2 local processes" in note for note in notes)
    assert any("2 jobs on 2 Ray workers" in note for note in notes)
    assert _stored(on_ray) == _stored(local) == _stored(serial)  # deterministic simulator, rule agents
    assert len(_stored(serial)["heuristic"]["trials"]) == 1
