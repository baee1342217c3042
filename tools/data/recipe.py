"""Dataset recipes: what ``lfe dataset make`` renders (a small TOML or JSON file).

A recipe names the scene (``SceneConfig`` overrides), the placement sampler and its difficulty,
the policy that drives the robot, the episode count and length, the randomisation of light,
colours and pixel noise, whether to store segmentation, and the seed. Every key is validated
when the recipe is loaded, before anything is rendered; errors name the key
(``recipe datasets/recipes/x.toml: policy.hold must be an int >= 1, got 0``).

Example (TOML)::

    name = "reference_clean"
    seed = 20240611
    episodes = 3
    frames = 40            # at most; an episode ends earlier when it is scored or fails
    segmentation = true
    appearance = "studio"  # the look and camera model (sim_render.presets): studio, field, dim,
                           # sun, clutter, randomized

    [scene]                # SceneConfig overrides (any field of sim_render.SceneConfig)
    sensor_delay = 0

    [placement]
    kind = "visible"       # visible | anywhere
    difficulty = [0.0, 0.6]

    [policy]
    kind = "random"        # random | repeat | state_map (not available yet)
    hold = 5               # random: frames each drawn action is held
    actions = ["FF", "FS", "SF", "FB", "BF"]   # random: draw from these (default: all nine)
    # kind = "repeat"; action = "FF"

    [randomise]            # per episode: light scale 1 +- light, each RGB channel 1 +- colour;
    light = 0.2            # per frame: Gaussian pixel noise of noise_sigma grey levels
    colour = 0.1
    noise_sigma = 0.0
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from lfe_vision.actions import Action
from lfe_vision.errors import ActionError, ConfigError, LfeError, check_keys
from sim_render.config import SceneConfig

#: Policies a recipe can name. ``state_map`` needs the state map of a later issue.
POLICY_KINDS = ("random", "repeat", "state_map")
PLACEMENT_KINDS = ("visible", "anywhere")
#: Largest episode count and length a recipe may ask for (guards against typos like 1e9).
MAX_EPISODES = 100_000
MAX_FRAMES = 100_000


def _check_int(key: str, value: Any, lo: int, hi: int | None = None) -> int:
    if (
        not isinstance(value, int)
        or isinstance(value, bool)
        or value < lo
        or (hi is not None and value > hi)
    ):
        bound = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ConfigError(f"{key} must be an int {bound}, got {value!r}")
    return value


def _check_float(key: str, value: Any, lo: float, hi: float, *, hi_open: bool = False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok:
        ok = lo <= value < hi if hi_open else lo <= value <= hi
    if not ok:
        raise ConfigError(
            f"{key} must be a number in [{lo}, {hi}{')' if hi_open else ']'}, got {value!r}"
        )
    return float(value)


def _action_name(key: str, value: Any) -> str:
    try:
        return Action.parse(value).name
    except ActionError as exc:
        raise ConfigError(f"{key}: {exc}") from None


@dataclass(frozen=True)
class PlacementSpec:
    """Which placement sampler starts each episode (``sim_render.PlacementSampler``)."""

    kind: str = "visible"
    difficulty: tuple[float, float] = (0.0, 1.0)

    def __post_init__(self) -> None:
        if self.kind not in PLACEMENT_KINDS:
            raise ConfigError(f"placement.kind must be one of {PLACEMENT_KINDS}, got {self.kind!r}")
        d = self.difficulty
        if isinstance(d, (int, float)) and not isinstance(d, bool):
            d = (d, d)
        if not isinstance(d, (tuple, list)) or len(d) != 2:
            raise ConfigError(
                f"placement.difficulty must be a number or [lo, hi], got {self.difficulty!r}"
            )
        lo = _check_float("placement.difficulty", d[0], 0.0, 1.0)
        hi = _check_float("placement.difficulty", d[1], 0.0, 1.0)
        if lo > hi:
            raise ConfigError(f"placement.difficulty must have lo <= hi, got {list(d)!r}")
        object.__setattr__(self, "difficulty", (lo, hi))


@dataclass(frozen=True)
class PolicySpec:
    """The policy that drives the robot.

    ``random``: draws one of ``actions`` uniformly and holds it for ``hold`` frames.
    ``repeat``: takes ``action`` on every frame.
    ``state_map``: the controller of the policy saved at ``path`` (any format of
    ``lfe_vision.policies``, checked whole when the recipe is loaded), driving from the
    rendered frames through the default perception pipeline.
    """

    kind: str = "random"
    action: str | None = None
    hold: int = 1
    actions: tuple[str, ...] = tuple(a.name for a in Action)
    path: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in POLICY_KINDS:
            raise ConfigError(f"policy.kind must be one of {POLICY_KINDS}, got {self.kind!r}")
        if self.kind == "state_map":
            if not isinstance(self.path, str) or not self.path:
                raise ConfigError("policy.path is required when policy.kind is 'state_map'")
            if not Path(self.path).is_file():
                raise ConfigError(f"policy.path: no state map file at {self.path!r}")
            from lfe_vision.policies import load_policy

            try:  # the whole policy, before anything is rendered
                load_policy(self.path)
            except LfeError as exc:
                raise ConfigError(f"policy.path: {exc}") from None
        _check_int("policy.hold", self.hold, 1, MAX_FRAMES)
        if self.kind == "repeat":
            if self.action is None:
                raise ConfigError(
                    "policy.action is required when policy.kind is 'repeat' (e.g. \"FF\")"
                )
            object.__setattr__(self, "action", _action_name("policy.action", self.action))
        elif self.action is not None:
            raise ConfigError(f"policy.action is only used by kind 'repeat', not {self.kind!r}")
        if self.path is not None and self.kind != "state_map":
            raise ConfigError(f"policy.path is only used by kind 'state_map', not {self.kind!r}")
        if (
            isinstance(self.actions, str)
            or not isinstance(self.actions, (tuple, list))
            or not self.actions
        ):
            raise ConfigError(
                f"policy.actions must be a non-empty list of actions, got {self.actions!r}"
            )
        names = tuple(_action_name(f"policy.actions[{i}]", a) for i, a in enumerate(self.actions))
        object.__setattr__(self, "actions", names)


@dataclass(frozen=True)
class Randomisation:
    """Per-episode light and colour randomisation, per-frame pixel noise (``Appearance.sample``)."""

    light: float = 0.0
    colour: float = 0.0
    noise_sigma: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "light", _check_float("randomise.light", self.light, 0.0, 1.0, hi_open=True)
        )
        object.__setattr__(
            self, "colour", _check_float("randomise.colour", self.colour, 0.0, 1.0, hi_open=True)
        )
        object.__setattr__(
            self, "noise_sigma", _check_float("randomise.noise_sigma", self.noise_sigma, 0.0, 50.0)
        )


@dataclass(frozen=True)
class Recipe:
    """What to render. Validated on construction; ``from_dict`` / ``load_recipe`` name bad keys."""

    name: str
    seed: int
    episodes: int
    frames: int
    description: str = ""
    segmentation: bool = False
    scene: dict[str, Any] = field(default_factory=dict)
    placement: PlacementSpec = field(default_factory=PlacementSpec)
    policy: PolicySpec = field(default_factory=PolicySpec)
    randomise: Randomisation = field(default_factory=Randomisation)
    appearance: str = "studio"

    def __post_init__(self) -> None:
        if (
            not isinstance(self.name, str)
            or not self.name
            or not all(c.isalnum() or c in "-_." for c in self.name)
        ):
            raise ConfigError(
                "name must be a non-empty string of letters, digits, '-', '_', '.', "
                f"got {self.name!r}"
            )
        if not isinstance(self.description, str):
            raise ConfigError(f"description must be a string, got {self.description!r}")
        _check_int("seed", self.seed, 0, 2**63 - 1)
        _check_int("episodes", self.episodes, 1, MAX_EPISODES)
        _check_int("frames", self.frames, 1, MAX_FRAMES)
        if not isinstance(self.segmentation, bool):
            raise ConfigError(f"segmentation must be true or false, got {self.segmentation!r}")
        for key, typ in (
            ("placement", PlacementSpec),
            ("policy", PolicySpec),
            ("randomise", Randomisation),
        ):
            if not isinstance(getattr(self, key), typ):
                raise ConfigError(f"{key} must be a {typ.__name__}, got {getattr(self, key)!r}")
        if not isinstance(self.scene, dict):
            raise ConfigError(f"scene must be a table of SceneConfig fields, got {self.scene!r}")
        object.__setattr__(self, "scene", dict(self.scene))
        self.scene_config()  # validates the overrides
        from sim_render.presets import PRESET_NAMES

        if self.appearance not in PRESET_NAMES:
            raise ConfigError(
                f"appearance must be one of {', '.join(PRESET_NAMES)}, got {self.appearance!r}"
            )

    def scene_config(self) -> SceneConfig:
        """The ``SceneConfig`` with this recipe's overrides."""
        try:
            return SceneConfig.from_dict(self.scene)
        except (ConfigError, TypeError) as exc:
            raise ConfigError(f"scene: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        """Normalised, JSON-friendly dict with every default filled in (stored in the metadata).

        ``appearance`` is left out when it is ``studio``: recipes from before presets existed
        stay equal to their stored form, and datasets rendered from them stay byte-identical.
        """

        def plain(obj: Any) -> Any:
            if isinstance(obj, (tuple, list)):
                return [plain(v) for v in obj]
            if isinstance(obj, dict):
                return {k: plain(v) for k, v in obj.items()}
            return obj

        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("placement", "policy", "randomise"):
                value = {g.name: getattr(value, g.name) for g in fields(value)}
            elif f.name == "scene":
                value = dict(sorted(value.items()))
            elif f.name == "appearance" and value == "studio":
                continue
            out[f.name] = plain(value)
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any], *, source: str = "<dict>") -> Recipe:
        """Build and validate a recipe; every error names ``source`` and the key.

        Raises:
            ConfigError: an unknown key, a missing required key or a bad value.
        """
        try:
            return cls._from_dict(values)
        except ConfigError as exc:
            raise ConfigError(f"recipe {source}: {exc}") from None

    @classmethod
    def _from_dict(cls, values: Any) -> Recipe:
        if not isinstance(values, dict):
            raise ConfigError(f"expected a table of keys, got {type(values).__name__}")
        top = {f.name for f in fields(cls)}
        _no_unknown("", values, top)
        missing = [k for k in ("name", "seed", "episodes", "frames") if k not in values]
        if missing:
            raise ConfigError(f"missing required key(s) {missing}")
        kwargs = {k: v for k, v in values.items() if k not in ("placement", "policy", "randomise")}
        for key, typ in (
            ("placement", PlacementSpec),
            ("policy", PolicySpec),
            ("randomise", Randomisation),
        ):
            sub = values.get(key, {})
            if not isinstance(sub, dict):
                raise ConfigError(f"{key} must be a table, got {sub!r}")
            _no_unknown(f"{key}.", sub, {f.name for f in fields(typ)})
            kwargs[key] = typ(**sub)
        return cls(**kwargs)


def _no_unknown(prefix: str, values: dict[str, Any], known: set[str]) -> None:
    """``check_keys`` on one table, naming its keys by their dotted path (``policy.hold``)."""
    check_keys((prefix + k for k in values), (prefix + k for k in known))


def load_recipe(path: str | Path) -> Recipe:
    """Read and validate a recipe file (``.toml`` or ``.json``).

    Raises:
        ConfigError: naming the file and the key for anything wrong.
    """
    p = Path(path)
    if p.suffix not in (".toml", ".json"):
        raise ConfigError(f"recipe {p}: expected a .toml or .json file")
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"recipe {p}: cannot be read ({exc.strerror or exc})") from None
    try:
        values = tomllib.loads(text) if p.suffix == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"recipe {p}: not valid {p.suffix[1:].upper()} ({exc})") from None
    return Recipe.from_dict(values, source=str(p))
