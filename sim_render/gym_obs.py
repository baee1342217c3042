"""Observation spaces of the Gymnasium environments: the feature ``Box`` and the pixel ``Box``.

The ``"features"`` (and ``"perceived"``) observation is the 9-column float32 vector of
``lfe_vision.features`` (its docstring has the table of columns, bounds and fill values;
a saved network policy encodes perceived features the same way on a robot); values outside
the bounds are clipped to them, so every observation lies in the ``Box``. The ``"pixels"``
observation is the uint8 RGB onboard frame, optionally resized with ``cv2.INTER_AREA``. The
``"memory"`` observation is the same 9 columns followed by the 11 memory columns of
``lfe_vision.memory`` (what left the view: its last features, periods since, commands since),
20 in all. This module adds the Gymnasium spaces and re-exports the encodings.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from lfe_vision.errors import ConfigError
from lfe_vision.features import (  # the encoding itself, shared with saved network policies
    FILL_VALUE,
    N_OBS,
    OBS_COLUMNS,
    OBS_HIGH,
    OBS_LOW,
    SideMemory,
    encode,
    encode_features,
    remember_sides,
    resize_frame,
)
from lfe_vision.memory import (  # the memory columns, shared with saved network policies
    N_OBS_MEMORY,
    OBS_MEMORY_COLUMNS,
    OBS_MEMORY_HIGH,
    OBS_MEMORY_LOW,
    Memory,
    encode_with_memory,
)

__all__ = [
    "FILL_VALUE",
    "N_OBS",
    "N_OBS_MEMORY",
    "OBS_COLUMNS",
    "OBS_HIGH",
    "OBS_LOW",
    "OBS_MEMORY_COLUMNS",
    "OBS_MEMORY_HIGH",
    "OBS_MEMORY_LOW",
    "Memory",
    "SideMemory",
    "check_pixel_shape",
    "encode",
    "encode_features",
    "encode_with_memory",
    "feature_space",
    "memory_space",
    "pixel_space",
    "remember_sides",
    "resize_frame",
]


def feature_space() -> spaces.Box:
    """The ``Box`` of one feature observation (see the module docstring)."""
    return spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float32)


def memory_space() -> spaces.Box:
    """The ``Box`` of one observation with memory (20 columns, ``OBS_MEMORY_COLUMNS``)."""
    return spaces.Box(OBS_MEMORY_LOW, OBS_MEMORY_HIGH, dtype=np.float32)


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
