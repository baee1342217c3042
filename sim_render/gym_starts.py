"""Where the Gymnasium environments' episodes start: reset options and seeded draws.

Every reset draws two numbers from the environment's generator (``env.np_random``, seeded by
``reset(seed=...)``): the seed of the placement sampler and the seed of the execution noise.
A native vector environment gives each world its own generator, seeded the way
``gymnasium.vector.SyncVectorEnv`` seeds its sub-environments, so world ``i`` starts exactly
where a single environment with the same seed starts.

Reset options (all optional, for that reset only; the constructor's values are the defaults):

- ``"kind"``: ``"visible"`` (ball and goal in view), ``"anywhere"``, or another kind of
  ``PlacementSampler.KINDS``;
- ``"difficulty"``: ``(lo, hi)`` in [0, 1] (or one number) for ``visible`` placements;
- ``"placement"``: a ``Placement`` to start from instead of a sampled one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lfe_vision.errors import ConfigError, check_keys
from sim_render.config import SceneConfig
from sim_render.placement import Placement, PlacementSampler

OPTION_KEYS = ("kind", "difficulty", "placement")


def _difficulty(value: object) -> tuple[float, float]:
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        lo = hi = float(value)
    else:
        try:
            lo, hi = (float(v) for v in value)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            raise ConfigError(
                f"difficulty must be a number or (lo, hi) in [0, 1], got {value!r}"
            ) from None
    if not 0.0 <= lo <= hi <= 1.0:
        raise ConfigError(f"difficulty must lie in [0, 1] with lo <= hi, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class StartOptions:
    """How the next episode starts: a sampled placement of ``kind`` and ``difficulty``, or one."""

    kind: str = "visible"
    difficulty: tuple[float, float] = (0.0, 1.0)
    placement: Placement | None = None

    def __post_init__(self) -> None:
        if self.kind not in PlacementSampler.KINDS:
            raise ConfigError(
                f"unknown placement kind {self.kind!r}; expected one of {PlacementSampler.KINDS}"
            )
        object.__setattr__(self, "difficulty", _difficulty(self.difficulty))
        if self.placement is not None and not isinstance(self.placement, Placement):
            raise ConfigError(
                f"placement must be a sim_render.Placement, got {type(self.placement).__name__}"
            )

    def merged(self, options: dict[str, Any] | None) -> StartOptions:
        """These defaults overridden by a reset's ``options`` (unknown keys raise ConfigError)."""
        if not options:
            return self
        if not isinstance(options, dict):
            raise ConfigError(f"options must be a dict or None, got {type(options).__name__}")
        check_keys(options, OPTION_KEYS, what="reset option")
        return StartOptions(
            kind=options.get("kind", self.kind),
            difficulty=options.get("difficulty", self.difficulty),
            placement=options.get("placement", self.placement),
        )


class EpisodeStarts:
    """Draws (placement, noise seed) for a reset from a generator; caches one sampler per key."""

    def __init__(self, config: SceneConfig) -> None:
        self.config = config
        self._samplers: dict[tuple[str, tuple[float, float]], PlacementSampler] = {}

    def sampler(self, kind: str, difficulty: tuple[float, float]) -> PlacementSampler:
        """The (cached) placement sampler of ``kind`` and ``difficulty``."""
        key = (kind, difficulty)
        if key not in self._samplers:
            self._samplers[key] = PlacementSampler(self.config, kind, difficulty)
        return self._samplers[key]

    def draw(self, rng: np.random.Generator, start: StartOptions) -> tuple[Placement, int]:
        """The placement and execution-noise seed of the next episode.

        Both seeds are drawn even when ``start.placement`` is given, so the generator advances
        the same way whatever the options.
        """
        place_seed, noise_seed = (int(s) for s in rng.integers(0, 2**31, size=2))
        placement = start.placement
        if placement is None:
            placement = self.sampler(start.kind, start.difficulty).sample(1, seed=place_seed)[0]
        return placement, noise_seed
