"""``pushgrasp evaluate`` and ``pushgrasp plot`` as a user runs them, and checkpoint loading."""

import json
import shutil
from statistics import mean

import numpy as np
import pytest

from cli_helpers import pushgrasp
from pushgrasp.evaluation.metrics import vpg_trial
from pushgrasp.evaluation.report import RESULT_KEYS, TRIAL_KEYS, trial_stats, validate_result
from pushgrasp.runs.vpg_session import read_vpg_session, vpg_session_figures
from pushgrasp.sim.objects import BLOCKS_DIR
from pushgrasp.sim.testcases import VPG_TEST_CASES_DIR

CASES = VPG_TEST_CASES_DIR  # the package's own copies of VPG's test cases and blocks
BLOCKS = BLOCKS_DIR


def _vpg_kept(outcomes: str) -> str:
    """The actions VPG's main.py would have run: it resets the scene once its push + grasp no-change counters
    pass 10, testing them before counting the latest action (so one more action runs)."""
    counters = {"push": 0, "grasp": 0}
    for k, code in enumerate(outcomes, start=1):
        counter = "grasp" if code in "GFf" else "push"
        counters[counter] = 0 if code.isupper() else counters[counter] + 1
        if sum(counters.values()) > 10:
            return outcomes[: k + 1]
    return outcomes


def figures_of(trials: list[dict]) -> dict:
    """Every figure of a result recomputed from its trial records (report.py's formulas, written out)."""
    n = len(trials)
    kept = [(_vpg_kept(t["outcomes"]), t["objects"]) for t in trials]
    complete = [(codes, objects) for codes, objects in kept if objects >= 1 and codes.count("G") >= objects]
    grasps = sum(t["grasp_successes"] for t in trials)
    figures = {
        "completion": 100 * sum(t["cleared"] for t in trials) / n,
        "grasp_success": 100
        * mean(t["grasp_successes"] / t["grasp_attempts"] if t["grasp_attempts"] else 0 for t in trials),
        "action_efficiency": 100
        * mean(min(t["objects"], t["actions"]) / t["actions"] if t["actions"] else 0 for t in trials),
        "vpg_completion": 100 * len(complete) / n,
        "vpg_grasp_success": (
            100 * mean(c.count("G") / sum(x in "GFf" for x in c) for c, _ in complete) if complete else None
        ),
        "vpg_action_efficiency": 100 * mean(objects / len(c) for c, objects in complete)
        if complete
        else None,
    }
    for clock, prefix in (("sim_seconds", ""), ("wall_seconds", "wall_")):
        seconds = sum(t[clock] for t in trials)
        figures[f"{prefix}grasps_per_hour"] = 3600 * grasps / seconds if seconds > 0 else None
        figures[f"{prefix}seconds_per_object"] = seconds / grasps if grasps else None
    return figures


def assert_figures_match_the_trials(document: dict) -> None:
    """The figures, overall and per group, are what the trial records give; the records are consistent."""
    trials = document["trials"]
    for t in trials:  # one outcome letter per action, consistent with the counts
        assert len(t["outcomes"]) == t["actions"] == t["pushes"] + t["grasp_attempts"]
        assert t["outcomes"].count("G") == t["grasp_successes"] <= t["grasp_attempts"]
        assert sum(c in "Pp" for c in t["outcomes"]) == t["pushes"]

    def check(figures: dict, got) -> None:
        for key, value in figures.items():
            assert got(key) == (None if value is None else pytest.approx(value)), key

    check(figures_of(trials), lambda key: document[key])
    groups = {}
    for t in trials:
        groups.setdefault(t["scene"].split("/")[0], []).append(t)
    assert set(document["by_group"]) == set(groups)
    for group, members in groups.items():
        check(figures_of(members), lambda key, g=group: document["by_group"][g][key]["value"])
        assert document["by_group"][group]["completion"]["n"] == len(members)


def test_evaluate_clutter_writes_the_json_table_gif_and_vpg_logs(tmp_path):
    out, pictures, vpg = tmp_path / "r.json", tmp_path / "pictures", tmp_path / "vpg"
    result = pushgrasp(  # no --protocol: clutter is the default
        "evaluate",
        "--agent",
        "heuristic",
        "--trials",
        "2",
        "--objects",
        "3",
        "--resolution",
        "0.004",
        "--out",
        out,
        "--save-pictures",
        pictures,
        "--vpg-logs",
        vpg,
    )
    document = validate_result(json.loads(out.read_text()))
    assert list(document) == list(RESULT_KEYS)
    assert document["protocol"] == "clutter" and document["agent"] == "heuristic"
    assert document["checkpoint"] is None and document["seed"] == 0
    assert len(document["trials"]) == 2
    assert all(list(t) == list(TRIAL_KEYS) and t["objects"] == 3 for t in document["trials"])
    assert all(t["sim_seconds"] > 0 and t["wall_seconds"] > 0 for t in document["trials"])
    assert_figures_match_the_trials(document)
    assert "Table 4" in result.stdout and "| heuristic | clutter-3 | 2 |" in result.stdout
    assert "VPG's rules: completion (%)" in result.stdout
    assert "trial" in result.stderr  # the progress bar, moving once per action
    assert "trial=1/2" in result.stderr and "action=1" in result.stderr and "grasps=" in result.stderr
    assert [p.name for p in pictures.iterdir()] == ["trial-000-clutter-3.gif"]
    # VPG's evaluate.py on the logs reports what our result says under VPG's rules
    session = read_vpg_session(vpg)
    assert len(session.clearance) == 2 and session.clearance[-1] == len(session.actions)
    assert len(session.actions) == sum(vpg_trial(trial_stats(t)).actions for t in document["trials"])
    figures = vpg_session_figures(session, 3)
    assert figures["completion"] == pytest.approx(document["vpg_completion"])
    for key in ("grasp_success", "action_efficiency"):
        assert figures[key] == pytest.approx(document[f"vpg_{key}"])
    assert "VPG's session logs written to" in result.stdout


def test_evaluate_cases_on_two_copied_case_files(tmp_path):
    cases = tmp_path / "cases"
    cases.mkdir()
    for name in ("test-10-obj-00.txt", "test-10-obj-03.txt"):
        shutil.copy(CASES / name, cases / name)
    out = tmp_path / "cases.json"
    result = pushgrasp(
        "evaluate",
        "--agent",
        "random",
        "--protocol",
        "cases",
        "--cases",
        cases,
        "--mesh-dir",
        BLOCKS,
        "--trials",
        "1",
        "--max-actions",
        "4",
        "--resolution",
        "0.004",
        "--no-progress",
        "--out",
        out,
        "--vpg-logs",
        tmp_path / "vpg",
    )
    document = json.loads(out.read_text())
    assert [t["scene"] for t in document["trials"]] == ["test-10-obj-00", "test-10-obj-03"]
    # one VPG session per case (their object counts differ), and the command names where they are
    sessions = [tmp_path / "vpg" / name / "transitions" for name in ("test-10-obj-00", "test-10-obj-03")]
    assert all(path.is_dir() for path in sessions)
    assert f"2 sessions: {sessions[0]} … {sessions[1]}" in result.stdout
    # one trial a case: VPG's evaluate.py cannot take them (np.loadtxt squeezes a one-line log), and it says so
    assert "note: VPG's evaluate.py cannot read 2 of these sessions (1 trial(s)" in result.stdout
    assert all(t["actions"] <= 4 for t in document["trials"])
    assert list(document["by_group"]) == ["test-10-obj-00", "test-10-obj-03"]
    # the objects each file places inside the workspace (VPG parks its spares beside and below the table)
    assert [t["objects"] for t in document["trials"]] == [4, 5]
    assert_figures_match_the_trials(document)
    assert "**all cases**" in result.stdout
    assert result.stderr.count("trial/s") == 0  # --no-progress


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--agent", "heuristic", "--protocol", "single", "--objects", "3"], "exactly 1 object"),
        (["--agent", "heuristic", "--protocol", "cases", "--cases", "/no/such/dir"], "does not exist"),
        (["--agent", "heuristic", "--protocol", "clutter", "--robot", "r2d2"], "unknown robot"),
        (["--checkpoint", "/no/such/run", "--protocol", "clutter"], "does not exist"),
        (["--agent", "heuristic", "--appearance", "marble"], "invalid choice: 'marble'"),
        (["--agent", "heuristic", "--depth-filter", "blur"], "invalid choice: 'blur'"),
    ],
)
def test_evaluate_rejects_bad_arguments_at_once(args, message):
    result = pushgrasp("evaluate", *args, "--no-progress", check=False)
    assert result.returncode != 0 and message in result.stderr


def test_evaluate_in_a_held_out_appearance_says_so_in_its_result(tmp_path):
    out = tmp_path / "wood.json"
    pushgrasp(
        "evaluate", "--agent", "heuristic", "--trials", "1", "--objects", "2", "--max-actions", "3",
        "--resolution", "0.008", "--appearance", "wood", "--no-progress", "--out", out,
    )  # fmt: skip
    document = validate_result(json.loads(out.read_text()))
    assert document["protocol"] == "clutter@wood" and len(document["trials"]) == 1


def test_evaluate_with_a_depth_filter_names_it_in_its_result(tmp_path):
    out = tmp_path / "filtered.json"
    pushgrasp(
        "evaluate", "--agent", "heuristic", "--trials", "1", "--objects", "2", "--max-actions", "2",
        "--resolution", "0.008", "--appearance", "noisy-depth", "--depth-filter", "median-level",
        "--no-progress", "--out", out,
    )  # fmt: skip
    assert validate_result(json.loads(out.read_text()))["protocol"] == "clutter@noisy-depth+median-level"


def test_plot_command(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    lines = ["iteration,episode,primitive,grasp_success,reward"]
    lines += [f"{i},{i // 5},{'grasp' if i % 3 else 'push'},{int(i % 3 == 1)},{i / 100}" for i in range(300)]
    (run / "log.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "plots"
    result = pushgrasp("plot", run, "--out", out, "--window", "20")
    for name in ("grasp_success.png", "reward.png", "table5.md"):
        assert (out / name).stat().st_size > 0 and str(out / name) in result.stdout
    missing = pushgrasp("plot", "--out", out, check=False)
    assert missing.returncode != 0 and "at least one RUN_DIR" in missing.stderr


def test_evaluate_a_checkpoint_greedily_with_q_map_pictures(trained_run, tmp_path):
    out, pictures = tmp_path / "ckpt.json", tmp_path / "pictures"
    result = pushgrasp(
        "evaluate",
        "--checkpoint",
        trained_run,
        "--protocol",
        "single",
        "--trials",
        "3",
        "--save-pictures",
        pictures,
        "--no-progress",
        "--torch-threads",
        "1",
        "--out",
        out,
    )
    document = json.loads(out.read_text())
    assert document["agent"] == "medqn" and document["checkpoint"] == str(trained_run)
    assert [t["scene"].split("/")[0] for t in document["trials"]] == ["cube", "cylinder", "other"]
    assert "Table 2" in result.stdout
    assert_figures_match_the_trials(document)
    qmaps = sorted((pictures / "trial-000-qmaps").glob("step-*.png"))
    assert len(qmaps) == document["trials"][0]["actions"] >= 1
    assert sorted(p.name for p in pictures.glob("*.gif")) == [
        "trial-000-cube.gif",
        "trial-001-cylinder.gif",
        "trial-002-other.gif",
    ]


def test_the_trainers_log_reads_as_a_training_log(trained_run):
    from pushgrasp.evaluation.plots import read_training_log

    log = read_training_log(trained_run)
    assert log.path.name == "log.csv" and log.label == "run"
    np.testing.assert_array_equal(log.iteration, [0, 1, 2, 3])
    assert set(log.primitive) <= {0, 1} and np.isfinite(log.reward).all()
    assert np.isfinite(log.grasp_success).all() and log.episode is not None


def test_load_policy_from_a_checkpoint_dir_and_a_state_file(trained_run, tmp_path):
    import torch

    from pushgrasp.runs.checkpoint import list_checkpoints
    from pushgrasp.runs.loading import load_policy

    torch.set_num_threads(1)
    (_, newest), *_ = list_checkpoints(trained_run / "checkpoints")
    from_run = load_policy(trained_run)
    from_dir = load_policy(newest)
    assert from_run.heightmap_shape == (56, 56) and from_run.num_rotations == 4
    assert from_run.env_defaults["resolution"] == pytest.approx(0.008)
    assert from_run.env_defaults["depth_filter"] == "none"  # the training run's, carried with the model
    state = torch.load(newest / "agent.pt", weights_only=True)["agent"]
    torch.save(state, tmp_path / "agent.pt")
    from_file = load_policy(tmp_path / "agent.pt")
    rng = np.random.default_rng(0)
    obs = {"color": np.full((56, 56, 3), 90, np.uint8), "depth": np.zeros((56, 56), np.float32)}
    obs["depth"][20:30, 20:30] = 0.05
    actions = {p.act(obs, rng) for p in (from_run, from_dir, from_file)}
    assert len(actions) == 1  # the same weights act the same, greedily
    q = from_file.q_maps(obs)
    assert q.shape == (2, 4, 56, 56)
    from pushgrasp.evaluation.evaluate import EvaluationConfig, evaluate

    with pytest.raises(ValueError, match=r"agent takes \(56, 56\)"):
        evaluate(
            EvaluationConfig(
                protocol="clutter", checkpoint=str(trained_run), resolution=0.004, progress=False
            )
        )
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="is not a pushgrasp checkpoint/agent file"):
        load_policy(tmp_path / "junk.pt")
    with pytest.raises(ValueError, match="no usable checkpoint"):
        load_policy(tmp_path)
