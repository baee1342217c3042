"""The previous work's hand-made state space (paper Section 2.2): 319 discrete states.

Sub-states, each feature cut into three bins by two thresholds (``Thresholds``):

- ball (9): position ``x2`` left / centre / right x size ``x1`` far / middle / near;
- goal (27): position ``x4`` left / centre / right x size ``x3`` small / middle / large x
  orientation ``x5`` negative / front / positive (``x5 = (h_left - h_right) / x3``: positive
  when the left pole looks taller, i.e. the robot sees the goal from its left).

State ids (319 = 243 + 54 + 18 + 4)::

    0 .. 242    both visible    27 * ball_sub + goal_sub
    243 .. 296  ball lost       243 + 27 * ball_side + goal_sub
    297 .. 314  goal lost       297 + 9 * goal_side + ball_sub
    315 .. 318  both lost       315 + 2 * ball_side + goal_side

with ``ball_sub = 3 * position + size``, ``goal_sub = 9 * position + 3 * size + orientation``
(bin 0 = left / far / small / negative), and a lost object's side 0 = left, 1 = right: the side
it was last seen on (``lfe_vision.features.Side``). An object never seen (``Side.UNKNOWN``)
counts as right, the one meaning of UNKNOWN (``lfe_vision.features.Side``). Visibility is
"all of the object's features finite", as in ``Features.from_vector``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from lfe_vision.errors import ConfigError, FeatureError, check_keys
from lfe_vision.features import BALL_SLICE, GOAL_SLICE, N_FEATURES, is_right

N_BALL_SUB = 9
N_GOAL_SUB = 27
N_VISIBLE = N_BALL_SUB * N_GOAL_SUB  # 243
BALL_LOST0 = N_VISIBLE  # 243: 2 sides x 27 goal sub-states
GOAL_LOST0 = BALL_LOST0 + 2 * N_GOAL_SUB  # 297: 2 sides x 9 ball sub-states
BOTH_LOST0 = GOAL_LOST0 + 2 * N_BALL_SUB  # 315: 2 x 2 sides
N_STATES = BOTH_LOST0 + 4  # 319

_POS = ("L", "C", "R")
_BALL_SIZE = ("far", "mid", "near")
_GOAL_SIZE = ("small", "mid", "large")
_ORIENT = ("o-", "o0", "o+")


@dataclass(frozen=True)
class Thresholds:
    """Bin edges of the hand-made discretisation (px, except ``goal_orient``, a ratio).

    Chosen from this scene's feature ranges (README "Feature ranges"; image 512 px wide, ``u``
    centred, right positive):

    - ``ball_pos``: centre is the middle quarter of the image, ``|u| <= 64`` (W / 8); a ball
      held in front of the robot while pushing stays in it.
    - ``ball_size``: thirds of the paper's 0..270 px range: far < 90 <= middle < 180 <= near
      (a ball touching the robot is 270 px; at the easiest placements, ~0.4 m ahead, 130-175 px).
    - ``goal_pos``: image thirds, ``|u| <= 85`` (W / 6) is centre.
    - ``goal_size``: small < 35 <= middle < 60 <= large; over ``visible`` placements the goal
      is 20-200 px with quartiles 38 / 53 / 68 px, and it reaches ~260 px at the goal line, so
      equal thirds of that range would put almost every view in "small".
    - ``goal_orient``: front while ``|x5| <= 0.25``; with one pole out of view ``x5`` is +-1.
    """

    ball_pos: float = 64.0
    ball_size: tuple[float, float] = (90.0, 180.0)
    goal_pos: float = 85.0
    goal_size: tuple[float, float] = (35.0, 60.0)
    goal_orient: float = 0.25

    def __post_init__(self) -> None:
        for name in ("ball_pos", "goal_pos", "goal_orient"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise ConfigError(f"Thresholds.{name} must be a finite number > 0, got {v!r}")
        if self.goal_orient >= 1.0:
            raise ConfigError(
                f"Thresholds.goal_orient must be < 1 (x5 lies in [-1, 1]), got {self.goal_orient}"
            )
        for name in ("ball_size", "goal_size"):
            v = getattr(self, name)
            ok = isinstance(v, (tuple, list)) and len(v) == 2
            ok = ok and all(isinstance(x, (int, float)) and np.isfinite(x) for x in v)
            if not ok or not (0 < v[0] < v[1]):
                raise ConfigError(
                    f"Thresholds.{name} must be two increasing numbers > 0, got {v!r}"
                )
            object.__setattr__(self, name, (float(v[0]), float(v[1])))

    def to_dict(self) -> dict:
        """JSON-friendly dict (tuples as lists)."""
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> Thresholds:
        """Inverse of ``to_dict`` (ConfigError on unknown or bad fields)."""
        if not isinstance(d, dict):
            raise ConfigError(f"thresholds must be a dict, got {type(d).__name__}")
        check_keys(d, cls.__dataclass_fields__, what="Thresholds")
        d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**d)


def _three(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Bin 0 below ``lo``, 1 in [lo, hi), 2 from ``hi`` on."""
    return (x >= lo).astype(np.int64) + (x >= hi)


def _symmetric(x: np.ndarray, t: float) -> np.ndarray:
    """Bin 0 left of ``-t``, 1 in [-t, t], 2 right of ``t``."""
    return np.where(x < -t, 0, np.where(x > t, 2, 1)).astype(np.int64)


def _side_bit(side: np.ndarray) -> np.ndarray:
    """0 for LEFT, 1 for RIGHT or UNKNOWN (``lfe_vision.features.is_right``)."""
    return is_right(side).astype(np.int64)


def ball_substate(vectors: np.ndarray, th: Thresholds) -> np.ndarray:
    """Ball sub-state 0..8 (``3 * position + size``) per row; meaningful where visible."""
    x = np.nan_to_num(vectors)
    return 3 * _symmetric(x[:, 1], th.ball_pos) + _three(x[:, 0], *th.ball_size)


def goal_substate(vectors: np.ndarray, th: Thresholds) -> np.ndarray:
    """Goal sub-state 0..26 (``9 * position + 3 * size + orientation``); meaningful if visible."""
    x = np.nan_to_num(vectors)
    return (
        9 * _symmetric(x[:, 3], th.goal_pos)
        + 3 * _three(x[:, 2], *th.goal_size)
        + _symmetric(x[:, 4], th.goal_orient)
    )


def classify(
    vectors: np.ndarray,
    ball_side: np.ndarray,
    goal_side: np.ndarray,
    thresholds: Thresholds | None = None,
) -> np.ndarray:
    """State ids (n,) in 0..318 for feature vectors (n, 5) and last-seen sides (n,).

    Sides only matter for an object that is not visible (NaN features); see the module
    docstring for the id layout.
    """
    th = thresholds or Thresholds()
    x = np.asarray(vectors, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != N_FEATURES:
        raise FeatureError(f"expected feature vectors of shape (n, {N_FEATURES}), got {x.shape}")
    n = len(x)
    bsd = np.broadcast_to(np.asarray(ball_side), (n,))
    gsd = np.broadcast_to(np.asarray(goal_side), (n,))
    ball_vis = np.isfinite(x[:, BALL_SLICE]).all(axis=1)
    goal_vis = np.isfinite(x[:, GOAL_SLICE]).all(axis=1)
    b = ball_substate(x, th)
    g = goal_substate(x, th)
    bs, gs = _side_bit(bsd), _side_bit(gsd)
    return np.select(
        [ball_vis & goal_vis, goal_vis, ball_vis],
        [
            N_GOAL_SUB * b + g,
            BALL_LOST0 + N_GOAL_SUB * bs + g,
            GOAL_LOST0 + N_BALL_SUB * gs + b,
        ],
        default=BOTH_LOST0 + 2 * bs + gs,
    ).astype(np.int64)


def _ball_name(b: int) -> str:
    return f"ball {_POS[b // 3]}/{_BALL_SIZE[b % 3]}"


def _goal_name(g: int) -> str:
    return f"goal {_POS[g // 9]}/{_GOAL_SIZE[(g // 3) % 3]}/{_ORIENT[g % 3]}"


def name(state: int) -> str:
    """Readable name of state ``state``, e.g. ``"ball C/near, goal C/small/o0"``."""
    s = int(state)
    side = ("left", "right")
    if 0 <= s < N_VISIBLE:
        return f"{_ball_name(s // N_GOAL_SUB)}, {_goal_name(s % N_GOAL_SUB)}"
    if BALL_LOST0 <= s < GOAL_LOST0:
        k = s - BALL_LOST0
        return f"ball lost {side[k // N_GOAL_SUB]}, {_goal_name(k % N_GOAL_SUB)}"
    if GOAL_LOST0 <= s < BOTH_LOST0:
        k = s - GOAL_LOST0
        return f"{_ball_name(k % N_BALL_SUB)}, goal lost {side[k // N_BALL_SUB]}"
    if BOTH_LOST0 <= s < N_STATES:
        k = s - BOTH_LOST0
        return f"ball lost {side[k // 2]}, goal lost {side[k % 2]}"
    raise ConfigError(f"state id must be in 0..{N_STATES - 1}, got {state!r}")
