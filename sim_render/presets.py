"""Appearance presets: how the scene looks (textures, lights, distractors, clutter, camera).

An ``AppearancePreset`` describes everything about a look that is not geometry: floor and wall
textures, mowing stripes, the lights, shadows, distractor objects of the ball's and the goal's
colours, background clutter, per-episode camera pose and field-of-view jitter, and the camera
model applied to the rendered frame (``sim_render.sensor.SensorModel``). The scene builder
(``sim_render.scene.scene_xml``) turns the fixed part into MJCF; ``AppearanceRig`` draws the
per-episode part (distractor positions, light directions and colours, floor texture, camera
jitter, sensor settings) from a seeded generator and writes it into the compiled model in place,
so nothing is recompiled between episodes.

Presets (``preset(name)``, ``PRESET_NAMES``):

- ``studio``: today's flat-shaded look, the default. It builds the very same MJCF as before and
  draws nothing from any generator, so existing frames and datasets stay byte-identical.
- ``field``: an indoor pitch: grass-like noise texture with mowing stripes, panelled walls,
  stands and people-sized shapes behind the field, a key light with cast shadows and a fill
  light, a mild camera model (shot and read noise, vignetting, JPEG quality 90).
- ``dim``: low light (light 0.22, ambient 0.12) and high gain (x 2.6) with Poisson-Gaussian noise.
- ``sun``: one low hard light with shadows and bright specular highlights, warm white balance.
- ``clutter``: studio light with distractors in view: orange, pink and dark red objects (near the
  ball's colour) and a dark blue robot-sized box and bag (near the goal's), placed per episode
  around the field, plus background clutter.
- ``randomized``: every factor drawn per episode from the ranges in ``RANDOM_RANGES``
  (robosuite's DomainRandomizationWrapper style): floor texture, light direction, colour
  temperature, intensity, shadows, ambient, distractor positions, camera pose and fovy, and the
  camera model's exposure, noise, vignetting, white balance and JPEG quality, and the
  shutter time that gives motion blur while the robot turns (``sim_render.sensor``).

Ground truth stays exact under every preset: features come from the geometry of the (jittered)
camera, and segmentation from the renderer, with distractors as their own label
(``sim_render.render.SEG_DISTRACTOR``). The camera model has no lens distortion: the
perception's sphere fit assumes a pinhole camera, so the simulated camera delivers rectified
frames (as a real one does after ``cv2.undistort``) and ground truth and frame agree exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lfe_vision.errors import ConfigError
from sim_render.sensor import SensorModel

RGB = tuple[float, float, float]
FLOOR_TEXTURES = ("none", "grass", "carpet")
DISTRACTOR_SHAPES = ("box", "cylinder", "capsule")
#: Geoms whose names start with this are labelled ``SEG_DISTRACTOR`` in the segmentation.
DISTRACTOR_PREFIX = "distractor_"


@dataclass(frozen=True)
class LightSpec:
    """One light: direction (and position), colour and strength, shadows."""

    dir: tuple[float, float, float] = (0.3, 0.2, -1.0)
    pos: tuple[float, float, float] = (0.0, 0.0, 5.0)
    diffuse: RGB = (0.7, 0.7, 0.7)
    specular: RGB = (0.0, 0.0, 0.0)
    directional: bool = True
    castshadow: bool = False


@dataclass(frozen=True)
class Distractor:
    """A visual-only object (no collisions) of a colour close to the ball's or the goal's.

    ``size`` is MuJoCo's half-sizes for its shape (box: x, y, z; cylinder/capsule: radius,
    half-length, unused). It stands on the floor, placed per episode outside the field.
    """

    name: str
    shape: str
    size: tuple[float, float, float]
    rgb: RGB

    def __post_init__(self) -> None:
        if self.shape not in DISTRACTOR_SHAPES:
            raise ConfigError(
                f"distractor shape must be one of {DISTRACTOR_SHAPES}, got {self.shape!r}"
            )

    @property
    def half_height(self) -> float:
        """Half of its height above the floor."""
        if self.shape == "box":
            return self.size[2]
        if self.shape == "capsule":
            return self.size[1] + self.size[0]
        return self.size[1]


#: Objects near the ball's colour (orange, pink, dark red) and the goal's (dark blue).
DISTRACTORS: tuple[Distractor, ...] = (
    Distractor("orange_cone", "cylinder", (0.07, 0.12, 0.0), (0.95, 0.38, 0.05)),
    Distractor("pink_bag", "box", (0.16, 0.10, 0.09), (0.95, 0.35, 0.55)),
    Distractor("darkred_box", "box", (0.12, 0.12, 0.12), (0.45, 0.04, 0.04)),
    Distractor("darkblue_robot", "box", (0.14, 0.12, 0.08), (0.05, 0.08, 0.40)),
    Distractor("darkblue_bag", "capsule", (0.08, 0.10, 0.0), (0.06, 0.10, 0.45)),
)


@dataclass(frozen=True)
class CameraJitter:
    """Per-episode camera pose and field-of-view jitter: uniform in +- each value."""

    tilt_deg: float = 0.0
    height_m: float = 0.0
    fovy_deg: float = 0.0

    @property
    def active(self) -> bool:
        """Any jitter at all."""
        return bool(self.tilt_deg or self.height_m or self.fovy_deg)


@dataclass(frozen=True)
class AppearancePreset:
    """A named look of the scene (see the module docstring); ``studio`` is the default."""

    name: str = "studio"
    floor_texture: str = "none"
    stripes: int = 0  # mowing stripes across the field (0: none)
    wall_rgb: RGB = (0.62, 0.64, 0.66)
    lights: tuple[LightSpec, ...] = ()  # empty: the scene's own light (SceneConfig)
    ambient: float | None = None  # headlight ambient; None: SceneConfig.ambient
    shadows: bool = False
    material_specular: float | None = None  # ball and goal specular; None: the scene's 0.1
    distractors: tuple[Distractor, ...] = ()
    clutter: int = 0  # background boxes and people-sized shapes behind the field
    camera: CameraJitter = field(default_factory=CameraJitter)
    sensor: SensorModel = field(default_factory=SensorModel)
    randomized: bool = False  # draw every factor per episode from RANDOM_RANGES

    def __post_init__(self) -> None:
        if self.floor_texture not in FLOOR_TEXTURES:
            raise ConfigError(
                f"floor_texture must be one of {FLOOR_TEXTURES}, got {self.floor_texture!r}"
            )
        if not isinstance(self.stripes, int) or not 0 <= self.stripes <= 40:
            raise ConfigError(f"stripes must be an int in [0, 40], got {self.stripes!r}")
        if not isinstance(self.clutter, int) or not 0 <= self.clutter <= 40:
            raise ConfigError(f"clutter must be an int in [0, 40], got {self.clutter!r}")
        if len(self.lights) > 4:
            raise ConfigError(f"at most 4 lights, got {len(self.lights)}")

    @property
    def is_studio(self) -> bool:
        """The scene's own look: nothing to build, draw or apply."""
        return self == STUDIO

    @property
    def varies(self) -> bool:
        """Whether anything is drawn per episode."""
        return self.randomized or bool(self.distractors) or self.camera.active


#: Ranges ``randomized`` draws from, per episode (uniform unless said otherwise).
RANDOM_RANGES: dict[str, Any] = {
    "floor_texture": FLOOR_TEXTURES,  # one of, equally likely
    "light_elevation_deg": (30.0, 85.0),
    "light_azimuth_deg": (-180.0, 180.0),
    "light_intensity": (0.35, 1.0),
    "colour_temperature_k": (3000.0, 8000.0),
    "shadow_probability": 0.5,
    "fill_light_intensity": (0.0, 0.35),
    "ambient": (0.15, 0.45),
    "camera_tilt_deg": 2.0,  # +-
    "camera_height_m": 0.01,  # +-
    "camera_fovy_deg": 1.0,  # +-
    "exposure": (0.7, 1.4),
    # The shutter is open longer the more exposure is needed (2.8-5.6 ms): motion blur.
    "shutter_ms_per_exposure": 4.0,
    "read_noise": (0.0, 4.0),
    "shot_noise_gain": (0.0, 1.0),
    "vignetting": (0.0, 0.35),
    "white_balance": 0.08,  # +- per red and blue channel
    "jpeg_quality": (60, 100),  # 100: no JPEG
}


def temperature_rgb(kelvin: float) -> RGB:
    """Normalised RGB of a black body at ``kelvin`` (Tanner Helland's fit; max channel 1)."""
    t = kelvin / 100.0
    r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    g = (
        99.4708025861 * math.log(t) - 161.1195681661
        if t <= 66
        else 288.1221695283 * (t - 60) ** -0.0755148492
    )
    if t >= 66:
        b = 255.0
    elif t <= 19:
        b = 0.0
    else:
        b = 138.5177312231 * math.log(t - 10) - 305.0447927307
    rgb = np.clip([r, g, b], 1.0, 255.0)
    return tuple(float(c) for c in rgb / rgb.max())  # type: ignore[return-value]


STUDIO = AppearancePreset()

_FIELD = AppearancePreset(
    name="field",
    floor_texture="grass",
    stripes=10,
    wall_rgb=(0.50, 0.52, 0.56),
    lights=(
        LightSpec(
            dir=(0.35, 0.25, -1.0),
            pos=(-1.0, -1.0, 5.0),
            diffuse=(0.62, 0.62, 0.60),
            castshadow=True,
        ),
        LightSpec(dir=(-0.3, -0.2, -1.0), pos=(2.0, 1.5, 3.0), diffuse=(0.18, 0.18, 0.20)),
    ),
    ambient=0.30,
    shadows=True,
    clutter=12,
    sensor=SensorModel(read_noise=1.5, shot_noise_gain=0.3, vignetting=0.15, jpeg_quality=90),
)

_DIM = AppearancePreset(
    name="dim",
    floor_texture="carpet",
    lights=(LightSpec(diffuse=(0.22, 0.22, 0.22)),),
    ambient=0.12,
    sensor=SensorModel(exposure=2.6, read_noise=2.0, shot_noise_gain=1.5, vignetting=0.2),
)

_SUN = AppearancePreset(
    name="sun",
    floor_texture="grass",
    lights=(
        LightSpec(
            dir=(0.8, 0.45, -0.45),
            pos=(-4.0, -2.0, 3.0),
            diffuse=(1.0, 0.92, 0.78),
            specular=(0.6, 0.6, 0.55),
            castshadow=True,
        ),
    ),
    ambient=0.22,
    shadows=True,
    material_specular=0.5,
    sensor=SensorModel(white_balance=(1.10, 1.0, 0.86), read_noise=1.0, shot_noise_gain=0.2),
)

_CLUTTER = AppearancePreset(name="clutter", distractors=DISTRACTORS, clutter=12)

_RANDOMIZED = AppearancePreset(
    name="randomized",
    floor_texture="grass",
    stripes=10,
    lights=(LightSpec(castshadow=True), LightSpec(dir=(-0.3, -0.2, -1.0), diffuse=(0.2, 0.2, 0.2))),
    shadows=True,
    distractors=DISTRACTORS,
    clutter=12,
    camera=CameraJitter(
        RANDOM_RANGES["camera_tilt_deg"],
        RANDOM_RANGES["camera_height_m"],
        RANDOM_RANGES["camera_fovy_deg"],
    ),
    randomized=True,
)

PRESETS: dict[str, AppearancePreset] = {
    p.name: p for p in (STUDIO, _FIELD, _DIM, _SUN, _CLUTTER, _RANDOMIZED)
}
PRESET_NAMES = tuple(PRESETS)


def preset(name: str | AppearancePreset | None) -> AppearancePreset:
    """The preset called ``name`` (None: studio); a preset passes through.

    Raises:
        ConfigError: an unknown name, naming the known ones.
    """
    if name is None:
        return STUDIO
    if isinstance(name, AppearancePreset):
        return name
    if name not in PRESETS:
        raise ConfigError(f"unknown appearance {name!r}; choose one of {', '.join(PRESET_NAMES)}")
    return PRESETS[name]


__all__ = [
    "AppearancePreset",
    "CameraJitter",
    "DISTRACTORS",
    "DISTRACTOR_PREFIX",
    "Distractor",
    "LightSpec",
    "PRESETS",
    "PRESET_NAMES",
    "RANDOM_RANGES",
    "STUDIO",
    "preset",
    "temperature_rgb",
]
