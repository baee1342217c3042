"""The 5-D feature vector of the paper (Section 4) and its visibility flags.

Image coordinates: the frame is 512 px wide and 480 px high; the origin is the image centre,
``u`` grows to the right and ``v`` grows up (the paper's Figure 3). The pixel in column ``c`` and
row ``r`` (numpy index ``frame[r, c]``) has its centre at ``u = c + 0.5 - W/2``,
``v = H/2 - (r + 0.5)``.

The five features (DESIGN.md section 2):

- ``ball_size`` (x1): diameter of the ball in px. When the ball is cut by the image border it is
  the diameter of the circle fitted to the visible outline, so it stays right at the border.
- ``ball_pos`` (x2): ``u`` of the ball centre; may lie outside +-256 for a partly visible ball.
- ``goal_size`` (x3): mean visible height (bottom to top, clipped to the image) of the left and
  right pole. A pole outside the image is replaced by the visible end of the goal at the border.
- ``goal_pos`` (x4): mean ``u`` of the left and right pole (or visible ends).
- ``goal_orient`` (x5): ``(h_left - h_right) / goal_size``, in [-1, 1].

Values of an object that is not visible are NaN. ``ball_side`` / ``goal_side`` say on which side
the object is (when visible) or was last seen (when not): the hand-made baseline's "lost" states
and the controller's fallback need it.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np

IMAGE_WIDTH = 512
IMAGE_HEIGHT = 480

FEATURE_NAMES: tuple[str, ...] = ("ball_size", "ball_pos", "goal_size", "goal_pos", "goal_orient")
N_FEATURES = len(FEATURE_NAMES)
BALL_SLICE = slice(0, 2)
GOAL_SLICE = slice(2, 5)


class Side(enum.IntEnum):
    """Where an object is, or was last seen, horizontally in the image."""

    LEFT = -1
    UNKNOWN = 0
    RIGHT = 1

    @classmethod
    def of(cls, u: float) -> Side:
        """The side of horizontal image position ``u`` (0 counts as right, never UNKNOWN)."""
        return cls.LEFT if u < 0 else cls.RIGHT


@dataclass(frozen=True)
class Features:
    """One observation: the paper's 5-D vector plus visibility and last-seen side."""

    ball_size: float = float("nan")
    ball_pos: float = float("nan")
    goal_size: float = float("nan")
    goal_pos: float = float("nan")
    goal_orient: float = float("nan")
    ball_visible: bool = False
    goal_visible: bool = False
    ball_side: Side = Side.UNKNOWN
    goal_side: Side = Side.UNKNOWN

    @property
    def both_visible(self) -> bool:
        """True when ball and goal are both in view (the vectors the state builder uses)."""
        return self.ball_visible and self.goal_visible

    def vector(self) -> np.ndarray:
        """The (5,) float64 vector (x1..x5); NaN where the object is not visible."""
        return np.array([getattr(self, n) for n in FEATURE_NAMES], dtype=np.float64)

    @classmethod
    def from_vector(
        cls,
        x: np.ndarray,
        *,
        ball_side: Side = Side.UNKNOWN,
        goal_side: Side = Side.UNKNOWN,
    ) -> Features:
        """Build a record from a (5,) vector; visibility is "not NaN" per object."""
        x = np.asarray(x, dtype=np.float64).reshape(N_FEATURES)
        ball_visible = bool(np.isfinite(x[BALL_SLICE]).all())
        goal_visible = bool(np.isfinite(x[GOAL_SLICE]).all())
        values = {n: float(v) for n, v in zip(FEATURE_NAMES, x, strict=True)}
        if not ball_visible:
            values.update(ball_size=float("nan"), ball_pos=float("nan"))
        if not goal_visible:
            values.update(goal_size=float("nan"), goal_pos=float("nan"), goal_orient=float("nan"))
        if ball_visible:
            ball_side = Side.of(values["ball_pos"])
        if goal_visible:
            goal_side = Side.of(values["goal_pos"])
        return cls(
            **values,
            ball_visible=ball_visible,
            goal_visible=goal_visible,
            ball_side=Side(ball_side),
            goal_side=Side(goal_side),
        )


def stack(features: Iterable[Features]) -> np.ndarray:
    """Stack records into an (N, 5) float64 array (NaN where not visible)."""
    rows = [f.vector() for f in features]
    if not rows:
        return np.empty((0, N_FEATURES), dtype=np.float64)
    return np.vstack(rows)


class SideTracker:
    """Remembers the side each object was last seen on, frame after frame.

    Feed it the per-frame sides of visible objects (or UNKNOWN when not visible); it returns the
    side to report: the current side when visible, else the last known one.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget what was seen before (a new episode)."""
        self.ball_side = Side.UNKNOWN
        self.goal_side = Side.UNKNOWN

    def update(self, features: Features) -> Features:
        """Return ``features`` with ``ball_side``/``goal_side`` filled from memory where hidden."""
        if features.ball_visible:
            self.ball_side = Side.of(features.ball_pos)
        if features.goal_visible:
            self.goal_side = Side.of(features.goal_pos)
        if features.ball_side == self.ball_side and features.goal_side == self.goal_side:
            return features
        return replace(features, ball_side=self.ball_side, goal_side=self.goal_side)
