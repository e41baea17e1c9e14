"""Ctrl-C in ``pushgrasp train --workers``, as a terminal sends it (SIGINT to the whole job: the learner, Ray
and its actors): the run stops, says where a resume continues, and the resume does."""

import os
import signal
import subprocess
import time

import pytest

from cli_helpers import TINY_TRAINING, pushgrasp, pushgrasp_command
from pushgrasp.io import INTERRUPTED

pytestmark = pytest.mark.slow  # a real Ray run in a subprocess


def test_ctrl_c_stops_a_distributed_run_and_resume_continues_it(tmp_path):
    pytest.importorskip("ray", reason="the distributed tests need Ray: pip install -e '.[ray]'")
    run_dir = tmp_path / "run"
    command = pushgrasp_command("train", "--preset", "fast", "--iterations", 100000, "--seed", 1, "--workers", 1,
                                "--run-dir", run_dir, "--no-progress", "--set", *TINY_TRAINING)  # fmt: skip
    # its own process group, as a shell runs a job: Ctrl-C reaches every process of it. SIGINT as a terminal's
    # job has it: a test run started in the background of a non-interactive shell inherits it ignored.
    job = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 300
        while not list((run_dir / "checkpoints").glob("ckpt-*")):
            assert job.poll() is None, job.communicate()[1][-2000:]
            assert time.monotonic() < deadline, "no checkpoint within 300 s"
            time.sleep(0.5)
        os.killpg(job.pid, signal.SIGINT)
        _, err = job.communicate(timeout=120)
    finally:
        if job.poll() is None:
            os.killpg(job.pid, signal.SIGKILL)
    assert job.returncode == INTERRUPTED, err[-2000:]
    assert "interrupted" in err and "--resume" in err and "continues from iteration" in err
    newest = max(int(p.name.split("-")[1]) for p in (run_dir / "checkpoints").glob("ckpt-*"))
    assert f"from iteration {newest} " in err  # the newest checkpoint is the one a resume takes
    resumed = pushgrasp(
        "train", "--run-dir", run_dir, "--resume", "--iterations", newest + 4, "--no-progress"
    )
    assert f"trained {newest + 4} iterations" in resumed.stdout and f"resumed from {newest}" in resumed.stdout
