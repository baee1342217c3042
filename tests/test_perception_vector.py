import numpy as np
import pytest

from lfe_vision.features import Side
from lfe_vision.perception.ball import BallFit, BallMeasurement
from lfe_vision.perception.goal import GoalEnd, GoalMeasurement
from lfe_vision.perception.vector import features_from, goal_vector


def ball(u=-30.0, size=80.0):
    fit = BallFit(u, 5.0, size / 2, size / 2, 0.0, 50, 0.2, "circle")
    return BallMeasurement(True, fit, np.zeros((50, 2)), np.ones(50, bool), 5000.0, (0, 0, 1, 1))


def goal(hl, ul, hr, ur):
    return GoalMeasurement(True, (GoalEnd(ul, hl, "pole"), GoalEnd(ur, hr, "pole")))


def test_paper_definitions():
    # x3 = mean height, x4 = mean position, x5 = (h_left - h_right) / x3 (hand-computed).
    size, pos, orient = goal_vector(goal(60.0, -100.0, 40.0, 120.0))
    assert (size, pos, orient) == pytest.approx((50.0, 10.0, 0.4))


def test_orientation_is_clipped():
    assert goal_vector(goal(100.0, -256.0, 0.0, 10.0))[2] == 1.0


def test_record_with_visibility_and_sides():
    f = features_from(ball(), goal(60.0, -100.0, 40.0, 120.0))
    assert f.ball_visible and f.goal_visible
    assert (f.ball_size, f.ball_pos) == (80.0, -30.0)
    assert f.ball_side == Side.LEFT and f.goal_side == Side.RIGHT


def test_invisible_objects_are_nan():
    f = features_from(BallMeasurement.none(), GoalMeasurement.none())
    assert not f.ball_visible and not f.goal_visible and np.isnan(f.vector()).all()
    assert f.ball_side == Side.UNKNOWN
