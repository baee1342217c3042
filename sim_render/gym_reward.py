"""Rewards of the Gymnasium environments: sparse (the default) or shaped.

``"sparse"``: 1 on the step the ball enters the goal (``Outcome.SCORED``), else 0.

``"shaped"``: the sparse reward plus the change of a potential of the true world state,

    r = r_sparse + SHAPING_SCALE * (Phi(s') - Phi(s)),
    Phi(s) = -(|ball - g| + 0.5 |robot - ball|) / field_length,

distances on the floor (x, y) in metres, ``g`` on the goal's axis one ball diameter behind the
goal line (where a scored ball has gone, so pushing it in pays up to the last step). It pays
for bringing the ball towards the goal and the robot towards the ball. Over an episode the
terms telescope to ``SHAPING_SCALE * (Phi(end) - Phi(start))``, below 0.2 on the default
field, so a goal (1) always outweighs them.
"""

from __future__ import annotations

import numpy as np

from lfe_vision.errors import ConfigError
from sim_render.config import SceneConfig
from sim_render.sim import Outcome

REWARD_MODES = ("sparse", "shaped")
SHAPING_SCALE = 0.1


def check_reward_mode(mode: object) -> str:
    """``mode`` if it is one of ``REWARD_MODES``, else ConfigError naming it."""
    if mode not in REWARD_MODES:
        raise ConfigError(f"unknown reward {mode!r}; expected one of {REWARD_MODES}")
    return str(mode)


def potential(config: SceneConfig, robot: np.ndarray, ball: np.ndarray) -> np.ndarray:
    """Phi (N,) for robot poses (N, 3) and ball centres (N, 3) (see the module docstring)."""
    robot = np.atleast_2d(robot)
    ball = np.atleast_2d(ball)
    to_goal = np.hypot(config.goal_line_x + 2 * config.ball_radius - ball[:, 0], ball[:, 1])
    to_ball = np.hypot(ball[:, 0] - robot[:, 0], ball[:, 1] - robot[:, 1])
    return -(to_goal + 0.5 * to_ball) / config.field_length


def sparse_reward(outcome: np.ndarray) -> np.ndarray:
    """1.0 where the outcome is SCORED, else 0.0 (float64, shape of ``outcome``)."""
    return (np.asarray(outcome) == int(Outcome.SCORED)).astype(np.float64)


def shaping(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """The shaping term ``SHAPING_SCALE * (Phi(s') - Phi(s))``."""
    return SHAPING_SCALE * (np.asarray(after) - np.asarray(before))
