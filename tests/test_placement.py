import numpy as np
import pytest

from lfe_vision.errors import ConfigError
from sim_render import PlacementSampler


def test_same_seed_same_placements(config):
    a = PlacementSampler(config, "visible").sample(20, seed=3)
    b = PlacementSampler(config, "visible").sample(20, seed=3)
    c = PlacementSampler(config, "visible").sample(20, seed=4)
    assert a == b and a != c


@pytest.mark.parametrize("kind", ["visible", "anywhere"])
def test_placements_lie_on_the_field(config, kind):
    for p in PlacementSampler(config, kind).sample(100, seed=1):
        assert abs(p.ball_x) < config.field_length / 2 and abs(p.ball_y) < config.field_width / 2
        assert abs(p.robot_x) < config.field_length / 2 and abs(p.robot_y) < config.field_width / 2
        assert np.hypot(p.robot_x - p.ball_x, p.robot_y - p.ball_y) > 0.25  # not inside the ball


def test_visible_placements_show_ball_and_goal(config, sim, renderer):
    from sim_render.render import SEG_BALL, SEG_CROSSBAR, SEG_POLE_LEFT, SEG_POLE_RIGHT

    for p in PlacementSampler(config, "visible").sample(20, seed=9):
        sim.reset(p)
        seg = renderer.segmentation(sim.data)
        assert (seg == SEG_BALL).sum() > 30
        assert np.isin(seg, [SEG_POLE_LEFT, SEG_POLE_RIGHT, SEG_CROSSBAR]).sum() > 20


def test_difficulty_moves_ball_away_and_off_axis(config):
    def stats(d):
        ps = PlacementSampler(config, "visible", difficulty=d).sample(200, seed=2)
        dist = [np.hypot(config.goal_line_x - p.ball_x, p.ball_y) for p in ps]
        robot_ball = [np.hypot(p.robot_x - p.ball_x, p.robot_y - p.ball_y) for p in ps]
        return np.mean(dist), np.mean(np.abs([p.ball_y for p in ps])), np.mean(robot_ball)

    easy, hard = stats(0.0), stats((0.8, 1.0))
    assert easy[0] < 0.5 and hard[0] > 1.0
    assert easy[1] < 0.1 and hard[1] > 0.3
    assert easy[2] < hard[2]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"kind": "everywhere"}, "unknown placement kind"),
        ({"difficulty": 1.5}, "difficulty must lie"),
    ],
)
def test_bad_sampler_arguments(config, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        PlacementSampler(config, **kwargs)


def test_placement_dict_round_trip(config):
    from sim_render import Placement

    p = PlacementSampler(config).sample(1, seed=0)[0].with_motor(2)
    assert Placement.from_dict(p.to_dict()) == p
