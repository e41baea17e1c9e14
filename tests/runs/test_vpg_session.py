"""VPG's session layout: read as VPG writes it, figures as VPG's evaluate.py defines them, our trials in it."""

import itertools
import json

import numpy as np
import pytest

from pushgrasp.agents.rollout import EpisodeStats
from pushgrasp.evaluation.evaluate import write_vpg_logs
from pushgrasp.evaluation.metrics import summarize_vpg, vpg_session, vpg_trial
from pushgrasp.runs.vpg_session import (
    VPGSession,
    evaluate_py_cannot_read,
    read_vpg_session,
    session_from_training_log,
    vpg_session_figures,
    write_vpg_session,
)

# Three trials as VPG's main.py logs them (np.savetxt: floats, space-delimited). N = 2 objects.
#   trial 1: push (changed), grasp ok, grasp failed, grasp ok      -> complete: GS 2/3, efficiency 2/4
#   trial 2: grasp failed, push (changed), grasp ok                -> 1 object: not complete
#   trial 3: grasp ok, grasp ok                                    -> complete: GS 1, efficiency 1
ACTIONS = [(0, 3, 10, 20), (1, 0, 11, 21), (1, 5, 40, 41), (1, 8, 12, 13),
           (1, 2, 5, 6), (0, 15, 7, 7), (1, 1, 8, 9),
           (1, 4, 30, 31), (1, 6, 32, 33)]  # fmt: skip
REWARDS = [0.5, 1.0, 0.0, 1.0, 0.0, 0.5, 1.0, 1.0, 1.0]
CLEARANCE = [4, 7, 9]


def _vpg_written(directory):
    transitions = directory / "transitions"
    transitions.mkdir(parents=True)
    for name, rows in (
        ("executed-action.log.txt", ACTIONS),
        ("reward-value.log.txt", [(r,) for r in REWARDS]),
        ("clearance.log.txt", [(c,) for c in CLEARANCE]),
    ):
        (transitions / name).write_text("".join(" ".join(f"{v:.18e}" for v in row) + "\n" for row in rows))
    return directory


def test_figures_of_a_hand_made_vpg_log_are_evaluate_pys(tmp_path):
    session = read_vpg_session(_vpg_written(tmp_path / "session"))
    assert session.actions.tolist() == [list(a) for a in ACTIONS] and session.clearance.tolist() == CLEARANCE
    figures = vpg_session_figures(session, num_obj_complete=2)
    assert figures["trials"] == 3 and figures["complete"] == 2
    assert figures["completion"] == pytest.approx(100 * 2 / 3)
    assert figures["grasp_success"] == pytest.approx(100 * (2 / 3 + 1) / 2)  # a push's 0.5 is not a grasp
    assert figures["action_efficiency"] == pytest.approx(100 * (2 / 4 + 2 / 2) / 2)
    assert figures["grasp_to_push_ratio"] == pytest.approx(100 * (3 / 4 + 1) / 2)
    none = vpg_session_figures(session, num_obj_complete=3)
    assert none["completion"] == 0 and none["grasp_success"] is None and none["action_efficiency"] is None


def test_vpgs_own_session_with_one_reward_fewer_reads_as_its_evaluate_py_reads_it(tmp_path):
    # VPG logs an action's reward at the next iteration: a session it stopped has one reward fewer
    root = _vpg_written(tmp_path / "session")
    rewards = root / "transitions" / "reward-value.log.txt"
    rewards.write_text("".join(rewards.read_text().splitlines(keepends=True)[:-1]))
    session = read_vpg_session(root)
    assert len(session.actions) == len(session.rewards) == 8 and session.clearance.tolist() == [4, 7, 8]


def test_a_malformed_log_line_is_named(tmp_path):
    root = _vpg_written(tmp_path / "session")
    (root / "transitions" / "clearance.log.txt").write_text("4\nseven\n")
    with pytest.raises(ValueError, match=r"clearance\.log\.txt' line 2: expected numbers, got 'seven'"):
        read_vpg_session(root)
    (root / "transitions" / "executed-action.log.txt").write_text("0 1 2\n")
    with pytest.raises(ValueError, match=r"line 1: expected 4 values"):
        read_vpg_session(root)


def test_write_then_read_gives_the_session_back_with_plot_pys_mode_file(tmp_path):
    session = VPGSession(np.array(ACTIONS), np.array(REWARDS), np.array(CLEARANCE))
    root = write_vpg_session(tmp_path / "ours", session, {"agent": "vpg"})
    again = read_vpg_session(root)
    assert np.array_equal(again.actions, session.actions) and np.array_equal(again.rewards, session.rewards)
    assert np.array_equal(again.clearance, session.clearance)
    # VPG's plot.py takes the learning mode from the name of the first file in models/
    assert [p.name for p in (root / "models").iterdir()] == ["pushgrasp.reinforcement.json"]


@pytest.mark.parametrize(
    "actions, rewards, clearance, message",
    [
        (ACTIONS, REWARDS[:-1], CLEARANCE, "9 actions but 8 reward values"),
        ([(2, 0, 0, 0)], [0.0], [1], "primitives must be 0"),
        (ACTIONS, REWARDS, [4, 3], "non-decreasing"),
        (ACTIONS, REWARDS, [4, 10], r"in \[0, 9\]"),
    ],
)
def test_a_bad_session_is_refused_naming_what_is_wrong(actions, rewards, clearance, message):
    with pytest.raises(ValueError, match=message):
        VPGSession(np.array(actions), np.array(rewards), np.array(clearance))


def test_a_missing_log_is_named(tmp_path):
    (tmp_path / "transitions").mkdir()
    with pytest.raises(FileNotFoundError, match=r"executed-action\.log\.txt"):
        read_vpg_session(tmp_path)
    with pytest.raises(ValueError, match="num_obj_complete"):
        vpg_session_figures(VPGSession(np.array(ACTIONS), np.array(REWARDS), np.array(CLEARANCE)), 0)


def test_a_training_log_becomes_one_trial_per_episode(tmp_path):
    header = "iteration,primitive,rotation,row,col,grasp_success,push_changed_scene,terminated,truncated\n"
    rows = [
        "0,push,3,10,20,0,1,0,0",
        "1,grasp,0,11,21,1,1,1,0",
        "2,grasp,5,40,41,0,0,0,1",
        "3,push,1,2,3,0,0,0,0",
    ]
    path = tmp_path / "log.csv"
    path.write_text(header + "\n".join(rows) + "\n")
    session = session_from_training_log(path)
    assert session.actions.tolist() == [[0, 3, 10, 20], [1, 0, 11, 21], [1, 5, 40, 41], [0, 1, 2, 3]]
    assert session.rewards.tolist() == [0.5, 1.0, 0.0, 0.0]
    assert session.clearance.tolist() == [2, 3]  # the unfinished last episode is no trial yet


def test_interleaved_episodes_of_ape_x_actors_come_out_whole(tmp_path):
    header = (
        "iteration,episode,primitive,rotation,row,col,grasp_success,push_changed_scene,terminated,truncated\n"
    )
    rows = [
        "0,0,grasp,0,1,1,1,1,0,0",
        "1,1,grasp,0,2,2,0,0,0,0",  # actor 2's episode 1 starts before episode 0 ends
        "2,0,grasp,0,3,3,1,1,1,0",
        "3,1,push,0,4,4,0,1,0,0",  # episode 1's end was never logged (a lost chunk)
        "4,2,grasp,0,5,5,1,1,1,0",
    ]
    path = tmp_path / "log.csv"
    path.write_text(header + "\n".join(rows) + "\n")
    session = session_from_training_log(path)
    assert session.actions[:, 1:3].tolist() == [[0, 1], [0, 3], [0, 2], [0, 4], [0, 5]]
    assert session.clearance.tolist() == [2, 4, 5]


def _trial(outcomes, objects, scene="t"):
    executed = [(int(c in "GFf"), k % 16, k, k) for k, c in enumerate(outcomes)]
    return EpisodeStats(
        scene=scene,
        objects=objects,
        actions=len(outcomes),
        grasp_attempts=sum(c in "GFf" for c in outcomes),
        grasp_successes=outcomes.count("G"),
        pushes=sum(c in "Pp" for c in outcomes),
        cleared=outcomes.count("G") >= objects,
        outcomes=outcomes,
        executed=executed,
    )


def test_our_trials_logged_as_vpg_would_give_summarize_vpgs_figures():
    trials = [
        _trial("PGFG", 2),
        _trial("f" * 12 + "GG", 2),  # VPG's no-change rule ends it after 12 actions: not complete
        _trial("GpG", 2),
        _trial("FfG", 2),
    ]
    session = vpg_session(trials)
    assert session.clearance.tolist() == np.cumsum([vpg_trial(t).actions for t in trials]).tolist()
    assert session.clearance.tolist() == [4, 16, 19, 22]
    assert session.actions[:4].tolist() == [list(a) for a in trials[0].executed]
    figures, ours = vpg_session_figures(session, 2), summarize_vpg(trials)
    assert figures["completion"] == pytest.approx(ours["vpg_completion"]) == pytest.approx(50.0)
    assert figures["grasp_success"] == pytest.approx(ours["vpg_grasp_success"])
    assert figures["action_efficiency"] == pytest.approx(ours["vpg_action_efficiency"])


def test_trials_of_different_object_counts_go_one_session_per_group(tmp_path):
    trials = [
        _trial("GG", 2, scene="case-a"),
        _trial("GFG", 2, scene="case-a"),
        _trial("GpGG", 3, scene="case-b"),
    ]
    result = {"protocol": "cases", "agent": "heuristic", "checkpoint": None, "seed": 0}
    write_vpg_logs(tmp_path / "vpg", trials, result)
    assert sorted(p.name for p in (tmp_path / "vpg").iterdir()) == ["case-a", "case-b"]
    a, b = read_vpg_session(tmp_path / "vpg" / "case-a"), read_vpg_session(tmp_path / "vpg" / "case-b")
    assert a.clearance.tolist() == [2, 5] and b.clearance.tolist() == [4]
    assert vpg_session_figures(a, 2)["grasp_success"] == pytest.approx(100 * (1 + 2 / 3) / 2)
    assert vpg_session_figures(b, 3)["action_efficiency"] == pytest.approx(75.0)
    note = json.loads((tmp_path / "vpg" / "case-b" / "models" / "pushgrasp.reinforcement.json").read_text())
    assert note["objects_per_trial"] == [3] and note["vpg_evaluate"].endswith("--num_obj_complete 3")


def test_trials_without_their_actions_cannot_be_logged():
    trial = _trial("GG", 2)
    trial.executed = []
    with pytest.raises(ValueError, match="need each of its 2 actions"):
        vpg_session([trial])


def _evaluate_py(session_dir, num_obj_complete):
    """The steps of VPG's evaluate.py (andyzeng/visual-pushing-grasping), in our words: each log read with
    np.loadtxt as it reads them, cut to the actions taken, then its per-trial arithmetic."""
    transitions = session_dir / "transitions"
    actions = np.loadtxt(transitions / "executed-action.log.txt", delimiter=" ")
    n = actions.shape[0]
    actions = actions[0:n, :]
    rewards = np.loadtxt(transitions / "reward-value.log.txt", delimiter=" ")[0:n]
    clearance = np.loadtxt(transitions / "clearance.log.txt", delimiter=" ")
    trials = len(clearance)  # a 0-d array (a one-line log) raises TypeError here, in VPG's script too
    ends = np.concatenate((np.asarray([0]), clearance), axis=0).astype(int)
    rate, done, length = [], [], []
    for a, b in itertools.pairwise(ends):
        grasps = np.argwhere(actions[a:b, 0] == 1)
        successes = np.sum(rewards[a:b][grasps] >= 0.5)
        rate.append(float(successes) / float(len(grasps)))
        done.append(successes >= num_obj_complete)
        length.append(b - a)
    done = np.asarray(done)
    return {
        "completion": float(np.sum(done)) / float(trials) * 100,
        "grasp_success": float(np.mean(np.asarray(rate)[done]) * 100),
        "action_efficiency": float(
            100 * np.mean(np.divide(float(num_obj_complete), np.asarray(length)[done]))
        ),
    }


def test_vpgs_evaluate_py_reads_our_case_sessions_of_two_trials_and_gives_our_vpg_figures(tmp_path):
    a = [_trial("GG", 2, scene="case-a"), _trial("GFpG", 2, scene="case-a")]
    b = [
        _trial("GpGG", 3, scene="case-b"),
        _trial("FGGFG", 3, scene="case-b"),
        _trial("GGG", 3, scene="case-b"),
    ]
    result = {"protocol": "cases", "agent": "heuristic", "checkpoint": None, "seed": 0}
    write_vpg_logs(tmp_path / "vpg", a + b, result)
    for name, trials, objects in (("case-a", a, 2), ("case-b", b, 3)):
        figures, ours = _evaluate_py(tmp_path / "vpg" / name, objects), summarize_vpg(trials)
        for key in ("completion", "grasp_success", "action_efficiency"):
            assert figures[key] == pytest.approx(ours[f"vpg_{key}"]), (name, key)
        note = json.loads((tmp_path / "vpg" / name / "models" / "pushgrasp.reinforcement.json").read_text())
        assert note["vpg_evaluate_cannot_read"] is None


def test_a_one_trial_session_is_one_vpgs_loading_rule_cannot_take_and_the_note_says_why(tmp_path):
    trials = [_trial("GFpG", 2, scene="case-a"), _trial("GpGG", 3, scene="case-b")]
    result = {"protocol": "cases", "agent": "heuristic", "checkpoint": None, "seed": 0}
    write_vpg_logs(tmp_path / "vpg", trials, result)
    session_dir = tmp_path / "vpg" / "case-a"
    clearance = np.loadtxt(session_dir / "transitions" / "clearance.log.txt", delimiter=" ")
    assert clearance.shape == ()  # VPG's np.savetxt of one trial gives the same one-line file
    with pytest.raises(TypeError):
        _evaluate_py(session_dir, 2)
    note = json.loads((session_dir / "models" / "pushgrasp.reinforcement.json").read_text())
    assert note["vpg_evaluate_cannot_read"].startswith("1 trial(s)")
    ours = vpg_session_figures(read_vpg_session(session_dir), 2)  # our reader takes it
    assert ours["completion"] == pytest.approx(summarize_vpg(trials[:1])["vpg_completion"])
    assert evaluate_py_cannot_read(VPGSession([(1, 0, 0, 0)], [1.0], [1])) is not None
