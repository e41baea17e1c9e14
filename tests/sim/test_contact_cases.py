"""The contact bench's key rows (benchmarks/physics/bench_contact.py runs every row 20 times): the outcome a real UR5 +
2F-85 would have, through ``WorkCell.execute``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from pushgrasp.sim.contact_cases import ROWS, SCENES, run_row
from pushgrasp.sim.workcell import SIMULATOR_VERSION, WorkCell, WorkCellConfig

BY_NAME = {r.name: r for r in ROWS}


@pytest.fixture(scope="module")
def cell():
    cell = WorkCell(WorkCellConfig(object_set="blocks", resolution=0.002))
    yield cell
    cell.close()


def test_rows_name_known_scenes_once():
    assert len(BY_NAME) == len(ROWS)
    assert {r.scene for r in ROWS} == set(SCENES)


@pytest.mark.parametrize(
    "name",
    [
        "lone/centred",
        "flush-pair/across",
        "flush-pair/along",
        "pack-2x2/diagonal",
        "cuboids-side-by-side/across",
        "gap-5/pad-in-gap",
        "gap-30/pad-in-gap",
        "flush-pair/push-along-seam-then-across",
    ],
)
def test_key_rows_lie_within_their_expectation(cell, name):
    result = run_row(cell, BY_NAME[name], trials=3, seed=1)
    assert result["within"], result
    assert result["faults"] == 0 and result["thrown"] == 0
    assert result["force_max_n"] < 30.0  # never the 120–250 N of a drive pressing on a neighbour


def test_two_blocks_pinched_together_are_carried_away_together(cell):
    result = run_row(cell, BY_NAME["flush-pair/on-seam"], trials=2, seed=1)
    assert result["success_rate"] == 1.0 and result["removed_max"] == 2, result


def test_the_bench_runs_named_rows_and_writes_them(tmp_path):
    out = tmp_path / "contact.json"
    repo = Path(__file__).resolve().parents[2]
    bench = [sys.executable, "-m", "benchmarks.physics.bench_contact"]
    command = [*bench, "--rows", "lone/centred", "--trials", "1", "--vpg-runs", "0"]
    done = subprocess.run(
        [*command, "--out", str(out)], cwd=repo, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(out.read_text())
    assert [r["row"] for r in report["rows"]] == ["lone/centred"] and report["rows"][0]["within"]
    assert report["simulator_version"] == SIMULATOR_VERSION
    bad = subprocess.run([*bench, "--rows", "no/such"], cwd=repo, capture_output=True, text=True, check=False)
    assert bad.returncode == 2 and "unknown rows ['no/such']" in bad.stderr
