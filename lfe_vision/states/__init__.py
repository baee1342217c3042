"""Action-based state spaces: concentration ellipsoids, the state map and its builder.

Public (``__all__``, imported on first use so that ``import lfe_vision.states`` stays light):

- ``StateSpaceBuilder`` (``builder``): learns a state map from trials (LEM levels).
- ``StateMap`` and ``State`` (``statemap``): the saved map (``lfe-state-map`` JSON) and one state.
- ``ConcentrationEllipsoid`` (``ellipsoid``): the fitted ellipsoid of one state.
- ``TrialRunner`` and ``TrialResults`` (``runner``): the protocol a simulator implements.
- the ``transform`` module (``transform`` / ``inverse_transform``): the space states live in.

The other modules (``boundary``, ``views``, ``slices``) are importable for experiments but not
part of the stable API.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "StateSpaceBuilder": "lfe_vision.states.builder",
    "StateMap": "lfe_vision.states.statemap",
    "State": "lfe_vision.states.statemap",
    "ConcentrationEllipsoid": "lfe_vision.states.ellipsoid",
    "TrialRunner": "lfe_vision.states.runner",
    "TrialResults": "lfe_vision.states.runner",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    """Import a public name from its module on first access (submodules import as usual)."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'lfe_vision.states' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
