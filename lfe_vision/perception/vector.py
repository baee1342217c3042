"""Vector calculation: the ball and goal measurements into the paper's 5-D ``Features`` record.

    x1 = ball_size   = a + b of the fitted silhouette (the diameter for a circle fit)
    x2 = ball_pos    = u of its centre
    x3 = goal_size   = (h_left + h_right) / 2
    x4 = goal_pos    = (u_left + u_right) / 2
    x5 = goal_orient = (h_left - h_right) / goal_size, clipped to [-1, 1]

where left/right are the goal's two ends in image order (a visible pole, or the crossbar's
extent at the image border standing in for a pole outside the image). Values of an object that
is not visible are NaN; its side is UNKNOWN here and filled from memory by ``SideTracker``.
"""

from __future__ import annotations

import numpy as np

from lfe_vision.features import Features, Side
from lfe_vision.perception.ball import BallMeasurement
from lfe_vision.perception.goal import GoalMeasurement

NAN = float("nan")


def goal_vector(goal: GoalMeasurement) -> tuple[float, float, float]:
    """(goal_size, goal_pos, goal_orient) of a goal measurement; NaNs when not visible."""
    if not goal.visible or goal.ends is None:
        return NAN, NAN, NAN
    left, right = goal.ends
    size = 0.5 * (left.height + right.height)
    if not size > 0:
        return NAN, NAN, NAN
    pos = 0.5 * (left.u + right.u)
    orient = float(np.clip((left.height - right.height) / size, -1.0, 1.0))
    return float(size), float(pos), orient


def ball_vector(ball: BallMeasurement) -> tuple[float, float]:
    """(ball_size, ball_pos) of a ball measurement; NaNs when not visible."""
    if not ball.visible or ball.fit is None:
        return NAN, NAN
    return float(ball.fit.size), float(ball.fit.u)


def features_from(ball: BallMeasurement, goal: GoalMeasurement) -> Features:
    """The ``Features`` record of one frame (sides from this frame only)."""
    size, pos = ball_vector(ball)
    g = goal_vector(goal)
    ball_visible = bool(np.isfinite(size) and np.isfinite(pos))
    goal_visible = bool(np.all(np.isfinite(g)))
    if not ball_visible:
        size = pos = NAN
    if not goal_visible:
        g = (NAN, NAN, NAN)
    return Features(
        ball_size=size,
        ball_pos=pos,
        goal_size=g[0],
        goal_pos=g[1],
        goal_orient=g[2],
        ball_visible=ball_visible,
        goal_visible=goal_visible,
        ball_side=Side.of(pos) if ball_visible else Side.UNKNOWN,
        goal_side=Side.of(g[1]) if goal_visible else Side.UNKNOWN,
    )


__all__ = ["ball_vector", "features_from", "goal_vector"]
