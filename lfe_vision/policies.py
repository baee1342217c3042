"""Saved closed-loop policies of any method, loaded through one entry point.

Every learned method saves one JSON file whose ``format`` field names it (``lfe-state-map``
for the ellipsoid state maps, ``lfe-kd-states``, ``lfe-q-table``, ``lfe-sb3-policy``; the one
table is ``FORMATS``). ``controller_from_dict`` turns
such a dict into a controller with the common interface ``reset()`` / ``act(frame) ->
(Action, info)`` (``info["state"]`` is the discrete state, -1 when unknown), so that the
rendered episodes, ``lfe replay``, ``lfe reproduce`` and ``lfe robustness`` run every method
the same way.

``load_policy`` reads a file and checks all of it at once, naming the file in any error (what
commands call before they start workers). ``rule_from_dict`` turns the same dict into its
vectorised decision rule (``reset(n)``, ``act(vectors, sides)`` for ``n`` robots at once on
exact feature vectors), from the same table: the exact-feature episodes and failure breakdowns.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from lfe_vision.errors import ConfigError, LfeError, StateMapError
from lfe_vision.jsonfile import read_json

#: Every saved-policy format: its controller and its vectorised decision rule, as
#: ``"module:function"`` (imported on first use, so loading this module loads no method).
#: Controller factories take (policy dict, perception, PolicyConfig fields or None); rule
#: factories take (policy dict, PolicyConfig fields or None).
FORMATS: dict[str, tuple[str, str]] = {
    "lfe-state-map": (
        "lfe_vision.policies:state_map_controller",
        "lfe_vision.policies:state_map_rule",
    ),
    "lfe-kd-states": (
        "lfe_vision.baselines.kdtree:controller_factory",
        "lfe_vision.baselines.kdtree:rule_factory",
    ),
    "lfe-q-table": (
        "lfe_vision.baselines.qpolicy:controller_factory",
        "lfe_vision.baselines.qpolicy:rule_factory",
    ),
    "lfe-sb3-policy": (
        "lfe_vision.baselines.peers:controller_factory",
        "lfe_vision.baselines.peers:rule_factory",
    ),
}


def register_format(name: str, controller: str, rule: str) -> None:
    """Add a saved-policy format (``"module:function"`` for its controller and its rule)."""
    FORMATS[name] = (controller, rule)


def _factory(fmt: Any, which: int) -> Callable[..., Any]:
    import importlib

    if fmt not in FORMATS:
        raise StateMapError(f"not a saved policy: format {fmt!r}; known formats: {sorted(FORMATS)}")
    module, _, name = FORMATS[fmt][which].partition(":")
    return getattr(importlib.import_module(module), name)


def no_policy_options(fmt: str, policy: dict | None) -> None:
    """Refuse PolicyConfig overrides for a method that has none (a Q table, a network)."""
    if policy:
        raise ConfigError(
            f"{fmt} policies take no decision-rule options (PolicyConfig), got {sorted(policy)}"
        )


def state_map_controller(d: dict, perception: Any, policy: dict | None) -> Any:
    """The frame controller of a saved state map, with its recorded PolicyConfig."""
    from lfe_vision.control import Controller, map_policy_config
    from lfe_vision.states.statemap import StateMap

    smap = StateMap.from_dict(d)
    cfg, _ = map_policy_config(smap.metadata, policy)
    return Controller(smap, perception, config=cfg)


def state_map_rule(d: dict, policy: dict | None) -> Any:
    """The vectorised decision rule of a saved state map, with its recorded PolicyConfig."""
    from lfe_vision.control import MapPolicy, map_policy_config
    from lfe_vision.states.statemap import StateMap

    smap = StateMap.from_dict(d)
    return MapPolicy(smap, map_policy_config(smap.metadata, policy)[0])


def controller_from_dict(d: Any, perception: Any, policy: dict | None = None) -> Any:
    """A controller for a saved policy dict (any format of ``FORMATS``)."""
    fmt = d.get("format") if isinstance(d, dict) else None
    return _factory(fmt, 0)(d, perception, policy)


def rule_from_dict(d: Any, policy: dict | None = None) -> Any:
    """The vectorised decision rule (``reset(n)``, ``act(vectors, sides)``) of a saved policy.

    ``policy``: PolicyConfig fields overriding the policy's own (state maps, kd leaves).
    """
    fmt = d.get("format") if isinstance(d, dict) else None
    return _factory(fmt, 1)(d, policy)


def load_policy_dict(path: str | Path) -> dict:
    """Read a saved policy file (any format) as a dict, with a clear error when unreadable."""
    d = read_json(path, what="policy file", error=StateMapError)
    if not isinstance(d, dict) or "format" not in d:
        raise StateMapError(f"{path} is not a policy file (no 'format' field)")
    return d


def load_policy(path: str | Path, policy: dict | None = None) -> dict:
    """Read a saved policy file and check all of it now, before any work: errors name the file.

    ``load_policy_dict`` reads it; the format's controller is then built once (``policy``: the
    PolicyConfig overrides it will run with), so a bad state, weight or option is refused here
    in one line naming ``path``, not later in a worker naming ``<dict>``. Returns the dict.
    """
    d = load_policy_dict(path)
    if d["format"] == "lfe-state-map":  # its loader names the file and the state itself
        from lfe_vision.states.statemap import StateMap

        StateMap.from_dict(d, source=str(path))
    try:
        controller_from_dict(d, None, policy)
    except LfeError as exc:
        message = str(exc).replace("<dict>", str(path))
        if str(path) not in message:
            message = f"{path}: {message}"
        raise type(exc)(message) from None
    return d
