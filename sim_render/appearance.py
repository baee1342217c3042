"""Randomised appearance for rendered data: light intensity, per-channel colour shifts, noise.

Applied to a compiled model in place (material colours, light diffuse), so no recompilation is
needed between frames. ``Appearance.sample`` draws a mild randomisation from a seeded generator;
``Appearance()`` is the scene's own look.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfe_vision.errors import ConfigError
from sim_render.gl import mujoco


@dataclass(frozen=True)
class Appearance:
    """Multiplicative factors on the scene's light and on each material's RGB, plus pixel noise."""

    light_scale: float = 1.0
    ball_rgb_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    goal_rgb_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    floor_rgb_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    noise_sigma: float = 0.0  # grey levels, Gaussian, added after rendering

    def __post_init__(self) -> None:
        if not 0.0 < self.light_scale <= 3.0:
            raise ConfigError(f"light_scale must be in (0, 3], got {self.light_scale!r}")
        if self.noise_sigma < 0:
            raise ConfigError(f"noise_sigma must be >= 0, got {self.noise_sigma!r}")
        for name in ("ball_rgb_scale", "goal_rgb_scale", "floor_rgb_scale"):
            v = getattr(self, name)
            if len(v) != 3 or min(v) <= 0:
                raise ConfigError(f"{name} must be three positive factors, got {v!r}")

    @classmethod
    def sample(
        cls,
        rng: np.random.Generator,
        *,
        light: float = 0.2,
        colour: float = 0.1,
        noise_sigma: float = 2.0,
    ) -> Appearance:
        """Light scale in 1 +- ``light``, each RGB channel in 1 +- ``colour``, the given noise."""

        def rgb() -> tuple[float, float, float]:
            return tuple(float(x) for x in rng.uniform(1 - colour, 1 + colour, 3))  # type: ignore[return-value]

        return cls(float(rng.uniform(1 - light, 1 + light)), rgb(), rgb(), rgb(), noise_sigma)


class AppearanceApplier:
    """Remembers a model's original colours and light, and applies an Appearance to it."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self._mat = {n: model.material(n).id for n in ("ball", "goal", "floor")}
        self._rgba0 = model.mat_rgba.copy()
        self._diffuse0 = model.light_diffuse.copy()

    def rebase(self) -> None:
        """Take the model's current lights and floor colour as the originals.

        For ``sim_render.rig.AppearanceRig``, which sets a preset's lights and floor each
        episode: call after its ``draw`` so the factors scale the drawn look.
        """
        self._diffuse0 = self.model.light_diffuse.copy()
        i = self._mat["floor"]
        self._rgba0[i] = self.model.mat_rgba[i]

    def apply(self, appearance: Appearance) -> None:
        """Set the model's colours and light from the originals times the factors."""
        m = self.model
        m.mat_rgba[:] = self._rgba0
        for name, scale in (
            ("ball", appearance.ball_rgb_scale),
            ("goal", appearance.goal_rgb_scale),
            ("floor", appearance.floor_rgb_scale),
        ):
            i = self._mat[name]
            m.mat_rgba[i, :3] = np.clip(self._rgba0[i, :3] * np.asarray(scale), 0.0, 1.0)
        m.light_diffuse[:] = np.clip(self._diffuse0 * appearance.light_scale, 0.0, 1.0)


def add_pixel_noise(frame: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Frame plus Gaussian noise of ``sigma`` grey levels, rounded and clipped to uint8."""
    if sigma <= 0:
        return frame
    noisy = frame.astype(np.float32) + rng.normal(0.0, sigma, frame.shape).astype(np.float32)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
