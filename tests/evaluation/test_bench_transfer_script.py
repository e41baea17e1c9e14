"""benchmarks/transfer/bench_transfer.py: a policy across held-out appearances, the painted table and the depth-only block."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from benchmarks.transfer.bench_transfer import DEPTH_ONLY_AT, WOOD, BrownTable, depth_only_block
from pushgrasp.agents.policy import Action

REPO = Path(__file__).resolve().parents[2]
SCRIPT = [sys.executable, "-m", "benchmarks.transfer.bench_transfer"]
"""The script, run as a module from the repository root (``cwd=REPO``)."""


class _Looks:
    """Records what it was shown; grasps at (10, 20)."""

    name = "looks"
    heightmap_shape = (56, 56)

    def __init__(self):
        self.env_defaults = {"resolution": 0.008}
        self.seen = []

    def act(self, obs, rng):
        self.seen.append(obs)
        return Action(1, 0, 10, 20)


def test_the_brown_table_paints_only_the_tables_cells():
    inner = _Looks()
    color = np.full((4, 4, 3), 71, np.uint8)
    depth = np.zeros((4, 4), np.float32)
    depth[1:3, 1:3] = 0.05
    BrownTable(inner).act({"color": color, "depth": depth}, np.random.default_rng(0))
    seen = inner.seen[0]["color"]
    assert (seen[0, 0] == WOOD).all() and (seen[1, 1] == 71).all()
    assert (color == 71).all()  # the observation itself is left as it was
    assert BrownTable(inner).heightmap_shape == (56, 56)  # everything else is the policy's


def test_the_depth_only_block_is_in_the_depth_map_alone_and_scored_by_distance():
    inner = _Looks()
    probe = depth_only_block(inner)
    obs = inner.seen[0]
    assert (obs["color"] == (71, 71, 76)).all() and obs["depth"].max() == np.float32(0.05)
    rows, cols = np.nonzero(obs["depth"])
    assert probe["action"] == [1, 0, 10, 20]
    centre = np.hypot(10 - (rows.mean()), 20 - (cols.mean()))
    assert abs(probe["metres_from_centre"] - 0.008 * centre) < 0.008 and probe["grasped"] is False


def test_the_script_runs_a_rule_agent_across_appearances(tmp_path):
    out = tmp_path / "transfer.json"
    done = subprocess.run(
        [*SCRIPT, "--checkpoint", "heuristic", "--appearances", "none", "wood", "--trials", "1",
         "--objects", "2", "--resolution", "0.008", "--out", out],
        cwd=REPO, capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert "| wood | " in done.stdout and "| brown table pixels | " in done.stdout
    report = json.loads(out.read_text())
    settings = report["checkpoints"]["heuristic"]["settings"]
    assert list(settings) == ["none", "wood", "brown table pixels"]
    assert settings["none"]["gs_gap"] == 0.0 and settings["wood"]["trials"] == 1
    assert report["checkpoints"]["heuristic"]["depth_only_block"] is None


def _report(path, who, none_gs, wood_gs, grasped, trials=5):
    row = lambda cleared, gs, gap: {"tables_cleared": cleared, "trials": trials,  # noqa: E731
                                    "completion": 100.0 * cleared / trials, "grasp_success": gs, "gs_gap": gap}  # fmt: skip
    settings = {"none": row(trials, none_gs, 0.0), "wood": row(trials - 1, wood_gs, wood_gs - none_gs)}
    path.write_text(
        json.dumps({"checkpoints": {who: {"settings": settings, "depth_only_block": {"grasped": grasped}}}})
    )
    return path


def test_summarize_puts_runs_side_by_side(tmp_path):
    a = _report(tmp_path / "a.json", "run-a", 90.0, 80.0, True)
    b = _report(tmp_path / "b.json", "run-b", 94.0, 90.0, False)
    out = tmp_path / "summary.json"
    done = subprocess.run([*SCRIPT, "--summarize", f"two={a},{b}", "--out", out],
                          cwd=REPO, capture_output=True, text=True, check=True)  # fmt: skip
    assert "| wood | 8 / 10 | 80.0 ± 0.0 | 85.0 ± 7.1 | -7.0 ± 4.2 | -7.0 |" in done.stdout
    assert "depth-only block grasped by 1 of 2" in done.stdout
    group = json.loads(out.read_text())["groups"]["two"]
    assert group["runs"] == ["run-a", "run-b"] and group["settings"]["none"]["cleared"] == 10
    # A 5- and a 15-table run pooled: each gap weighted by its tables (−10 × 5 − 4 × 15) / 20 = −5.5.
    c = _report(tmp_path / "c.json", "run-c", 94.0, 90.0, False, trials=15)
    done = subprocess.run(
        [*SCRIPT, "--summarize", f"two={a},{c}"], cwd=REPO, capture_output=True, text=True, check=True
    )
    assert "| wood | 18 / 20 |" in done.stdout and done.stdout.rstrip().endswith("-5.5 |")
    bad = subprocess.run([*SCRIPT, "--summarize", "nothing"], cwd=REPO, capture_output=True, text=True)
    assert bad.returncode != 0 and "NAME=REPORT" in bad.stderr


class _Fixed(_Looks):
    """Grasps at one cell."""

    def __init__(self, row, col):
        super().__init__()
        self.at = (row, col)

    def act(self, obs, rng):
        self.seen.append(obs)
        return Action(1, 0, *self.at)


class _SeesDepth(_Looks):
    """Grasps at the middle of what depth shows."""

    def act(self, obs, rng):
        row, col = np.argwhere(obs["depth"] > 0).mean(axis=0).round().astype(int)
        return Action(1, 0, int(row), int(col))


def test_the_depth_only_grid_moves_the_block_and_holds_the_tests_place():
    from benchmarks.transfer.depth_only_grid import grid

    fixed = _Fixed(16, 10)  # the middle of the grid's first block (rows and columns 1/4)
    found = grid(fixed)
    blocks = {tuple(np.argwhere(obs["depth"] > 0).mean(axis=0)) for obs in fixed.seen}
    assert len(found["places"]) == 9 and len(blocks) == 9
    assert [p["grasped"] for p in found["places"]] == [True] + [False] * 8 and found["grasped"] == 1
    assert not found["tests_place_grasped"]
    at_tests = next(p for p in found["places"] if tuple(p["at"]) == DEPTH_ONLY_AT)
    assert at_tests == {"at": list(DEPTH_ONLY_AT), **depth_only_block(_Fixed(16, 10))}
    seeing = grid(_SeesDepth())
    assert seeing["grasped"] == 9 and seeing["tests_place_grasped"]
