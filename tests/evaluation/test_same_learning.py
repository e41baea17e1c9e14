"""benchmarks/study/same_learning.py on stored results: a set completed in a later session, the verdict rule."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest

from benchmarks.study import same_learning


def _stored(root: Path, name: str, grasp_success: float, iterations: int = 300) -> Path:
    run = root / name
    run.mkdir(parents=True)
    (run / "clutter.json").write_text(json.dumps({"completion": 100.0, "grasp_success": grasp_success}))
    rows = ["iteration,primitive,grasp_success"]
    rows += [f"{i},grasp,{int(i % 10 < 8)}" if i % 2 else f"{i},push," for i in range(iterations)]
    with gzip.open(run / "log.csv.gz", "wt") as f:
        f.write("\n".join(rows) + "\n")
    return run


@pytest.mark.parametrize(("candidate", "inside"), [((94.0, 95.0), True), ((80.0, 82.0), False)])
def test_stored_runs_count_and_the_verdict(
    tmp_path: Path, candidate: tuple[float, float], inside: bool
) -> None:
    store = tmp_path / "store"
    base = [_stored(store, f"old-s{i}", gs) for i, gs in enumerate((92.0, 96.0, 98.0), 1)]
    cand = [_stored(store, f"new-s{i}", gs) for i, gs in enumerate(candidate, 1)]
    out = tmp_path / "out"
    args = ["--baseline", *map(str, base), "--candidate", *map(str, cand), "--curve-iterations", "200"]
    assert same_learning.main([*args, "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sets"]["baseline"]["grasp_success"]["mean"] == pytest.approx(95.333, abs=1e-3)
    assert summary["sets"]["candidate"]["grasp_success"]["n"] == 2
    assert summary["verdict"]["candidate_mean_in_or_above_baseline_range"] is inside
    assert (out / "old-s1" / "clutter.json").is_file() and (out / "new-s2" / "log.csv.gz").is_file()
    assert "| baseline | old-s1 | 300 |" in (out / "summary.md").read_text()


def test_a_directory_that_is_neither_is_refused(tmp_path: Path) -> None:
    stored = _stored(tmp_path, "old-s1", 90.0)
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit):
        same_learning.main(
            ["--baseline", str(stored), "--candidate", str(tmp_path / "empty"), "--out", str(tmp_path / "o")]
        )
