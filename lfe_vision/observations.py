"""The learners' observation vector: the feature record encoded as 9 finite numbers.

The Gymnasium environments (``sim_render.gym_obs``) observe this encoding, and a saved network
policy (``lfe_vision.baselines.peers``) encodes what ``Perception`` measures on a frame the same
way, so a network trained on the environment runs on a robot unchanged. It lives here, not in
the simulator, because ``lfe_vision`` never imports ``sim_render``.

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

Sides are ``lfe_vision.features.Side`` values: -1 left, 1 right, 0 never seen this episode.
Values outside the bounds are clipped to them. Pixel observations are the RGB frame resized
with ``cv2.INTER_AREA`` (``resize_frame``).
"""

from __future__ import annotations

import numpy as np

from lfe_vision.features import BALL_SLICE, GOAL_SLICE, N_FEATURES, Features, Side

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


def remember_sides(vectors: np.ndarray, ball_side: np.ndarray, goal_side: np.ndarray) -> None:
    """Update last-seen sides (N,) in place from vectors (N, 5), as ``SideTracker`` does per world.

    A visible object's side is ``Side.of(u)`` (left when u < 0); a hidden one keeps its side.
    """
    for col, mem in ((1, ball_side), (3, goal_side)):
        u = vectors[:, col]
        vis = np.isfinite(u)
        mem[vis] = np.where(u[vis] < 0, int(Side.LEFT), int(Side.RIGHT))


def resize_frame(frame: np.ndarray, shape: tuple[int, int] | None) -> np.ndarray:
    """``frame`` resized to ``shape`` = (height, width) with ``cv2.INTER_AREA`` (a copy)."""
    if shape is None or frame.shape[:2] == tuple(shape):
        return frame.copy()
    import cv2

    return cv2.resize(frame, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
