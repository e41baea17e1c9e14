"""pushgrasp.io: atomic writes keep the umask's permissions, leave nothing half-written, locks exclude."""

from __future__ import annotations

import json
import os
import signal
import stat
import threading
import time

import numpy as np
import pytest
from PIL import Image

from pushgrasp.evaluation.pictures import save_gif
from pushgrasp.evaluation.qmaps import save_picture
from pushgrasp.io import (
    TERMINATED,
    Terminated,
    atomic_write,
    atomic_write_json,
    atomic_write_npy,
    atomic_write_text,
    check_writable,
    exclusive_lock,
    interrupts_deferred,
    terminate_as_interrupt,
)


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    try:
        yield 0o644
    finally:
        os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_every_writer_gives_the_umask_permissions(tmp_path, umask_022) -> None:
    frame = Image.new("RGB", (4, 4), (200, 10, 10))
    written = [
        atomic_write_json(tmp_path / "a" / "r.json", {"x": 1}),
        atomic_write_text(tmp_path / "t.md", "hi\n"),
        atomic_write_npy(tmp_path / "a.npy", np.arange(3)),
        atomic_write(tmp_path / "b.bin", lambda handle: handle.write(b"\x00")),
        save_gif([frame, Image.new("RGB", (4, 4), (10, 200, 10))], tmp_path / "g.gif"),
        save_picture(frame, tmp_path / "p.png"),
    ]
    assert {p.name: _mode(p) for p in written} == {p.name: umask_022 for p in written}
    assert json.loads((tmp_path / "a" / "r.json").read_text()) == {"x": 1}
    assert np.load(tmp_path / "a.npy").tolist() == [0, 1, 2]
    assert Image.open(tmp_path / "g.gif").n_frames == 2
    names = {p.name for p in tmp_path.rglob("*")}
    assert not [n for n in names if ".tmp" in n]  # no temporary left behind


def test_a_failed_write_keeps_the_old_file(tmp_path) -> None:
    path = atomic_write_text(tmp_path / "r.json", "old")

    def boom(handle):
        handle.write(b"half")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        atomic_write(path, boom)
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["r.json"]
    with pytest.raises(ValueError, match="Out of range float"):
        atomic_write_json(path, {"x": float("nan")}, allow_nan=False)
    assert path.read_text() == "old"


def test_exclusive_lock_refuses_a_second_holder(tmp_path) -> None:
    lock = tmp_path / "run" / ".lock"
    with exclusive_lock(lock, lambda: RuntimeError("busy")):
        with pytest.raises(RuntimeError, match="busy"):  # flock is per open file: a second open conflicts
            with exclusive_lock(lock, lambda: RuntimeError("busy")):
                pass
    with exclusive_lock(lock, lambda: RuntimeError("busy")):  # released afterwards
        pass


def test_check_writable_names_the_problem(tmp_path) -> None:
    assert (
        check_writable(tmp_path / "new" / "deeper" / "r.json", "--out")
        == tmp_path / "new" / "deeper" / "r.json"
    )
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match=r"--out .*is a file, so the path cannot be created"):
        check_writable(tmp_path / "file" / "r.json", "--out")
    with pytest.raises(ValueError, match=r"--run-dir .*exists and is not a directory"):
        check_writable(tmp_path / "file", "--run-dir", directory=True)
    with pytest.raises(ValueError, match=r"--out .*is a directory"):
        check_writable(tmp_path, "--out")
    locked = tmp_path / "ro"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):  # root ignores permissions
            pytest.skip("running as a user whom directory permissions do not stop")
        with pytest.raises(ValueError, match="is not writable"):
            check_writable(locked / "r.json", "--out")
    finally:
        locked.chmod(0o700)


@pytest.fixture
def python_sigint_handler():
    """Python's own SIGINT handler for the test, as in a terminal: a test run started in the background of a
    non-interactive shell inherits SIGINT ignored (and then, rightly, a deferred block raises nothing)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_ctrl_c_during_a_deferred_block_lands_after_it_whole(python_sigint_handler):
    done = []
    with pytest.raises(KeyboardInterrupt):
        with interrupts_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the signal is handled here: recorded, not raised
            done.append("the rest of the block")
    assert done == ["the rest of the block"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handler is restored
    with interrupts_deferred():  # nothing caught: nothing raised
        done.append("again")
    assert done[-1] == "again"


def test_an_ignored_ctrl_c_stays_ignored_through_a_deferred_block():
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a background job of a non-interactive shell
    try:
        with interrupts_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN  # nothing raised, still ignored
    finally:
        signal.signal(signal.SIGINT, previous)


def test_interrupts_deferred_is_a_no_op_outside_the_main_thread():
    outcome = []
    thread = threading.Thread(target=lambda: outcome.append(_deferred_in_thread()))
    thread.start()
    thread.join()
    assert outcome == ["ran"]


def _deferred_in_thread() -> str:
    with interrupts_deferred():
        return "ran"


def test_sigterm_stops_a_block_as_ctrl_c_would_and_waits_for_a_deferred_one():
    before = signal.getsignal(signal.SIGTERM)  # another test's library (Ray) may have set one
    done = []
    with pytest.raises(Terminated), terminate_as_interrupt():
        with interrupts_deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)  # recorded, not raised, until the checkpoint's block ends
            done.append("the rest of the block")
        done.append("never")
    assert done == ["the rest of the block"]
    assert signal.getsignal(signal.SIGTERM) == before  # put back
    assert isinstance(Terminated(), KeyboardInterrupt) and TERMINATED == 143
