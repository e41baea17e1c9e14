"""benchmarks/transfer/hole_trace.py: grasps counted by the table's lost depth, and the filters' widening."""

import json

from benchmarks.transfer import hole_trace
from pushgrasp.perception.depth_filter import DEPTH_FILTERS
from pushgrasp.sim import workcell


def test_widening_counts_object_cells_raw_and_through_every_filter(tmp_path):
    out = tmp_path / "widening.json"
    assert hole_trace.main(["widening", "--look", "bright-specular", "--scenes", "2", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert set(report["mean"]) == {"raw", *DEPTH_FILTERS[1:]} and len(report["scenes"]) == 2
    # the far fill widens objects into the holes less than the median does
    assert report["mean"]["median-level-far"] <= report["mean"]["median-level"]


def test_grasps_are_counted_by_the_share_of_the_table_lost(tmp_path, monkeypatch):
    for name in ("_render", "execute"):  # the script patches the work cell; undo it after the test
        monkeypatch.setattr(workcell.WorkCell, name, getattr(workcell.WorkCell, name))
    out = tmp_path / "grasps.json"
    args = [
        "grasps",
        "--checkpoint",
        "default",
        "--filter",
        "median-level-far",
        "--trials",
        "1",
        "--plan-raw",
    ]
    assert hole_trace.main([*args, "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert sum(row["grasps"] for row in report["by_table_lost"]) == report["grasps"] > 0
    assert [row["table_lost"] for row in report["by_table_lost"]] == [[0.0, 0.1], [0.1, 0.5], [0.5, 1.0]]
