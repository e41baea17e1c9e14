"""``compare`` over Ray actors: the same runs, results and tables as the serial compare, and a rerun
that reuses everything."""

import json

import pytest

from cli_helpers import TINY_TRAINING, without_wall_times
from pushgrasp.distributed import RayOptions
from pushgrasp.runs.logs import TIMING_COLUMNS, read_csv_rows
from pushgrasp.study.compare import CompareConfig, compare

pytestmark = pytest.mark.slow  # two compares of three tiny runs each


def _config(out):
    return CompareConfig(
        agents=("medqn", "heuristic"),
        iterations=5,
        out=str(out),
        seeds=(1, 2),
        trials=2,
        objects=2,
        max_actions=3,
        eval_seed=7,
        overrides=tuple(TINY_TRAINING),
        progress=False,
    )


def _log(run_dir):
    return [
        {k: v for k, v in row.items() if k not in TIMING_COLUMNS}
        for row in read_csv_rows(run_dir / "log.csv")
    ]


def test_parallel_compare_equals_the_serial_one(ray_local, tmp_path):
    notes = []
    serial = compare(_config(tmp_path / "serial"), report=notes.append)
    parallel = compare(_config(tmp_path / "parallel"), report=notes.append, ray=RayOptions(workers=2))
    assert any("5 jobs on 2 Ray workers" in note for note in notes)
    assert (
        sorted(parallel.trained)
        == sorted(serial.trained)
        == ["heuristic-s1", "heuristic-s2", "medqn-s1", "medqn-s2"]
    )
    assert sorted(parallel.evaluated) == sorted(serial.evaluated)
    for name in serial.results:
        a = json.loads(serial.results[name].read_text())
        b = json.loads(parallel.results[name].read_text())
        a["checkpoint"] = b["checkpoint"] = None  # under each compare's own directory
        assert without_wall_times(b) == without_wall_times(a), name
    for run in ("medqn-s1", "medqn-s2", "heuristic-s1"):
        assert _log(tmp_path / "parallel" / "runs" / run) == _log(tmp_path / "serial" / "runs" / run)
    summaries = [
        json.dumps(without_wall_times(r.summary)).replace(str(r.out), "OUT") for r in (serial, parallel)
    ]
    assert summaries[0] == summaries[1]

    again = compare(_config(tmp_path / "parallel"), report=notes.append, ray=RayOptions(workers=2))
    assert again.trained == [] and again.evaluated == []
    assert again.markdown == parallel.markdown
