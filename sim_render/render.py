"""Off-screen rendering of the onboard camera: 480x512x3 uint8 RGB frames and segmentation.

Segmentation labels (``lfe_vision.vocabulary.Segmentation``, here also as ints ``SEG_*``):
0 background/floor/lines/clutter, 1 ball, 2 left pole (+y), 3 right pole (-y), 4 crossbar,
5 distractor (objects of an appearance preset whose colours are close to the ball's or the
goal's, ``sim_render.presets.DISTRACTORS``). "Left"/"right" here are the poles' names in the
world (as seen from the field); image order can differ.
"""

from __future__ import annotations

import numpy as np

from lfe_vision.vocabulary import Segmentation
from sim_render.config import SceneConfig
from sim_render.gl import make_renderer, mujoco
from sim_render.presets import DISTRACTOR_PREFIX
from sim_render.scene import (
    BALL_GEOM,
    CAMERA_NAME,
    CROSSBAR_GEOM,
    OVERVIEW_CAMERA,
    POLE_GEOMS,
    ROBOT_GROUP,
)

#: The labels as plain ints (``lfe_vision.vocabulary.Segmentation``), for array comparisons.
SEG_BACKGROUND, SEG_BALL, SEG_POLE_LEFT, SEG_POLE_RIGHT, SEG_CROSSBAR, SEG_DISTRACTOR = (
    int(s) for s in Segmentation
)


class Renderer:
    """Renders the onboard camera (robot body hidden) or the overview camera of one model."""

    def __init__(self, model: mujoco.MjModel, config: SceneConfig | None = None) -> None:
        self.config = config or SceneConfig()
        self.model = model
        self.height, self.width = self.config.image_height, self.config.image_width
        self._renderer = make_renderer(model, self.height, self.width)
        self._onboard = mujoco.MjvOption()
        self._onboard.geomgroup[ROBOT_GROUP] = 0
        self._overview = mujoco.MjvOption()
        self._buf = np.empty((self.height, self.width, 3), dtype=np.uint8)
        lut = np.zeros(model.ngeom + 1, dtype=np.uint8)  # index geom id + 1 (-1 -> 0)
        lut[model.geom(BALL_GEOM).id + 1] = SEG_BALL
        lut[model.geom(POLE_GEOMS[0]).id + 1] = SEG_POLE_LEFT
        lut[model.geom(POLE_GEOMS[1]).id + 1] = SEG_POLE_RIGHT
        lut[model.geom(CROSSBAR_GEOM).id + 1] = SEG_CROSSBAR
        for g in range(model.ngeom):
            if model.geom(g).name.startswith(DISTRACTOR_PREFIX):
                lut[g + 1] = SEG_DISTRACTOR
        self._seg_lut = lut

    def render(self, data: mujoco.MjData, *, out: np.ndarray | None = None) -> np.ndarray:
        """The onboard camera's RGB frame (H, W, 3) uint8; a new array unless ``out`` is given."""
        self._renderer.update_scene(data, camera=CAMERA_NAME, scene_option=self._onboard)
        target = self._buf if out is None else out
        self._renderer.render(out=target)
        return target.copy() if out is None else target

    def segmentation(self, data: mujoco.MjData) -> np.ndarray:
        """Labels (H, W) uint8 of the onboard view (see ``SEG_*``)."""
        self._renderer.update_scene(data, camera=CAMERA_NAME, scene_option=self._onboard)
        self._renderer.enable_segmentation_rendering()
        try:
            seg = self._renderer.render()
        finally:
            self._renderer.disable_segmentation_rendering()
        ids = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
        return self._seg_lut[ids + 1]

    def overview(self, data: mujoco.MjData) -> np.ndarray:
        """An RGB frame from the fixed overview camera behind the field."""
        self._renderer.update_scene(data, camera=OVERVIEW_CAMERA, scene_option=self._overview)
        return self._renderer.render().copy()

    def close(self) -> None:
        """Free the GL context."""
        self._renderer.close()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
