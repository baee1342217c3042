"""Batched trials must reproduce SoccerSim.step exactly."""

from dataclasses import replace

import numpy as np
import pytest

from lfe_vision.actions import Action
from lfe_vision.errors import ActionError
from sim_render import Outcome, Placement, PlacementSampler, SoccerSim
from sim_render.batch import BatchSim, run_repeated_trials


@pytest.fixture(scope="module")
def noisy(config):
    return replace(config, wheel_speed_noise=0.1, command_drop_prob=0.05, max_steps=150)


def single_trial(cfg, placement, action, seed, stop_after=None):
    sim = SoccerSim(cfg)
    first = sim.reset(placement, seed=seed)
    rows, feats = [np.r_[sim.robot, sim.ball]], [first.vector()]
    while True:
        res = sim.step(action)
        rows.append(np.r_[sim.robot, sim.ball])
        feats.append(res.features.vector())
        if res.outcome.done or (stop_after and len(rows) > stop_after):
            return np.array(rows), np.array(feats), res.outcome


def test_repeated_trials_equal_single_steps(noisy):
    places = PlacementSampler(noisy, "visible").sample(18, seed=21)
    actions = np.arange(18) % 9
    seeds = [100 + i for i in range(18)]
    batch = run_repeated_trials(places, actions, config=noisy, seeds=seeds, chunk=7)
    assert (batch.outcome != int(Outcome.RUNNING)).all()
    for i in range(0, 18, 2):
        rows, feats, outcome = single_trial(noisy, places[i], int(actions[i]), seeds[i])
        trial = batch.trial(i)
        assert int(outcome) == batch.outcome[i]
        np.testing.assert_array_equal(rows, np.c_[trial["robot"], trial["ball"]])
        np.testing.assert_array_equal(feats, trial["vectors"])


def test_sensor_delay_in_trials(noisy):
    delayed = replace(noisy, sensor_delay=2)
    place = PlacementSampler(delayed, "visible").sample(1, seed=2)[0]
    batch = run_repeated_trials([place], [int(Action.SF)], config=delayed, seeds=[4], max_steps=40)
    _, feats, _ = single_trial(delayed, place, int(Action.SF), 4, stop_after=40)
    np.testing.assert_array_equal(feats[: batch.length[0] + 1], batch.trial(0)["vectors"])


def test_batchsim_equals_single_steps(noisy):
    places = PlacementSampler(noisy, "visible").sample(6, seed=8)
    rng = np.random.default_rng(0)
    plan = rng.integers(0, 9, size=(60, 6))
    with BatchSim(noisy) as sim:
        sim.reset(places, seeds=range(6))
        for t in range(60):
            sim.step(plan[t])
        robot, ball, outcome = sim.robot, sim.ball, sim.outcome
    for i in range(6):
        single = SoccerSim(noisy)
        single.reset(places[i], seed=i)
        for t in range(60):
            res = single.step(int(plan[t, i]))
            if res.outcome.done:
                break
        assert int(res.outcome) == outcome[i]
        np.testing.assert_array_equal(single.robot, robot[i])
        np.testing.assert_array_equal(single.ball, ball[i])


def test_stop_action_stalls(config):
    place = Placement(0.0, 0.0, 0.0, 0.8, 0.3)
    batch = run_repeated_trials(
        [place, place], [int(Action.SS), int(Action.FF)], config=config, stall_steps=10
    )
    assert batch.outcome[0] == int(Outcome.STALLED) and batch.length[0] == 10
    assert batch.outcome[1] != int(Outcome.STALLED)
    assert batch.steps_total == batch.length.sum()


def test_bad_actions_are_rejected(config):
    place = Placement(0.0, 0.0, 0.0, 0.8, 0.3)
    with pytest.raises(ActionError, match="unknown action 9"):
        run_repeated_trials([place], [9], config=config)
    with BatchSim(config) as sim:
        sim.reset([place])
        with pytest.raises(ActionError, match="unknown action -1"):
            sim.step(np.array([-1]))
