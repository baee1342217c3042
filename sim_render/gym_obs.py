"""Observation layout of the Gymnasium environments: the feature columns, fill values and bounds.

The ``"features"`` (and ``"perceived"``) observation is a float32 vector of ``OBS_COLUMNS``:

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
Values outside the bounds (a far-off-centre ball, a wild perception estimate) are clipped to
them, so every observation lies in the ``Box``. The ``"pixels"`` observation is the uint8 RGB
onboard frame, optionally resized with ``cv2.INTER_AREA``. The encoding functions live in
``lfe_vision.observations`` (a saved network policy encodes perceived features the same way on
a robot); this module adds the Gymnasium spaces and re-exports them.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from lfe_vision.errors import ConfigError
from lfe_vision.observations import (  # the encoding itself, shared with saved network policies
    FILL_VALUE,
    N_OBS,
    OBS_COLUMNS,
    OBS_HIGH,
    OBS_LOW,
    encode,
    encode_features,
    remember_sides,
    resize_frame,
)

__all__ = [
    "FILL_VALUE",
    "N_OBS",
    "OBS_COLUMNS",
    "OBS_HIGH",
    "OBS_LOW",
    "check_pixel_shape",
    "encode",
    "encode_features",
    "feature_space",
    "pixel_space",
    "remember_sides",
    "resize_frame",
]


def feature_space() -> spaces.Box:
    """The ``Box`` of one feature observation (see the module docstring)."""
    return spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float32)


def pixel_space(shape: tuple[int, int]) -> spaces.Box:
    """The ``Box`` of uint8 RGB frames of ``shape`` = (height, width)."""
    return spaces.Box(0, 255, (shape[0], shape[1], 3), dtype=np.uint8)


def check_pixel_shape(shape: object) -> tuple[int, int] | None:
    """``shape`` as (height, width) of positive ints, or None; ConfigError naming a bad value."""
    if shape is None:
        return None
    try:
        h, w = shape  # type: ignore[misc]
    except (TypeError, ValueError):
        raise ConfigError(f"pixel_shape must be (height, width) or None, got {shape!r}") from None
    if not all(
        isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v > 0 for v in (h, w)
    ):
        raise ConfigError(f"pixel_shape must be two positive ints (height, width), got {shape!r}")
    return int(h), int(w)
