"""Saved closed-loop policies of any method, loaded through one entry point.

Every learned method saves one JSON file whose ``format`` field names it (``lfe-state-map``
for the ellipsoid state maps; baselines register their own). ``controller_from_dict`` turns
such a dict into a controller with the common interface ``reset()`` / ``act(frame) ->
(Action, info)`` (``info["state"]`` is the discrete state, -1 when unknown), so that the
rendered episodes, ``lfe replay``, ``lfe reproduce`` and ``lfe robustness`` run every method
the same way.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from lfe_vision.errors import StateMapError
from lfe_vision.jsonfile import read_json

#: format name -> factory(policy dict, perception, policy-config dict or None) -> controller.
_FACTORIES: dict[str, Callable[[dict, Any, dict | None], Any]] = {}


def register_format(name: str, factory: Callable[[dict, Any, dict | None], Any]) -> None:
    """Make ``controller_from_dict`` build controllers for files of format ``name``."""
    _FACTORIES[name] = factory


def _state_map_controller(d: dict, perception: Any, policy: dict | None) -> Any:
    from lfe_vision.control import Controller, map_policy_config
    from lfe_vision.states.statemap import StateMap

    smap = StateMap.from_dict(d)
    cfg, _ = map_policy_config(smap.metadata, policy)
    return Controller(smap, perception, config=cfg)


register_format("lfe-state-map", _state_map_controller)


def _load_builtin_formats() -> None:
    # Baselines register themselves on import; import them lazily (no cycle with control).
    import importlib

    for module in ("lfe_vision.baselines",):
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:  # pragma: no cover - only while a module is absent
            if exc.name != module:
                raise


def controller_from_dict(d: Any, perception: Any, policy: dict | None = None) -> Any:
    """A controller for a saved policy dict (any registered format)."""
    _load_builtin_formats()
    fmt = d.get("format") if isinstance(d, dict) else None
    if fmt not in _FACTORIES:
        raise StateMapError(
            f"not a saved policy: format {fmt!r}; known formats: {sorted(_FACTORIES)}"
        )
    return _FACTORIES[fmt](d, perception, policy)


def load_policy_dict(path: str | Path) -> dict:
    """Read a saved policy file (any format) as a dict, with a clear error when unreadable."""
    d = read_json(path, what="policy file", error=StateMapError)
    if not isinstance(d, dict) or "format" not in d:
        raise StateMapError(f"{path} is not a policy file (no 'format' field)")
    return d
