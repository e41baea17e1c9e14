"""A hostile user's inputs: each gets a clear error before any work starts, and nothing already saved is lost.

One test per finding: unwritable output paths, unusable meshes, a case object above the workspace, a resume
without a usable checkpoint, a failed start, a garbage checkpoint file, and a resume that has nothing to do.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from cli_helpers import TINY_TRAINING
from pushgrasp.cli import main
from pushgrasp.config.presets import make_config
from pushgrasp.runs.checkpoint import list_checkpoints
from pushgrasp.runs.directory import ResumeError
from pushgrasp.runs.loading import load_policy
from pushgrasp.runs.logs import read_csv_rows
from pushgrasp.sim.objects import object_set_from_mesh_dir
from pushgrasp.sim.testcases import TestCaseError, load_test_case
from pushgrasp.training.loop import train, train_rule_agent

GOOD_CASE_LINE = "4.obj 0.5 0.5 0.5 -0.5 0.0 0.026 0 0 0"
NOT_TORCH = bytes(range(256)) * 4
"""Bytes that torch.load refuses with its ``weights_only`` text."""


def _config(iterations: int, *extra: str):
    overrides = [*TINY_TRAINING, "training.tensorboard=false", *extra]
    return make_config("fast", overrides=overrides, iterations=iterations, seed=1)


def _quiet(_: str) -> None:
    pass


@pytest.fixture(scope="module")
def learned_run(tmp_path_factory) -> Path:
    """8 iterations of a tiny learned run, checkpoints at 4 and 8 (read-only: tests copy it)."""
    run = tmp_path_factory.mktemp("bad-input") / "run"
    train(_config(8), run, progress=False, report=_quiet)
    return run


def _snapshot(run: Path) -> dict[str, bytes]:
    return {name: (run / name).read_bytes() for name in ("config.json", "log.csv")}


def _never(monkeypatch, module: str, name: str) -> None:
    """Make ``module.name`` (the work a command would start) fail the test if it is ever reached."""

    def never(*args, **kwargs):
        raise AssertionError(f"{name} ran although an output path is unwritable")

    monkeypatch.setattr(module + "." + name, never)


# -- 1. output paths are checked before the work ------------------------------------------------------------


def test_unwritable_outputs_are_refused_before_any_work(tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    _never(monkeypatch, "pushgrasp.evaluation.evaluate", "evaluate")
    _never(monkeypatch, "pushgrasp.sim.env", "PushGraspEnv")
    evaluate = ["evaluate", "--agent", "heuristic", "--protocol", "single", "--trials", "1", "--no-progress"]
    with pytest.raises(SystemExit, match=r"^pushgrasp evaluate: --out .*a-file.* is a file"):
        main([*evaluate, "--out", str(blocker / "result.json")])
    with pytest.raises(
        SystemExit, match=r"^pushgrasp evaluate: --save-pictures .*exists and is not a directory"
    ):
        main([*evaluate, "--save-pictures", str(blocker)])
    with pytest.raises(SystemExit, match=r"^pushgrasp run: --save-gif .*is a file"):
        main(["run", "--json", "--episodes", "1", "--no-progress", "--save-gif", str(blocker / "x.gif")])
    assert capsys.readouterr().out == ""  # no table, no JSON: nothing was run, so nothing was lost
    assert main(["train", "--run-dir", str(blocker), "--iterations", "2", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--run-dir" in err and "exists and is not a directory" in err and "Errno" not in err


# -- 2. meshes are checked when a mesh directory is read -------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("hello world\n", "no vertices"),
        ("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\n", "no faces"),
        ("v 0 0\nf 1 2 3\n", "line 1: cannot parse"),
        ("v 0 0 0\nv 0.05 0 0\nv 0 x 0\nf 1 2 3\n", "line 3: cannot parse"),
        ("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 2 9\n", "a face has under 3 vertices"),
        ("v 0.01 0.01 0.01\nv 0.01 0.01 0.01\nv 0.01 0.01 0.01\nf 1 2 3\n", "zero extent"),
        ("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nf 1 2 3\n", "zero extent along z"),
    ],
)
def test_an_unusable_mesh_is_refused_naming_the_file(tmp_path, text, problem):
    (tmp_path / "good.obj").write_text("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 2 3\nf 1 2 4\n")
    (tmp_path / "bad.obj").write_text(text)
    with pytest.raises(ValueError, match=r"bad\.obj") as info:
        object_set_from_mesh_dir(tmp_path)
    assert problem in str(info.value)


def test_an_unusable_mesh_is_a_clear_cli_error_in_a_random_scene_and_a_case(tmp_path, capfd):
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    (meshes / "flat.obj").write_text("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\n")  # no faces: pybullet.error before
    with pytest.raises(SystemExit, match=r"^pushgrasp run: mesh .*flat\.obj.* no faces"):
        main(["run", "--mesh-dir", str(meshes), "--episodes", "1", "--objects", "1", "--no-progress"])
    case = tmp_path / "case.txt"
    case.write_text("flat.obj 0.5 0.5 0.5 -0.5 0.0 0.026 0 0 0\n")
    with pytest.raises(SystemExit, match=r"^pushgrasp run: mesh .*flat\.obj.* no faces"):
        main(["run", "--case", str(case), "--mesh-dir", str(meshes), "--episodes", "1", "--no-progress"])
    assert "b3Warning" not in capfd.readouterr().out


# -- 3. a case object above the workspace ----------------------------------------------------------------------


def test_a_case_object_above_the_workspace_is_refused_naming_its_line(tmp_path):
    case = tmp_path / "case.txt"
    parked = "4.obj 0.5 0.5 0.5 -0.9 0.1 0.026 0 0 0"  # VPG's spares beside the table: still skipped
    case.write_text(f"{GOOD_CASE_LINE}\n{parked}\n4.obj 0.5 0.5 0.5 -0.5 0.0 1e9 0 0 0\n")
    with pytest.raises(TestCaseError, match=rf"{case}:3: object '4\.obj' at z = 1e\+09 m lies above"):
        load_test_case(case)
    with pytest.raises(SystemExit, match=r"^pushgrasp run: .*case\.txt:3: .*above the workspace"):
        main(["run", "--case", str(case), "--episodes", "1", "--no-progress"])
    case.write_text(f"{GOOD_CASE_LINE}\n{parked}\n")
    assert len(load_test_case(case)) == 1


# -- 4. a resume without a usable checkpoint -------------------------------------------------------------------


def test_resume_without_a_usable_checkpoint_refuses_and_changes_nothing(learned_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(learned_run, run)
    shutil.rmtree(run / "checkpoints")
    before = _snapshot(run)
    assert len(read_csv_rows(run / "log.csv")) == 8
    assert main(["train", "--run-dir", str(run), "--resume", "--iterations", "8", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "holds a run but no usable checkpoint" in err and "--from-scratch" in err
    assert _snapshot(run) == before
    assert main(["train", "--run-dir", str(run), "--from-scratch", "--no-progress"]) == 2
    assert "--from-scratch needs --resume" in capsys.readouterr().err


def test_a_rule_run_refuses_too_and_from_scratch_or_an_empty_directory_start_over(tmp_path):
    run = tmp_path / "rule"
    train_rule_agent("random", _config(4), run, progress=False)
    shutil.rmtree(run / "checkpoints")
    before = _snapshot(run)
    with pytest.raises(ResumeError, match="no usable checkpoint"):
        train_rule_agent("random", _config(4), run, resume=True, progress=False, report=_quiet)
    assert _snapshot(run) == before
    result = train_rule_agent("random", _config(4), run, resume=True, progress=False, from_scratch=True)
    assert result.iterations == 4 and result.resumed_from is None
    empty = tmp_path / "empty"
    empty.mkdir()
    assert train_rule_agent("random", _config(2), empty, resume=True, progress=False).iterations == 2
    missing = tmp_path / "missing"
    assert train_rule_agent("random", _config(2), missing, resume=True, progress=False).iterations == 2


# -- 5. a failed start leaves nothing that refuses the retry ---------------------------------------------------


def test_a_failed_start_does_not_block_the_corrected_retry(tmp_path):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(NOT_TORCH)
    run = tmp_path / "run"
    with pytest.raises(ValueError):  # the bad weights are refused once the run directory exists
        train(_config(2, f"training.init_from={junk}"), run, progress=False, report=_quiet)
    assert not (run / "config.json").exists()
    assert train(_config(2), run, progress=False, report=_quiet).iterations == 2


# -- 6. a garbage checkpoint file ------------------------------------------------------------------------------


def test_a_garbage_checkpoint_file_is_named_without_pytorchs_advice(learned_run, tmp_path):
    junk = tmp_path / "agent.pt"
    for data in (NOT_TORCH, b"", b"hello"):
        junk.write_bytes(data)
        with pytest.raises(
            ValueError, match=r"agent\.pt' is not a pushgrasp checkpoint/agent file \("
        ) as info:
            load_policy(junk)
        assert "weights_only" not in str(info.value)
    evaluate = [
        "evaluate",
        "--checkpoint",
        str(junk),
        "--protocol",
        "single",
        "--trials",
        "1",
        "--no-progress",
    ]
    with pytest.raises(SystemExit, match=r"^pushgrasp evaluate: .*agent\.pt' is not a pushgrasp checkpoint"):
        main(evaluate)
    # A checkpoint whose manifest vouches for a garbage agent.pt (hand-assembled, say)
    (_, newest), *_ = list_checkpoints(learned_run / "checkpoints")
    forged = tmp_path / newest.name
    shutil.copytree(newest, forged)
    _forge_agent_file(forged, NOT_TORCH)
    with pytest.raises(ValueError, match=r"agent\.pt' is not a pushgrasp checkpoint/agent file") as info:
        load_policy(forged)
    assert "weights_only" not in str(info.value)


def test_resume_skips_a_checkpoint_with_a_garbage_agent_file(learned_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(learned_run, run)
    (_, newest), *_ = list_checkpoints(run / "checkpoints")
    _forge_agent_file(newest, NOT_TORCH)
    notes: list[str] = []
    result = train(_config(8), run, resume=True, progress=False, report=notes.append)
    assert result.resumed_from == 4 and result.iterations == 8
    assert any("agent.pt' is not a pushgrasp checkpoint/agent file" in note for note in notes)
    assert not any("weights_only" in note for note in notes)


def _forge_agent_file(checkpoint: Path, data: bytes) -> None:
    """Replace ``agent.pt`` and make the manifest vouch for it."""
    (checkpoint / "agent.pt").write_bytes(data)
    manifest = json.loads((checkpoint / "manifest.json").read_text())
    entry = manifest["files"]["agent.pt"]
    entry.update(sha256=hashlib.sha256(data).hexdigest(), bytes=len(data), hashed_bytes=len(data))
    (checkpoint / "manifest.json").write_text(json.dumps(manifest))


# -- 7. a resume with nothing to do ----------------------------------------------------------------------------


def test_resume_to_fewer_iterations_than_done_refuses_and_changes_nothing(learned_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(learned_run, run)
    before = _snapshot(run)
    for iterations in ("4", "8"):
        argv = ["train", "--run-dir", str(run), "--resume", "--iterations", iterations, "--no-progress"]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert f"already has 8 iterations (ckpt-00000008), at least the {iterations} asked for" in err
        assert "nan" not in err
    assert _snapshot(run) == before
