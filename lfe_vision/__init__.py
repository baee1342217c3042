"""lfe-vision: learn to shoot a ball into a goal from pixels (Learning from Easy Missions).

``lfe_vision`` works on frames and feature vectors only; it never imports ``sim_render``, so the
perception pipeline, the state builder and the controller run on a real robot unchanged.
"""

from lfe_vision.actions import N_ACTIONS, Action
from lfe_vision.errors import (
    ActionError,
    ConfigError,
    DatasetError,
    LfeError,
    PerceptionError,
    RenderError,
    StateMapError,
)
from lfe_vision.features import FEATURE_NAMES, IMAGE_HEIGHT, IMAGE_WIDTH, Features, Side

__version__ = "0.1.0"

__all__ = [
    "Action",
    "ActionError",
    "ConfigError",
    "DatasetError",
    "FEATURE_NAMES",
    "Features",
    "IMAGE_HEIGHT",
    "IMAGE_WIDTH",
    "LfeError",
    "N_ACTIONS",
    "PerceptionError",
    "RenderError",
    "Side",
    "StateMapError",
    "__version__",
]
