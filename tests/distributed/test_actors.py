"""The Ape-X actor's body, in this process (no Ray): its episodes, its ε, its chunks and priorities."""

import itertools
import math

import pytest

from cli_helpers import TINY_TRAINING
from pushgrasp.config.presets import make_config
from pushgrasp.distributed.actors import ApexActor, actor_epsilon
from pushgrasp.training.learners import build_agent


def test_epsilon_spreads_from_the_schedule_to_near_greedy():
    assert actor_epsilon(0.4, 0, 1, 7.0) == 0.4  # one actor: the schedule's (the serial run's)
    assert actor_epsilon(0.4, 3, 4, 0.0) == 0.4  # no spread
    assert actor_epsilon(0.4, 0, 4, 7.0) == 0.4
    assert actor_epsilon(0.4, 3, 4, 7.0) == pytest.approx(0.4**8)
    assert actor_epsilon(0.4, 1, 3, 7.0) == pytest.approx(0.4**4.5)


def test_an_actor_plays_its_own_episodes_in_chunks_with_finite_priorities():
    config = make_config("fast", overrides=[*TINY_TRAINING, "distributed.actors=2"], iterations=20, seed=3)
    weights = build_agent(config, "cpu").online.state_dict()
    actor = ApexActor(config, 1, 2)
    forwards = []  # the network runs once per step: the priority's s′ maps are the next decision's
    real_forward = actor.agent.online.forward
    actor.agent.online.forward = lambda *a, **k: forwards.append(1) or real_forward(*a, **k)
    with pytest.raises(RuntimeError, match="no weights"):
        actor.run(1, 0, 1)
    first = actor.run(4, 0, 1, weights, 0)
    second = actor.run(4, 4, 1)
    steps = [*first.steps, *second.steps]
    episodes = len({s.episode for s in steps})
    # one forward per step, plus one per episode start and one more per weight load mid-episode at most
    assert len(forwards) <= len(steps) + episodes
    terminated = sum(s.terminated for s in steps)
    assert len(forwards) >= len(steps) - terminated
    assert first.actor == 1 and second.weights_version == 0
    assert {s.episode % 2 for s in steps} == {1}  # actor 1 of 2: episodes 1, 3, 5, …
    for step in steps:
        assert step.priority is None or (math.isfinite(step.priority) and step.priority >= 0)
        assert set(step.info) >= {"grasp_success", "objects_left", "scene_changed"}
    for before, after in itertools.pairwise(steps):  # episodes continue across chunks
        if before.terminated or before.truncated:
            assert after.episode > before.episode and after.episode_step == 0
            assert before.episode_value_error is not None and before.episode_summary is not None
        else:
            assert (after.episode, after.episode_step) == (before.episode, before.episode_step + 1)
            assert (after.obs["color"] == before.next_obs["color"]).all()
    # a restarted actor told to start at a later episode does not replay earlier scenes
    restarted = ApexActor(config, 1, 2)
    chunk = restarted.run(1, 8, second.next_episode, weights, 1)
    assert chunk.steps[0].episode == second.next_episode and chunk.weights_version == 1
