"""VPG's evaluation formulas on hand-made episode logs."""

import pytest

from pushgrasp.evaluation.metrics import EpisodeStats, action_efficiency, completion, grasp_success, summarize


def test_formulas_on_hand_worked_trials():
    trials = [
        EpisodeStats(objects=10, actions=10, grasp_attempts=10, grasp_successes=10, cleared=True),
        EpisodeStats(objects=10, actions=20, grasp_attempts=16, grasp_successes=8, pushes=4, cleared=True),
        EpisodeStats(objects=10, actions=30, grasp_attempts=30, grasp_successes=6, cleared=False),
        EpisodeStats(objects=5, actions=5, grasp_attempts=0, pushes=5, cleared=False),
    ]
    assert completion(trials) == pytest.approx(50.0)
    assert grasp_success(trials) == pytest.approx(100 * (1.0 + 0.5 + 0.2 + 0.0) / 4)
    assert action_efficiency(trials) == pytest.approx(100 * (1.0 + 0.5 + 1 / 3 + 1.0) / 4)
    assert summarize(trials)["completion"] == pytest.approx(50.0)


def test_empty_inputs_are_zero():
    assert summarize([]) == {"completion": 0.0, "grasp_success": 0.0, "action_efficiency": 0.0}
