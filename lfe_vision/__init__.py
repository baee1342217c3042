"""lfe-vision: learn to shoot a ball into a goal from pixels (Learning from Easy Missions).

``lfe_vision`` works on frames and feature vectors only; it never imports ``sim_render``, so the
perception pipeline, the state builder and the controller run on a real robot unchanged.

The public API, what a user builds with (everything in ``__all__``)::

    from lfe_vision import Perception, PerceptionConfig      # frame -> Features
    from lfe_vision import StateSpaceBuilder, StateMap       # learn / load the state space
    from lfe_vision import Controller, PolicyConfig          # frame -> Action on a robot
    from lfe_vision import Features, Action, Side            # the vocabulary
    from lfe_vision import LfeError, ConfigError, ...        # the errors

``import lfe_vision`` stays light (numpy only): the perception classes (OpenCV) and the state
space and controller classes (SciPy) are imported on first use (PEP 562 ``__getattr__``).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from lfe_vision.actions import N_ACTIONS, Action
from lfe_vision.errors import (
    ActionError,
    ConfigError,
    DatasetError,
    EpisodeError,
    FeatureError,
    LfeError,
    PerceptionError,
    RenderError,
    StateMapError,
)
from lfe_vision.features import FEATURE_NAMES, IMAGE_HEIGHT, IMAGE_WIDTH, Features, Side

if TYPE_CHECKING:
    from lfe_vision.control import Controller, PolicyConfig
    from lfe_vision.perception.config import PerceptionConfig
    from lfe_vision.perception.pipeline import Perception
    from lfe_vision.states.builder import StateSpaceBuilder
    from lfe_vision.states.statemap import StateMap

__version__ = "0.1.0"

#: The heavy names, imported from their module on first access.
_LAZY = {
    "Perception": "lfe_vision.perception.pipeline",
    "PerceptionConfig": "lfe_vision.perception.config",
    "StateSpaceBuilder": "lfe_vision.states.builder",
    "StateMap": "lfe_vision.states.statemap",
    "Controller": "lfe_vision.control",
    "PolicyConfig": "lfe_vision.control",
}

__all__ = [
    "Action",
    "ActionError",
    "ConfigError",
    "Controller",
    "DatasetError",
    "EpisodeError",
    "FEATURE_NAMES",
    "FeatureError",
    "Features",
    "IMAGE_HEIGHT",
    "IMAGE_WIDTH",
    "LfeError",
    "N_ACTIONS",
    "Perception",
    "PerceptionConfig",
    "PerceptionError",
    "PolicyConfig",
    "RenderError",
    "Side",
    "StateMap",
    "StateMapError",
    "StateSpaceBuilder",
    "__version__",
]


def __getattr__(name: str) -> Any:
    """Import a heavy public name (``_LAZY``) on first access and cache it here."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'lfe_vision' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
