"""Pretrained files: export from a training checkpoint, load anywhere ``--checkpoint`` is taken, and the
model shipped in the package."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from cli_helpers import TINY_TRAINING, pushgrasp
from pushgrasp.agents.pretrained import (
    PRETRAINED,
    PRETRAINED_FORMAT,
    load_pretrained,
    pretrained_path,
)
from pushgrasp.runs.loading import export_pretrained, load_policy, loaded_precision


def _obs(shape, seed=0):
    rng = np.random.default_rng(seed)
    color = rng.integers(0, 255, (*shape, 3), dtype=np.uint8)
    depth = rng.uniform(0.0, 0.05, shape).astype(np.float32)
    return {"color": color, "depth": depth}


def test_export_keeps_the_network_config_and_provenance(trained_run, tmp_path):
    out = export_pretrained(trained_run, tmp_path / "m.pt", dtype="float16", command="pushgrasp train ...")
    document = torch.load(out, weights_only=True)
    assert document["format"] == PRETRAINED_FORMAT and document["agent_name"] == "medqn"
    assert document["env"] == {
        "robot": "floating",
        "resolution": 0.008,
        "heightmap": "ortho",
        "object_set": "blocks",
        "depth_filter": "none",
    }
    floats = [t for t in document["network"].values() if t.is_floating_point()]
    assert floats and all(t.dtype == torch.float16 for t in floats)
    provenance = document["provenance"]
    assert provenance["iteration"] == 4 and provenance["seed"] == 1 and provenance["run"] == "run"
    assert provenance["command"] == "pushgrasp train ..." and provenance["training_wall_seconds"] > 0
    assert document["train_config"]["network"]["rotations"] == 4
    assert not list(tmp_path.glob(".*tmp*"))  # written atomically, nothing left behind


def test_an_exported_policy_acts_like_its_checkpoint(trained_run, tmp_path):
    checkpoint = load_policy(trained_run)
    for dtype, tolerance in (("float32", 1e-6), ("float16", 5e-2)):
        path = export_pretrained(trained_run, tmp_path / f"{dtype}.pt", dtype=dtype)
        exported = load_policy(path)
        assert exported.heightmap_shape == checkpoint.heightmap_shape == (56, 56)
        assert (
            exported.env_defaults
            == checkpoint.env_defaults
            == {
                "robot": "floating",
                "resolution": 0.008,
                "heightmap": "ortho",
                "object_set": "blocks",
                "depth_filter": "none",
            }
        )
        obs = _obs(exported.heightmap_shape)
        q_checkpoint, q_exported = checkpoint.q_maps(obs), exported.q_maps(obs)
        scale = float(np.abs(q_checkpoint).max()) + 1e-6
        assert np.abs(q_checkpoint - q_exported).max() / scale < tolerance, dtype
    float32 = load_policy(tmp_path / "float32.pt")
    rng = np.random.default_rng(0)
    assert float32.act(obs, rng) == checkpoint.act(obs, np.random.default_rng(0))


def test_export_sets_the_deployed_depth_filter_and_keeps_the_trained_one(trained_run, tmp_path):
    out = export_pretrained(trained_run, tmp_path / "filtered.pt", depth_filter="median-level")
    document = torch.load(out, weights_only=True)
    assert document["env"]["depth_filter"] == "median-level"
    assert document["provenance"]["trained_depth_filter"] == "none"
    assert document["train_config"]["env"]["depth_filter"] == "none"
    assert load_policy(out).env_defaults["depth_filter"] == "median-level"
    with pytest.raises(ValueError, match=r"depth_filter.*'blur'"):
        export_pretrained(trained_run, tmp_path / "bad.pt", depth_filter="blur")
    assert not (tmp_path / "bad.pt").exists()


def test_bad_files_and_names_are_reported(tmp_path):
    with pytest.raises(ValueError, match="unknown pretrained model 'nope'"):
        pretrained_path("nope")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="cannot read"):
        load_pretrained(junk)
    torch.save({"format": "something/else"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a pretrained model"):
        load_pretrained(tmp_path / "other.pt")
    with pytest.raises(ValueError, match="does not exist"):
        load_policy(tmp_path / "missing")
    with pytest.raises(ValueError, match="dtype"):
        export_pretrained(tmp_path, tmp_path / "x.pt", dtype="int8")


def test_export_cli_writes_a_file_evaluate_accepts(trained_run, tmp_path):
    out = tmp_path / "cli.pt"
    result = pushgrasp("export", "--checkpoint", trained_run, "--out", out, "--command", "train it")
    assert str(out) in result.stdout and out.stat().st_size > 0
    evaluated = pushgrasp(
        "evaluate", "--checkpoint", out, "--protocol", "clutter", "--trials", "1", "--objects", "2",
        "--max-actions", "2", "--no-progress", "--torch-threads", "1",
    )  # fmt: skip
    assert "Table 4" in evaluated.stdout
    filtered = tmp_path / "filtered.pt"
    pushgrasp("export", "--checkpoint", trained_run, "--out", filtered, "--depth-filter", "median-level")
    result_path = tmp_path / "filtered.json"
    pushgrasp(
        "evaluate", "--checkpoint", filtered, "--protocol", "clutter", "--trials", "1", "--objects", "2",
        "--max-actions", "2", "--no-progress", "--torch-threads", "1", "--out", result_path,
    )  # fmt: skip
    assert json.loads(result_path.read_text())["protocol"].endswith("+median-level")
    missing = pushgrasp("export", "--checkpoint", tmp_path / "none", "--out", out, check=False)
    assert missing.returncode != 0 and "does not exist; export takes a training run" in missing.stderr


# -- the shipped model ---------------------------------------------------------------------------------

TABLE, BLOCK = (71, 71, 76), (73, 113, 156)
"""The table's and a blue VPG block's colours in the simulator's orthographic heightmaps."""
CELL = 0.004
"""The shipped model's heightmap cell (112² over VPG's 0.448 m workspace)."""


def tabletop(*blocks: tuple[int, int, int, int]) -> dict[str, np.ndarray]:
    """A hand-made 112² observation: the bare table with 5 cm tall blocks ``(row, col, half_rows,
    half_cols)`` covering rows ``row - half_rows .. row + half_rows - 1`` (and the same for columns)."""
    color = np.empty((112, 112, 3), np.uint8)
    color[:] = TABLE
    depth = np.zeros((112, 112), np.float32)
    for row, col, half_rows, half_cols in blocks:
        cells = np.s_[row - half_rows : row + half_rows, col - half_cols : col + half_cols]
        color[cells], depth[cells] = BLOCK, 0.05
    return {"color": color, "depth": depth}


def metres_from_centre(action, block) -> float:
    row, col = block[0] - 0.5, block[1] - 0.5  # the middle of the block's cells
    return CELL * float(np.hypot(action.row - row, action.col - col))


def rotation_steps(a: int, b: int, rotations: int = 16) -> int:
    """How many rotation steps apart two rotations are, either way round."""
    return min((a - b) % rotations, (b - a) % rotations)


@pytest.fixture(scope="module")
def shipped():
    torch.set_num_threads(1)
    return load_policy("default")


def test_the_shipped_model_is_small_self_describing_and_loads_by_name(shipped):
    path = pretrained_path("default")
    assert path.name == PRETRAINED["default"] and path.stat().st_size <= 30 * 1024 * 1024
    document = torch.load(path, weights_only=True)
    assert document["format"] == PRETRAINED_FORMAT and document["agent_name"] == "medqn"
    assert document["env"]["object_set"] == "blocks"
    provenance = document["provenance"]
    assert provenance["iteration"] >= 500 and provenance["command"].startswith("pushgrasp train")
    assert shipped.name == "medqn" and shipped.heightmap_shape == (112, 112) and shipped.num_rotations == 16
    assert shipped.env_defaults["resolution"] == CELL
    # Deployed as docs/results/sim3/criteria-depth-filter.txt chose on validation tables: as trained, unfiltered.
    assert document["env"]["depth_filter"] == "none" == provenance["trained_depth_filter"]
    assert shipped.env_defaults["depth_filter"] == "none"


# What the shipped model reliably does on hand-made tables (measured: a lone 4.8 cm block at each of 49
# places, 12 cells apart, is grasped within 1.9 cm of its centre; a 4.8 × 9.6 cm bar at each of 25 places,
# both ways round, is grasped across its narrow side, within 0.2 cm of its long axis and 3.0 cm of its
# centre along it; each pair below at one of its blocks). A loader that gets the weights wrong (a fresh
# network pushes, its grasp Q-values are ≈ 1.1), or transposes the image (the blocks below lie off the
# diagonal: it would grasp 27 cm away, or along a bar) fails them. Trained in randomised looks, the model
# acts alike on swapped colour channels, so only its exact values (the last test here) catch that.


@pytest.mark.parametrize("block", [(32, 80, 6, 6), (80, 32, 6, 6), (44, 68, 6, 6), (24, 56, 6, 6)])
def test_the_shipped_model_grasps_a_lone_block_near_its_centre(shipped, block):
    shipped.reset()
    obs = tabletop(block)
    action = shipped.act(obs, np.random.default_rng(0))
    assert action.primitive == 1, action
    assert metres_from_centre(action, block) <= 0.02, action
    q = shipped.q_maps(obs)
    assert q.shape == (2, 16, 112, 112) and np.isfinite(q).all()
    assert 9.0 < q[1].max() < 13.0  # measured 10.7-10.8: a grasp is worth ~10 and clears the table
    assert q[1].max() > q[0].max() + 3.0  # a grasp beats any push here (measured 6.2-6.4)


@pytest.mark.parametrize(
    ("bar", "across"),
    [
        ((40, 72, 6, 12), (4, 12)),
        ((72, 40, 6, 12), (4, 12)),
        ((40, 72, 12, 6), (0, 8)),
        ((72, 40, 12, 6), (0, 8)),
    ],
)
def test_the_shipped_model_closes_across_a_bars_narrow_side(shipped, bar, across):
    """A 4.8 × 9.6 cm bar along the columns (world x) or the rows (world y): rotation k closes the fingers
    along (cos k·22.5°, sin k·22.5°), so across a bar along x is k = 4 or 12, across one along y k = 0 or 8.
    The grasp lands on the bar's long axis, anywhere along the bar but its last centimetre."""
    shipped.reset()
    action = shipped.act(tabletop(bar), np.random.default_rng(0))
    row, col, half_rows, _ = bar
    along_columns = half_rows == 6
    off_axis = abs((action.row if along_columns else action.col) - ((row if along_columns else col) - 0.5))
    along = abs((action.col if along_columns else action.row) - ((col if along_columns else row) - 0.5))
    assert action.primitive == 1 and CELL * off_axis <= 0.005 and CELL * along <= 0.038, action
    assert min(rotation_steps(action.rotation, k) for k in across) <= 1, action


@pytest.mark.parametrize(
    "blocks",
    [
        ((32, 80, 6, 6), (80, 32, 6, 6)),
        ((40, 40, 6, 6), (72, 80, 6, 6)),
        ((56, 40, 6, 6), (56, 72, 6, 6)),
    ],
)
def test_the_shipped_model_grasps_one_of_two_blocks(shipped, blocks):
    shipped.reset()
    action = shipped.act(tabletop(*blocks), np.random.default_rng(0))
    assert action.primitive == 1, action
    assert min(metres_from_centre(action, b) for b in blocks) <= 0.02, action


def test_the_shipped_model_values_an_empty_table_below_a_block(shipped):
    empty = shipped.q_maps(tabletop())[1].max()
    block = shipped.q_maps(tabletop((32, 80, 6, 6)))[1].max()
    assert empty < block - 3.0  # measured 6.5 against 10.8: nothing there to grasp


def test_the_shipped_model_gives_its_measured_values_on_one_table():
    """The fp32 values measured on one hand-made table (a block and a bar): a loader that swaps the colour
    channels moves the grasp maximum by 0.13, one that transposes the image by 0.30, 25 and 60 times the
    tolerance, which leaves room for another CPU's fp32 rounding."""
    policy = load_policy("default", precision="fp32")
    q = policy.q_maps(tabletop((32, 80, 6, 6), (72, 40, 12, 6)))
    measured = [float(q[0].max()), float(q[1].max()), float(q[0].mean()), float(q[1].mean())]
    np.testing.assert_allclose(measured, [9.2246, 16.509, 7.4449, 6.7144], atol=0.005)
    assert np.unravel_index(q[1].argmax(), q[1].shape) == (0, 64, 40)  # on the bar, across it


def test_a_local_path_named_like_a_shipped_model_wins(tmp_path, monkeypatch, trained_run):
    monkeypatch.chdir(tmp_path)
    export_pretrained(trained_run, Path("default"))
    assert load_policy("default").heightmap_shape == (56, 56)  # the local file, not the shipped 112² one


# -- the evaluation policy: no second try where the scene has not changed ---------------------------------


class _PeakAgent:
    """Q-maps with one grasp peak at (20, 30) and a lower one at (40, 10), whatever the observation."""

    heightmap_shape = (56, 56)
    num_rotations = 4
    primitives = (0, 1)
    last_q_maps = None

    class online:  # mimics the agent's attribute
        @staticmethod
        def q_maps(color, depth):
            q = np.zeros((2, 4, 56, 56), dtype=np.float32)
            q[1, 2, 20, 30], q[1, 1, 40, 10], q[0, 0, 5, 5] = 3.0, 2.0, 1.0
            return q


def test_greedy_policy_does_not_repeat_an_action_on_an_unchanged_scene():
    from pushgrasp.agents.greedy import GreedyAgentPolicy

    policy = GreedyAgentPolicy(_PeakAgent(), env_defaults={"resolution": 0.008}, repeat_radius=0.02)
    obs = _obs((56, 56))
    rng = np.random.default_rng(0)
    first = policy.act(obs, rng)
    assert (first.primitive, first.rotation, first.row, first.col) == (1, 2, 20, 30)
    same_scene = {"color": obs["color"], "depth": obs["depth"].copy()}
    second, third = policy.act(same_scene, rng), policy.act(same_scene, rng)
    assert (second.primitive, second.row, second.col) == (1, 40, 10)  # the next-best grasp, 2+ cells away
    assert (third.primitive, third.row, third.col) == (0, 5, 5)  # then a push
    changed = {"color": obs["color"], "depth": obs["depth"] + 0.05}  # the whole table moved 5 cm
    assert policy.act(changed, rng) == first  # a changed scene forgets what was tried
    policy.act(changed, rng)
    policy.reset()
    assert policy.act(changed, rng) == first  # so does a new trial
    with pytest.raises(ValueError, match="repeat_radius"):
        GreedyAgentPolicy(_PeakAgent(), repeat_radius=-1)


def test_repeat_radius_zero_is_the_agents_plain_argmax_which_repeats_itself(shipped):
    """With ``repeat_radius=0`` the policy is the agent's own greedy ``act``: the argmax of its Q-maps, the
    same action again on the unchanged scene; the default radius moves off it."""
    from pushgrasp.agents.greedy import GreedyAgentPolicy
    from pushgrasp.agents.policy import Action

    agent, rng = shipped.agent, np.random.default_rng(0)
    obs = tabletop((32, 80, 6, 6))
    same_scene = {"color": obs["color"].copy(), "depth": obs["depth"].copy()}
    q = agent.online.q_maps(obs["color"], obs["depth"])
    argmax = Action(*(int(v) for v in np.unravel_index(int(np.argmax(q)), q.shape)))
    plain = GreedyAgentPolicy(agent, env_defaults=shipped.env_defaults, repeat_radius=0)
    first = plain.act(obs, rng)
    assert first == argmax and first.primitive == 1
    assert plain.act(same_scene, rng) == plain.act(same_scene, rng) == first
    np.testing.assert_array_equal(plain.q_maps(same_scene), q)
    default = GreedyAgentPolicy(agent, env_defaults=shipped.env_defaults)  # 2 cm: 5 cells
    assert default.act(obs, rng) == first
    second = default.act(same_scene, rng)
    assert second != first
    assert (
        second.primitive != first.primitive
        or max(abs(second.row - first.row), abs(second.col - first.col)) > 5
    )


# -- fine-tuning from a pretrained file ---------------------------------------------------------------


def test_a_run_can_start_from_pretrained_weights(trained_run, tmp_path):
    from pushgrasp.runs.checkpoint import list_checkpoints

    donor = export_pretrained(trained_run, tmp_path / "donor.pt")
    run = tmp_path / "finetune"
    result = pushgrasp(
        "train", "--run-dir", run, "--iterations", "1", "--no-progress", "--seed", "4",
        "--set", *TINY_TRAINING, f"training.init_from={donor}", "agent.lr=1e-4",
    )  # fmt: skip
    assert "initialised from" in result.stderr
    (_, newest), *_ = reversed(list_checkpoints(run / "checkpoints"))
    start = load_policy(newest).agent.online.state_dict()  # one iteration: no gradient step yet
    for key, value in load_policy(donor).agent.online.state_dict().items():
        torch.testing.assert_close(start[key], value)
    missing = pushgrasp(
        "train", "--run-dir", tmp_path / "bad", "--iterations", "1", "--no-progress",
        "--set", *TINY_TRAINING, "training.init_from=nowhere", check=False,
    )  # fmt: skip
    assert missing.returncode != 0 and "training.init_from='nowhere' does not exist" in missing.stderr
    assert not (tmp_path / "bad").exists()


def test_the_shipped_model_runs_bf16_only_where_the_device_computes_it(shipped, monkeypatch):
    from pushgrasp.models import qnetwork

    document = torch.load(pretrained_path("default"), weights_only=True)
    assert document["agent_config"]["network"]["precision"] == "auto"  # how the shipped model was saved
    assert {t.dtype for t in document["network"].values() if t.is_floating_point()} == {torch.float32}
    assert (
        loaded_precision("bf16") == loaded_precision("auto") == "auto" and loaded_precision("fp32") == "fp32"
    )
    agent = shipped.agent
    assert agent.online.config.precision == agent.config.network.precision == "auto"
    assert agent.target is None or agent.target.config.precision == "auto"
    obs = _obs(shipped.heightmap_shape)
    monkeypatch.setattr(qnetwork, "_native_bf16", lambda _device: False)  # an AVX2-only CPU
    emulated_cpu = shipped.q_maps(obs)
    forced = load_policy("default", precision="bf16")  # the user insists
    assert forced.agent.online.config.precision == "bf16"
    as_fp32 = load_policy("default", precision="fp32").q_maps(obs)
    np.testing.assert_array_equal(emulated_cpu, as_fp32)  # auto ran fp32 there
    in_bf16 = forced.q_maps(obs)
    scale = float(np.abs(as_fp32).max())
    assert 0 < float(np.abs(in_bf16 - as_fp32).max()) / scale < 0.05  # bf16's rounding, not another model
    monkeypatch.setattr(qnetwork, "_native_bf16", lambda _device: True)  # AMX or AVX-512 BF16
    np.testing.assert_array_equal(shipped.q_maps(obs), in_bf16)
    with pytest.raises(ValueError, match=r"precision must be one of \('fp32', 'bf16', 'auto'\), got 'half'"):
        load_policy("default", precision="half")
