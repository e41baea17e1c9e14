"""benchmarks/study/paper_study.py's units on Ray actors: the same store as local threads, a failed unit reported
beside the others."""

import json
from pathlib import Path

from benchmarks.study import paper_study

# One trial of one object, one action: what a unit does, at a test's cost.
TINY = {"clutter": ("--protocol", "clutter", "--trials", "1", "--objects", "1", "--max-actions", "1")}


def _study(tmp_path: Path, name: str) -> paper_study.UnitWorker:
    store = tmp_path / name / "store"
    (store / "random").mkdir(parents=True)
    (store / "random" / "unit.json").write_text("not json")  # a broken stored unit: its worker fails
    return paper_study.UnitWorker(2500, tmp_path / name / "work", store, TINY)


def _stored(worker: paper_study.UnitWorker) -> dict:
    result = json.loads((worker.store / "heuristic" / "results" / "clutter.json").read_text())
    return {key: result[key] for key in ("protocol", "agent", "completion", "grasp_success")} | {
        "trials": [{k: v for k, v in t.items() if k != "wall_seconds"} for t in result["trials"]]
    }


def test_units_on_ray_actors_store_what_local_threads_store(ray_local, tmp_path, capsys):
    units = [paper_study.Unit("heuristic", None), paper_study.Unit("random", None)]
    on_ray, local = _study(tmp_path, "ray"), _study(tmp_path, "local")

    assert paper_study.run_units(units, on_ray, jobs=2, ray_address="auto") == 1
    assert paper_study.run_units(units, local, jobs=2) == 1

    said = capsys.readouterr().err
    assert said.count("random failed: JSONDecodeError") == 2
    assert said.count("heuristic: stored in") == 2
    about = json.loads((on_ray.store / "heuristic" / "unit.json").read_text())
    assert about["evaluations"] == {name: list(arguments) for name, arguments in TINY.items()}
    assert len(_stored(on_ray)["trials"]) == 1
    assert _stored(on_ray) == _stored(local)  # deterministic simulator, rule agent: the same trial
