"""The 5-D feature vector of the paper (Section 4) and its visibility flags.

Image coordinates: the frame is 512 px wide and 480 px high; the origin is the image centre,
``u`` grows to the right and ``v`` grows up (the paper's Figure 3). The pixel in column ``c`` and
row ``r`` (numpy index ``frame[r, c]``) has its centre at ``u = c + 0.5 - W/2``,
``v = H/2 - (r + 0.5)``.

The five features (the paper's vector; docs/perception.md shows how each is measured):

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

Observation encoding (``encode``): the learners' observation vector, the feature record as 9
finite numbers. The Gymnasium environments (``sim_render.gym_obs``) observe it, and a saved
network policy (``lfe_vision.baselines.peers``) encodes what ``Perception`` measures on a frame
the same way, so a network trained on the environment runs on a robot unchanged. It is part of
this vocabulary module because the simulator core may import only ``features``, ``actions``
and ``errors`` from ``lfe_vision``, and ``lfe_vision`` never imports ``sim_render``.

====  ==============  ===================  =============  ==========================================
 col  name            bounds               fill (hidden)  meaning
====  ==============  ===================  =============  ==========================================
 0    ball_size       [0, 1024] px         0              x1, ball diameter
 1    ball_pos        [-1024, 1024] px     0              x2, u of the ball centre (may pass +-256)
 2    goal_size       [0, 480] px          0              x3, mean visible pole height
 3    goal_pos        [-256, 256] px       0              x4, mean pole u
 4    goal_orient     [-1, 1]              0              x5, (h_left - h_right) / goal_size
 5    ball_visible    {0, 1}                              1 when the ball is in view
 6    goal_visible    {0, 1}                              1 when the goal is in view
 7    ball_side       {-1, 0, 1}                          side the ball is / was last seen on
 8    goal_side       {-1, 0, 1}                          side the goal is / was last seen on
====  ==============  ===================  =============  ==========================================

Sides are ``Side`` values: -1 left, 1 right, 0 never seen this episode.
Values outside the bounds are clipped to them. Pixel observations are the RGB frame resized
with ``cv2.INTER_AREA`` (``resize_frame``).
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

IMAGE_WIDTH = 512
IMAGE_HEIGHT = 480

FEATURE_NAMES: tuple[str, ...] = ("ball_size", "ball_pos", "goal_size", "goal_pos", "goal_orient")
N_FEATURES = len(FEATURE_NAMES)
BALL_SLICE = slice(0, 2)
GOAL_SLICE = slice(2, 5)


class Side(enum.IntEnum):
    """Where an object is, or was last seen, horizontally in the image.

    ``UNKNOWN`` (never seen in this episode) has one meaning everywhere a side is acted on: it
    counts as ``RIGHT``, as ``Side.of(0)`` does. The hand-made baseline's "lost" states put it
    in the right bin and the controller's fallback rules spin right (``FB``) towards it; both
    go through ``is_right``. Only the state map's view keys tell UNKNOWN apart from RIGHT.
    """

    LEFT = -1
    UNKNOWN = 0
    RIGHT = 1

    @classmethod
    def of(cls, u: float) -> Side:
        """The side of horizontal image position ``u`` (0 counts as right, never UNKNOWN)."""
        return cls.LEFT if u < 0 else cls.RIGHT


def is_right(side: np.ndarray | int) -> np.ndarray:
    """Whether each side counts as right: ``RIGHT`` or ``UNKNOWN`` (see ``Side``); bool array."""
    return np.asarray(side) != int(Side.LEFT)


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


def remember_sides(vectors: np.ndarray, ball_side: np.ndarray, goal_side: np.ndarray) -> None:
    """Update last-seen sides (N,) in place from vectors (N, 5), as ``SideMemory.update`` does.

    A visible object's side is ``Side.of(u)`` (left when u < 0); a hidden one keeps its side.
    """
    vectors = np.asarray(vectors, dtype=np.float64).reshape(-1, N_FEATURES)
    for col, mem in ((1, ball_side), (3, goal_side)):
        u = vectors[:, col]
        vis = np.isfinite(u)
        mem[vis] = np.where(u[vis] < 0, int(Side.LEFT), int(Side.RIGHT))


class FeatureExtractor(Protocol):
    """Anything with ``extract(frame) -> Features`` (e.g. ``lfe_vision.perception.Perception``)."""

    def extract(self, frame: np.ndarray) -> Features:
        """Features of one RGB frame."""


class SideMemory:
    """The side tracker: last-seen sides of ball and goal for ``n`` worlds (or robots) at once.

    ``ball`` and ``goal`` are (n,) int arrays of ``Side`` values, ``UNKNOWN`` until an object is
    seen. ``seen`` optionally gives, per world, what was seen before the start: a (ball, goal)
    pair, ``None``, or an object with a ``seen_sides`` attribute holding one (a ``Placement``).
    ``SideTracker`` is the one-robot view of it over ``Features`` records.
    """

    def __init__(self, n: int = 1, seen: Sequence[object] | None = None) -> None:
        self.ball = np.full(n, int(Side.UNKNOWN))
        self.goal = np.full(n, int(Side.UNKNOWN))
        self._set_seen(np.arange(n), seen)

    def _set_seen(self, rows: np.ndarray, seen: Sequence[object] | None) -> None:
        for i, item in zip(rows, seen or [], strict=False):
            pair = getattr(item, "seen_sides", item)
            if pair is not None:
                self.ball[i], self.goal[i] = (int(v) for v in pair)  # type: ignore[union-attr]

    def reset(self, rows: np.ndarray | slice | None = None, seen: Sequence[object] | None = None):
        """Forget the sides of ``rows`` (default all): a new episode, optionally with ``seen``."""
        rows = slice(None) if rows is None else rows
        self.ball[rows] = int(Side.UNKNOWN)
        self.goal[rows] = int(Side.UNKNOWN)
        if seen is not None:
            self._set_seen(np.arange(len(self.ball))[rows], seen)

    def update(self, vectors: np.ndarray, rows: np.ndarray | slice | None = None) -> None:
        """Remember the sides of the visible objects in ``vectors`` (of ``rows``, default all)."""
        if rows is None:
            remember_sides(vectors, self.ball, self.goal)
            return
        ball, goal = self.ball[rows], self.goal[rows]
        remember_sides(vectors, ball, goal)
        self.ball[rows], self.goal[rows] = ball, goal


class SideTracker:
    """One robot's ``SideMemory`` over ``Features`` records, frame after frame.

    Feed it each frame's features; it returns them with the side to report: the current side
    when visible, else the last known one (``UNKNOWN`` before the object is first seen).
    """

    def __init__(self) -> None:
        self._memory = SideMemory(1)

    @property
    def ball_side(self) -> Side:
        """The ball's last-seen side."""
        return Side(int(self._memory.ball[0]))

    @property
    def goal_side(self) -> Side:
        """The goal's last-seen side."""
        return Side(int(self._memory.goal[0]))

    def reset(self) -> None:
        """Forget what was seen before (a new episode)."""
        self._memory.reset()

    def update(self, features: Features) -> Features:
        """Return ``features`` with ``ball_side``/``goal_side`` filled from memory where hidden."""
        vec = np.full((1, N_FEATURES), np.nan)
        if features.ball_visible:
            vec[0, 1] = features.ball_pos
        if features.goal_visible:
            vec[0, 3] = features.goal_pos
        self._memory.update(vec)
        ball, goal = self.ball_side, self.goal_side
        if features.ball_side == ball and features.goal_side == goal:
            return features
        return replace(features, ball_side=ball, goal_side=goal)


# -- the observation encoding (module docstring) ----------------------------------------------
OBS_COLUMNS: tuple[str, ...] = (
    "ball_size",
    "ball_pos",
    "goal_size",
    "goal_pos",
    "goal_orient",
    "ball_visible",
    "goal_visible",
    "ball_side",
    "goal_side",
)
N_OBS = len(OBS_COLUMNS)
#: What a hidden object's feature columns hold instead of NaN.
FILL_VALUE = 0.0
OBS_LOW = np.array([0.0, -1024.0, 0.0, -256.0, -1.0, 0.0, 0.0, -1.0, -1.0], dtype=np.float32)
OBS_HIGH = np.array([1024.0, 1024.0, 480.0, 256.0, 1.0, 1.0, 1.0, 1.0, 1.0], dtype=np.float32)


def encode(vectors: np.ndarray, ball_side: np.ndarray, goal_side: np.ndarray) -> np.ndarray:
    """Observations (N, 9) float32 from feature vectors (N, 5) (NaN = hidden) and sides (N,).

    Visibility is "not NaN" per object, as in ``Features.from_vector``.
    """
    vectors = np.asarray(vectors, dtype=np.float64).reshape(-1, N_FEATURES)
    out = np.empty((len(vectors), N_OBS), dtype=np.float64)
    out[:, :N_FEATURES] = np.nan_to_num(vectors, nan=FILL_VALUE)
    out[:, 5] = np.isfinite(vectors[:, BALL_SLICE]).all(axis=1)
    out[:, 6] = np.isfinite(vectors[:, GOAL_SLICE]).all(axis=1)
    out[:, 7] = ball_side
    out[:, 8] = goal_side
    np.clip(out, OBS_LOW, OBS_HIGH, out=out)
    return out.astype(np.float32)


def encode_features(features: Features) -> np.ndarray:
    """One observation (9,) float32 from a ``Features`` record."""
    return encode(
        features.vector()[None],
        np.array([int(features.ball_side)]),
        np.array([int(features.goal_side)]),
    )[0]


def resize_frame(frame: np.ndarray, shape: tuple[int, int] | None) -> np.ndarray:
    """``frame`` resized to ``shape`` = (height, width) with ``cv2.INTER_AREA`` (a copy)."""
    if shape is None or frame.shape[:2] == tuple(shape):
        return frame.copy()
    import cv2

    return cv2.resize(frame, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
