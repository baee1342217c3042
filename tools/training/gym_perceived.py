"""``ShootPerceivedEnv``: ``ShootEnv`` with vision in the loop (``obs="perceived"``).

Every period the onboard frame is rendered (the one ``sensor_delay`` periods old when the scene
has latency) and measured by ``lfe_vision.perception.Perception``; the observation is that
``Features`` record in the same 9-column layout as ``"features"`` (``sim_render.gym_obs``), so a
policy trained on exact features can be run on perceived ones unchanged. The perception's memory
(last-seen sides, optional Kalman smoothing) is reset with every episode. ``info["features"]``
stays the exact ground truth, for comparison.

This module wires the simulator to the perception library, so it lives apart from the core
environment (``sim_render.gym_env``), which imports only the shared vocabulary.
"""

from __future__ import annotations

import numpy as np

from lfe_vision.errors import ConfigError
from lfe_vision.features import Features
from lfe_vision.perception import Perception, PerceptionConfig
from sim_render import gym_obs
from sim_render.config import SceneConfig
from sim_render.gym_env import ShootEnv


class ShootPerceivedEnv(ShootEnv):
    """The shooting task observed through the perception pipeline on rendered frames."""

    OBS_MODES = ("perceived",)

    def __init__(
        self,
        config: SceneConfig | None = None,
        *,
        render_mode: str | None = None,
        reward: str = "sparse",
        kind: str = "visible",
        difficulty: float | tuple[float, float] = (0.0, 1.0),
        perception: PerceptionConfig | None = None,
    ) -> None:
        super().__init__(
            config,
            render_mode=render_mode,
            obs="perceived",
            reward=reward,
            kind=kind,
            difficulty=difficulty,
        )
        pcfg = perception or PerceptionConfig()
        want = (self.config.image_height, self.config.image_width)
        if (pcfg.image_height, pcfg.image_width) != want:
            raise ConfigError(
                f"perception expects {pcfg.image_height}x{pcfg.image_width} frames, the scene "
                f"renders {want[0]}x{want[1]}; give both the same image size"
            )
        self.perception = Perception(pcfg)

    def _on_reset(self) -> None:
        self.perception.reset()

    def _observe(self, truth: Features) -> np.ndarray:
        return gym_obs.encode_features(self.perception.extract(self._frames[0]))
