"""The task is solvable: the scripted yardstick scores from >= 95 % of visible placements."""

from dataclasses import replace

from lfe_tools.rollouts.oracle import run_yardstick
from sim_render import PlacementSampler


def test_yardstick_scores_from_visible_placements(config):
    places = PlacementSampler(config, "visible").sample(200, seed=2024)
    result = run_yardstick(places, config=config)
    assert result["n"] == 200
    assert result["success_rate"] >= 0.95, result["outcomes"]
    assert (result["steps"] <= config.max_steps).all()


def test_yardstick_copes_with_execution_noise(config):
    noisy = replace(config, wheel_speed_noise=0.1, command_drop_prob=0.05, motor_lag=0.2)
    places = PlacementSampler(noisy, "visible").sample(100, seed=7)
    assert run_yardstick(places, config=noisy)["success_rate"] >= 0.9
