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

States over memory (``lfe_vision.memory``) live in 8 more dimensions after these 5
(``transform_with_memory``), per object the last-seen values in the same transform and the
robot's own commands since:

    z6, z7   = log(ball_last_size), ball_last_pos / ball_last_size
    z8, z9   = ball_turn, ball_drive           (command-periods since the ball was in view)
    z10, z11 = log(goal_last_size), goal_last_pos / (4 * goal_last_size)
    z12, z13 = goal_turn, goal_drive
"""

from __future__ import annotations

import numpy as np

from lfe_vision.errors import FeatureError
from lfe_vision.features import N_FEATURES
from lfe_vision.memory import COUNTER_COLUMNS, LAST_COLUMNS, N_MEMORY

#: Names of the transformed dimensions.
Z_NAMES = ("log_ball_size", "ball_pos_rel", "log_goal_size", "goal_pos_rel", "goal_orient")
#: Typical resolution of each transformed dimension (used for regularisation only).
SCALE = np.array([0.05, 0.05, 0.05, 0.05, 0.05])
_MIN_SIZE = 1.0  # px; sizes below this are clamped before the log
#: Names of the memory dimensions (columns 5..12 of ``transform_with_memory``).
MEMORY_Z_NAMES = (
    "ball_last_log_size",
    "ball_last_pos_rel",
    "ball_turn",
    "ball_drive",
    "goal_last_log_size",
    "goal_last_pos_rel",
    "goal_turn",
    "goal_drive",
)
#: Columns of each object's memory (ball, goal) in ``transform_with_memory``'s output.
MEMORY_Z_COLUMNS = ((5, 6, 7, 8), (9, 10, 11, 12))
#: The memory dimensions a state over memory lives in, per object: the commands since the
#: object was in view (turn, drive).
BALL_MEMORY_DIMS, GOAL_MEMORY_DIMS = (7, 8), (11, 12)
N_Z = N_FEATURES + len(MEMORY_Z_NAMES)
#: Resolution of every dimension of ``transform_with_memory`` (command counters: 1 period).
Z_SCALE = np.concatenate([SCALE, [0.05, 0.05, 1.0, 1.0, 0.05, 0.05, 1.0, 1.0]])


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


def transform_with_memory(x: np.ndarray, memory: np.ndarray | None) -> np.ndarray:
    """Features (n, 5) and memory columns (n, 11) to the 13 state dimensions (module docstring).

    ``memory`` None: the memory dimensions are NaN (no state over memory can hold the row).
    """
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    out = np.full((len(x), N_Z), np.nan)
    out[:, :N_FEATURES] = transform(x)
    if memory is None:
        return out
    m = np.asarray(memory, dtype=np.float64).reshape(-1, N_MEMORY)
    last = np.full((len(m), N_FEATURES), np.nan)
    last[:, 0:2] = m[:, list(LAST_COLUMNS[0])]
    last[:, 2:5] = m[:, list(LAST_COLUMNS[1])]
    z_last = transform(last)
    for dims, (a, b), counters in (
        (MEMORY_Z_COLUMNS[0], (0, 1), COUNTER_COLUMNS[0]),
        (MEMORY_Z_COLUMNS[1], (2, 3), COUNTER_COLUMNS[1]),
    ):
        out[:, dims[0]] = z_last[:, a]
        out[:, dims[1]] = z_last[:, b]
        out[:, dims[2]] = m[:, counters[1]]
        out[:, dims[3]] = m[:, counters[2]]
    return out
