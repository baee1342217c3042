"""sim_render: the MuJoCo soccer scene, off-screen rendering, exact ground truth, fast trials.

Importing it registers the Gymnasium ids ``lfe_vision/Shoot-v0``, ``lfe_vision/ShootPixels-v0``
and ``lfe_vision/ShootMemory-v0`` (``sim_render.envs``; entry points are strings, so this
imports no MuJoCo; see ``docs/environment.md``; ``lfe_tools.training`` registers the one with
vision in the loop). The names below load on first use, so that
commands which do not render (``lfe dataset verify``, ``lfe --help``) never import MuJoCo;
``sim_render.gl`` chooses the GL backend before MuJoCo is first imported.

Public: ``SceneConfig``, ``Placement``, ``PlacementSampler``, ``SoccerSim``, ``StepResult``,
``Outcome``. What wires simulator and library (the harness, the ``lfe`` command) is ``lfe_tools``.
"""

from __future__ import annotations

import importlib
from typing import Any

from sim_render import envs as _envs  # noqa: F401  (Gymnasium registration, entry-point strings)

_PUBLIC = {
    "SceneConfig": "sim_render.config",
    "Placement": "sim_render.placement",
    "PlacementSampler": "sim_render.placement",
    "Outcome": "sim_render.sim",
    "SoccerSim": "sim_render.sim",
    "StepResult": "sim_render.sim",
}

__all__ = sorted(_PUBLIC)


def __getattr__(name: str) -> Any:
    if name in _PUBLIC:
        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'sim_render' has no attribute {name!r}")
