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
import torch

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
        (
            "v 0 0 0\nv 100 0 0\nv 0 100 0\nv 0 0 100\nf 1 2 3\nf 1 2 4\n",
            "100 × 100 × 100 m at scale 1: larger than",
        ),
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


def test_a_replay_that_never_fills_to_learning_starts_is_refused_before_the_run_directory(tmp_path):
    run = tmp_path / "run"
    config = _config(14, "replay.capacity=4", "training.learning_starts=8")
    with pytest.raises(
        ValueError, match=r"replay.capacity=4 .* training.learning_starts=8: learning would never"
    ):
        train(config, run, progress=False, report=_quiet)
    assert not run.exists()
    small = _config(4, "replay.capacity=1", "training.learning_starts=0", "agent.batch_size=2")
    with pytest.raises(ValueError, match=r"agent.batch_size=2"):
        train(small, run, progress=False, report=_quiet)
    code = main(["train", "--preset", "fast", "--iterations", "14", "--run-dir", str(run), "--no-progress",
                 "--set", *TINY_TRAINING, "replay.capacity=4", "training.learning_starts=8"])  # fmt: skip
    assert code == 2 and not run.exists()


def test_a_case_with_no_object_on_the_table_is_refused_and_a_far_object_is_named(tmp_path, caplog):
    empty = tmp_path / "empty.txt"
    empty.write_text("4.obj 0.5 0.5 0.5 -0.9 0.0 0.026 0 0 0\n4.obj 0.5 0.5 0.5 -0.5 0.0 -700 0 0 0\n")
    with pytest.raises(TestCaseError, match="none of its 2 objects lies inside the workspace"):
        load_test_case(empty)
    far = tmp_path / "far.txt"
    far.write_text(GOOD_CASE_LINE + "\n4.obj 0.5 0.5 0.5 10.0 0.0 0.026 0 0 0\n")
    with caplog.at_level("WARNING"):
        assert len(load_test_case(far)) == 1
    assert "far.txt:2: object '4.obj' at (x, y) = (10, 0) m lies 10.28 m outside the workspace" in caplog.text
    cases = tmp_path / "cases"
    cases.mkdir()
    shutil.copy(empty, cases / "empty.txt")
    with pytest.raises(SystemExit, match="none of its 2 objects"):
        main(
            [
                "evaluate",
                "--agent",
                "heuristic",
                "--protocol",
                "cases",
                "--cases",
                str(cases),
                "--no-progress",
            ]
        )


@pytest.mark.parametrize(
    ("device", "message"),
    [("cuda", "torch sees no CUDA device"), ("bogus", "is not a torch device")],
)
def test_a_device_that_cannot_be_used_is_named_as_such(device, message, capsys):
    if device == "cuda" and torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    with pytest.raises(ValueError, match=f"device {device!r}: |device {device!r} is not"):
        load_policy("default", device=device)
    with pytest.raises(SystemExit, match=message):
        main(["evaluate", "--checkpoint", "default", "--device", device, "--trials", "1", "--no-progress"])


def test_diagnose_run_names_a_missing_run_and_a_broken_probe_file(tmp_path):
    with pytest.raises(SystemExit, match="is not a directory"):
        main(["diagnose", "--run", str(tmp_path / "missing")])
    probe = tmp_path / "run" / "probe"
    probe.mkdir(parents=True)
    (probe / "iter-00000010.json").write_text("garbage")
    with pytest.raises(SystemExit, match=r"cannot read the probe file .*iter-00000010.json"):
        main(["diagnose", "--run", str(tmp_path / "run")])
    (probe / "iter-00000010.json").write_text('{"a": 1}')
    with pytest.raises(SystemExit, match=r"is not a value-probe result \(it lacks iteration, rows"):
        main(["diagnose", "--run", str(tmp_path / "run")])


def test_export_of_the_shipped_model_says_it_is_one_already(tmp_path):
    with pytest.raises(SystemExit, match="'default' is already an exported model"):
        main(["export", "--checkpoint", "default", "--out", str(tmp_path / "m.pt")])
    with pytest.raises(SystemExit, match="does not exist; export takes a training run"):
        main(["export", "--checkpoint", str(tmp_path / "nothing"), "--out", str(tmp_path / "m.pt")])


def test_a_replay_directory_that_cannot_be_made_is_refused_before_the_run_directory(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    run = tmp_path / "run"
    with pytest.raises(ValueError, match=r"replay.directory .* is a file, so the path cannot be created"):
        train(_config(4, f"replay.directory={blocker / 'replay'}"), run, progress=False, report=_quiet)
    assert not run.exists()


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        (
            "calibration",
            '{"format": "pushgrasp.calibration/1", "depth_scale": "x"}',
            "'camera_pose' is missing",
        ),
        ("cell", b"\xff\xfe", "cannot read --cell"),
        ("cell", '{"limits": "x"}', "its 'limits' must be a JSON object"),
        ("cell", '{"speed": "fast"}', "'speed' must be a number"),
        ("cell", '{"home": [0, 0]}', "'home' must be three numbers"),
    ],
)
def test_a_bad_calibration_or_cell_file_is_refused_before_any_device_is_touched(
    tmp_path, monkeypatch, capsys, name, text, message
):
    path = tmp_path / f"{name}.json"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())

    def never(*args, **kwargs):
        raise AssertionError("a device was opened although a file was bad")

    monkeypatch.setattr("pushgrasp.real.cli._Devices", never)
    code = main(["real", "run", "--fake-hardware", "--agent", "heuristic", "--out", str(tmp_path / "out"),
                 "--yes", f"--{name}", str(path)])  # fmt: skip
    err = capsys.readouterr().err
    assert code != 0 and message in err and str(path) in err and "Traceback" not in err


def test_a_ray_address_where_nothing_listens_is_named_without_waiting_on_ray(monkeypatch):
    pytest.importorskip("ray")
    import ray

    def never(*args, **kwargs):
        raise AssertionError("ray.init was asked to join an address where nothing listens")

    monkeypatch.setattr(ray, "init", never)
    with pytest.raises(
        SystemExit, match=r"cannot join the Ray cluster at '127.0.0.1:1': nothing answers there"
    ):
        main(["evaluate", "--agent", "heuristic", "--objects", "3", "--trials", "2", "--ray-address", "127.0.0.1:1",
              "--no-progress"])  # fmt: skip


def test_a_full_disk_at_a_checkpoint_is_a_message_and_keeps_the_earlier_checkpoints(
    tmp_path, monkeypatch, capsys
):
    run = tmp_path / "run"
    real_save, saves = torch.save, []

    def save(obj, f, *args, **kwargs):
        saves.append(1)
        if list_checkpoints(run / "checkpoints"):  # the first checkpoint is written; the disk fills after it
            raise RuntimeError(
                "[enforce fail at inline_container.cc:778] . PytorchStreamWriter failed writing file"
            )
        return real_save(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", save)
    code = main(["train", "--preset", "fast", "--iterations", "8", "--run-dir", str(run), "--no-progress",
                 "--set", *TINY_TRAINING, "training.tensorboard=false"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 1 and "cannot write checkpoint ckpt-00000008" in err and "Traceback" not in err
    assert [iteration for iteration, _ in list_checkpoints(run / "checkpoints")] == [4]
    assert not [p for p in (run / "checkpoints").iterdir() if p.name.startswith(".tmp-")]


def test_a_cut_log_resumes_from_the_checkpoint_its_rows_still_reach_with_no_gap(learned_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(learned_run, run)
    whole = read_csv_rows(run / "log.csv")
    (run / "log.csv").write_text(
        "".join((run / "log.csv").read_text().splitlines(keepends=True)[:7])  # header + 6 rows: ckpt 4 fits
    )
    said = []
    train(_config(8), run, resume=True, progress=False, report=said.append)
    rows = read_csv_rows(run / "log.csv")
    assert [r["iteration"] for r in rows] == [r["iteration"] for r in whole]  # no gap: iterations 4-7 again
    assert any("had written 8 rows of log.csv, which now holds 6" in line for line in said)
    assert [iteration for iteration, _ in list_checkpoints(run / "checkpoints")][:1] == [8]


def test_sigterm_stops_training_saying_how_to_resume(tmp_path):
    import signal
    import subprocess
    import time

    from cli_helpers import pushgrasp_command

    run = tmp_path / "run"
    command = pushgrasp_command("train", "--preset", "fast", "--iterations", "400", "--run-dir", run,
                                "--no-progress", "--set", *TINY_TRAINING, "training.tensorboard=false")  # fmt: skip
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not list_checkpoints(run / "checkpoints") and time.monotonic() < deadline:
            time.sleep(0.2)
        process.send_signal(signal.SIGTERM)
        _out, err = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 143, err
    assert "pushgrasp train: terminated (SIGTERM);" in err and "--resume` continues from iteration" in err
    assert "Traceback" not in err


def test_a_log_that_is_not_text_is_named_on_resume_and_left_as_it_is(learned_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(learned_run, run)
    (run / "log.csv").write_bytes(b"\xff\xfe" + (run / "log.csv").read_bytes())
    spoilt = (run / "log.csv").read_bytes()
    with pytest.raises(ValueError, match=r"log .*log\.csv' is not UTF-8 text"):
        train(_config(12), run, resume=True, progress=False, report=_quiet)
    assert (run / "log.csv").read_bytes() == spoilt
