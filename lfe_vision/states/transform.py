"""The space the ellipsoids live in: a fixed, documented nonlinear transform of the features.

Mahalanobis distances are invariant to linear rescaling, so only a nonlinear transform changes
which shapes one ellipsoid can express. The conditions under which an action works are mostly
about *relative* geometry, e.g. "the ball sits in front of the robot's face" is
``|ball_pos| < c * ball_size`` (a cone in raw features, a slab after dividing by the size), and
distances act multiplicatively on sizes. So states are fitted in

    z1 = log(ball_size)               (distance to the ball, up to a constant)
    z2 = ball_pos / ball_size         (ball bearing in ball diameters)
    z3 = log(goal_size)               (distance to the goal)
    z4 = goal_pos / (4 * goal_size)   (goal bearing; the mouth is about 4.7 pole heights wide)
    z5 = goal_orient                  (already a ratio)

``SCALE`` gives each dimension's typical resolution; it sets the covariance regularisation
(``Sigma + reg * diag(SCALE^2)``), so that a cluster that is flat in one direction (too few or
collinear vectors) still has an invertible covariance of sensible size.
"""

from __future__ import annotations

import numpy as np

from lfe_vision.errors import FeatureError
from lfe_vision.features import N_FEATURES

#: Names of the transformed dimensions.
Z_NAMES = ("log_ball_size", "ball_pos_rel", "log_goal_size", "goal_pos_rel", "goal_orient")
#: Typical resolution of each transformed dimension (used for regularisation only).
SCALE = np.array([0.05, 0.05, 0.05, 0.05, 0.05])
_MIN_SIZE = 1.0  # px; sizes below this are clamped before the log


def transform(x: np.ndarray) -> np.ndarray:
    """Map feature vectors (..., 5) to the state space (..., 5); NaN stays NaN."""
    x = np.asarray(x, dtype=np.float64)
    if x.shape[-1] != N_FEATURES:
        raise FeatureError(
            f"expected feature vectors with {N_FEATURES} columns, got shape {x.shape}"
        )
    ball = np.maximum(x[..., 0], _MIN_SIZE)
    goal = np.maximum(x[..., 2], _MIN_SIZE)
    z = np.empty_like(x)
    z[..., 0] = np.log(ball)
    z[..., 1] = x[..., 1] / ball
    z[..., 2] = np.log(goal)
    z[..., 3] = x[..., 3] / (4.0 * goal)
    z[..., 4] = x[..., 4]
    return z


def inverse_transform(z: np.ndarray) -> np.ndarray:
    """Map state-space points back to feature vectors (for plots)."""
    z = np.asarray(z, dtype=np.float64)
    x = np.empty_like(z)
    x[..., 0] = np.exp(z[..., 0])
    x[..., 1] = z[..., 1] * x[..., 0]
    x[..., 2] = np.exp(z[..., 2])
    x[..., 3] = z[..., 3] * 4.0 * x[..., 2]
    x[..., 4] = z[..., 4]
    return x
