"""Exact resume: 2K iterations straight equal K, a resume in a new process, and K more — bit for bit.

Also: a SIGKILL while the 2K checkpoint is being written leaves the K one usable (and resuming from it
still ends where the straight run ended); a corrupt newest checkpoint is reported by path and the previous
one used. Every run is a subprocess of ``python -m pushgrasp train`` with a tiny configuration (2 objects,
56² heightmaps, 4 rotations, a checkpoint in mid-episode).
"""

import json
import os
import shutil
import signal
import subprocess
from pathlib import Path

import pytest
import torch

from cli_helpers import RESUME_CHECKPOINT_EVERY, RESUME_TRAINING, pushgrasp, pushgrasp_command
from pushgrasp.runs.checkpoint import PAUSE_ENV, latest_checkpoint
from pushgrasp.runs.logs import TIMING_COLUMNS, read_csv_rows

K = RESUME_CHECKPOINT_EVERY
pytestmark = pytest.mark.slow  # every test here shares the `runs` fixture: three training runs


def _args(run_dir: Path, iterations: int, resume: bool = False) -> list[str]:
    """``pushgrasp train`` arguments: a fresh run (fast preset, seed 4 — its K-th iteration falls inside an
    episode, which the test checks — RESUME_TRAINING) or a resume."""
    args = ["train", "--run-dir", run_dir, "--iterations", iterations, "--no-progress"]
    if resume:
        return [*args, "--resume"]
    return [*args, "--preset", "fast", "--seed", "4", "--set", *RESUME_TRAINING]


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != PAUSE_ENV}


def _train(run_dir: Path, iterations: int, resume: bool = False) -> subprocess.CompletedProcess:
    return pushgrasp(*_args(run_dir, iterations, resume), env=_env())


def _flatten(tree, prefix=""):
    if isinstance(tree, dict):
        for key, value in tree.items():
            yield from _flatten(value, f"{prefix}/{key}")
    elif isinstance(tree, list | tuple):
        for index, value in enumerate(tree):
            yield from _flatten(value, f"{prefix}[{index}]")
    else:
        yield prefix, tree


def _agent_state(run_dir: Path, iteration: int) -> dict:
    path = run_dir / "checkpoints" / f"ckpt-{iteration:08d}" / "agent.pt"
    return dict(_flatten(torch.load(path, weights_only=True)))


def assert_same_state(a: Path, b: Path, iteration: int) -> None:
    sa, sb = _agent_state(a, iteration), _agent_state(b, iteration)
    assert sa.keys() == sb.keys()
    tensors = [k for k in sa if torch.is_tensor(sa[k])]
    assert len(tensors) > 100  # online + target networks, Adam moments, rng states
    different = [k for k in tensors if not torch.equal(sa[k], sb[k])]
    assert not different, f"tensors differ: {different[:5]}"
    assert {k: v for k, v in sa.items() if k not in tensors} == {
        k: v for k, v in sb.items() if k not in tensors
    }


def _rows(run_dir: Path) -> list[dict[str, str]]:
    return [
        {k: v for k, v in row.items() if k not in TIMING_COLUMNS}
        for row in read_csv_rows(run_dir / "log.csv")
    ]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A: 2K straight. B: K, copied aside as C (for the kill test) and D-base, then resumed to 2K."""
    root = tmp_path_factory.mktemp("resume")
    a, b = root / "A", root / "B"
    _train(a, 2 * K)
    _train(b, K)
    shutil.copytree(b, root / "B-at-K")
    resumed = _train(b, 2 * K, resume=True)
    return {"root": root, "A": a, "B": b, "B-at-K": root / "B-at-K", "resumed": resumed}


def test_resume_in_a_new_process_is_bit_exact(runs):
    a, b = runs["A"], runs["B"]
    trainer = json.loads((runs["B-at-K"] / "checkpoints" / f"ckpt-{K:08d}" / "trainer.json").read_text())
    assert trainer["loop"]["episode_open"], "the test should resume in mid-episode"
    assert trainer["loop"]["gradient_steps"] > 0, "the test should resume after learning started"
    assert f"from ckpt-{K:08d}" in runs["resumed"].stderr
    assert_same_state(a, b, 2 * K)
    rows_a, rows_b = _rows(a), _rows(b)
    assert len(rows_a) == len(rows_b) == 2 * K
    assert rows_a == rows_b
    assert all(float(r["seconds"]) > 0 for r in read_csv_rows(b / "log.csv"))
    assert [int(r["iteration"]) for r in rows_b] == list(range(2 * K))


def test_sigkill_while_saving_then_resume(runs, tmp_path):
    c = tmp_path / "C"
    shutil.copytree(runs["B-at-K"], c)
    flag = tmp_path / "paused"
    env = {**_env(), PAUSE_ENV: f"after:replay:{flag}"}
    proc = subprocess.Popen(
        pushgrasp_command(*_args(c, 2 * K, resume=True)),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        for _ in range(1200):  # ≤ 120 s to reach the 2K checkpoint's hook
            if flag.exists() or proc.poll() is not None:
                break
            try:
                proc.wait(timeout=0.1)
            except subprocess.TimeoutExpired:
                pass
        assert flag.exists(), f"the trainer never paused: {proc.communicate()[1][-2000:]}"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert len(read_csv_rows(c / "log.csv")) == 2 * K  # the log ran ahead of the last good checkpoint
    assert [p.name for p in (c / "checkpoints").iterdir() if p.name.startswith(".tmp-")]
    assert latest_checkpoint(c / "checkpoints", report=pytest.fail).iteration == K
    result = _train(c, 2 * K, resume=True)
    assert f"from ckpt-{K:08d}" in result.stderr
    assert_same_state(runs["A"], c, 2 * K)
    assert _rows(c) == _rows(runs["A"])  # the rows after K were truncated, then written again


def test_corrupt_newest_checkpoint_is_reported_and_the_previous_used(runs, tmp_path):
    d = tmp_path / "D"
    shutil.copytree(runs["A"], d)
    newest = d / "checkpoints" / f"ckpt-{2 * K:08d}"
    weights = newest / "agent.pt"
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0x01
    weights.write_bytes(bytes(data))
    result = _train(d, 2 * K, resume=True)
    assert str(newest) in result.stderr and "sha256" in result.stderr
    assert f"from ckpt-{K:08d}" in result.stderr
    assert_same_state(runs["A"], d, 2 * K)  # the redone iterations rewrote the checkpoint identically
    assert _rows(d) == _rows(runs["A"])


def test_resume_refuses_a_changed_config(runs, tmp_path):
    e = tmp_path / "E"
    shutil.copytree(runs["B-at-K"], e)
    result = pushgrasp(*_args(e, 2 * K, resume=True), "--set", "agent.lr=0.5", env=_env(), check=False)
    assert result.returncode == 2
    assert "agent.lr: 0.001 → 0.5" in result.stderr
    fresh = pushgrasp(*_args(e, 2 * K), env=_env(), check=False)
    assert fresh.returncode == 2 and "already holds a run" in fresh.stderr
