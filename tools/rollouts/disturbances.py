"""The paper's disturbances as configuration: latency, motor lag, execution noise, and image faults.

The paper (Section 4) names delay (33 ms of image processing, one action period) and the
uncertainty of action execution (about 100 ms for the motors to settle) as the two major sources
of instability; Section 3.1 asks for a state space robust to "sensor noise, delay, and
uncertainty of action execution". ``Disturbances`` gathers all of them in one frozen, validated
record with a strength per disturbance:

Simulator level (mapped onto ``SceneConfig`` by ``scene``, via ``dataclasses.replace``):

- ``sensor_delay``: frames of latency between the world and the frame the robot acts on;
- ``motor_lag``: first-order time constant of the wheel speeds, s;
- ``wheel_speed_noise``: relative sigma of each wheel's speed, redrawn every period;
- ``command_drop_prob``: probability that a period keeps the previous command;
- ``light_scale``: factor on the scene's light and ambient intensity (1 = the scene's own).

Frame level (applied by ``FrameDisturber`` to each rendered frame, in the physical order: the
robot's body in front of the lens, the camera's white balance, the optics, the sensor, the link):

- ``body_rows``: the robot's own front, seen at the bottom of the image: the lowest
  ``body_rows`` rows show the chassis. The onboard camera does not draw the robot's body (it
  would cover ``chassis_rows(config)`` = 108 rows of the default scene); its front-top edge is a
  line parallel to the image rows (the camera has no roll and the edge runs across the robot),
  so the body is exactly a band of rows, and, being nearer than anything in front of the robot,
  it hides a close ball's lower part. ``body_rows = chassis_rows(config)`` is what a camera
  would see of the modelled chassis (tested against a MuJoCo render of it); smaller values are
  a lower front bumper;
- ``colour_shift``: a white-balance error, gains ``(1 + s, 1, 1 - s)`` on (R, G, B) (warm light
  for s > 0, cool for s < 0);
- ``blur``: Gaussian blur of ``blur`` px sigma (defocus);
- ``pixel_noise``: Gaussian noise of ``pixel_noise`` grey levels sigma, rounded and clipped;
- ``frame_drop_prob``: probability that a frame is lost: black (``drop_mode="black"``) or the
  previous frame again (``"repeat"``, a stale frame from the grabber).

``DEFAULT`` is the paper's real robot: 33 ms delay (one frame), 100 ms motor lag, mild noise
(5 % wheel speed noise, 2 % dropped commands, pixel noise sigma 2). ``CLEAN`` has none.

Everything is seeded: the same ``Disturbances`` and generator give the same frames.

Example::

    d = Disturbances(sensor_delay=2, pixel_noise=5.0)
    cfg = d.scene(SceneConfig())                       # delay and lag in the simulator
    disturb = FrameDisturber(d)                         # one per episode (it has memory)
    frame = disturb.apply(renderer.render(sim.data), rng)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from lfe_vision.errors import ConfigError, check_keys
from sim_render.config import SceneConfig

#: Colour of the robot's body painted by ``body_rows`` (the chassis material as lit, 8-bit RGB).
BODY_RGB = (97, 97, 106)
DROP_MODES = ("black", "repeat")


def _number(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok:
        ok = (lo < value if lo_open else lo <= value) and value <= hi
    if not ok:
        left = "(" if lo_open else "["
        raise ConfigError(f"{name} must be a number in {left}{lo}, {hi}], got {value!r}")


@dataclass(frozen=True)
class Disturbances:
    """Every disturbance with its strength (see the module docstring); zero = off."""

    # Simulator level.
    sensor_delay: int = 0  # frames
    motor_lag: float = 0.1  # s (the scene's default; 0 = instant)
    wheel_speed_noise: float = 0.0  # relative sigma
    command_drop_prob: float = 0.0
    light_scale: float = 1.0
    # Frame level.
    body_rows: int = 0  # px rows at the image bottom
    colour_shift: float = 0.0  # R gain 1 + s, B gain 1 - s
    blur: float = 0.0  # px sigma
    pixel_noise: float = 0.0  # grey levels sigma
    frame_drop_prob: float = 0.0
    drop_mode: str = "black"

    def __post_init__(self) -> None:
        if (
            not isinstance(self.sensor_delay, int)
            or isinstance(self.sensor_delay, bool)
            or not 0 <= self.sensor_delay <= 30
        ):
            raise ConfigError(
                f"sensor_delay must be an int in [0, 30] frames, got {self.sensor_delay!r}"
            )
        _number("motor_lag", self.motor_lag, 0.0, 2.0)
        _number("wheel_speed_noise", self.wheel_speed_noise, 0.0, 2.0)
        _number("command_drop_prob", self.command_drop_prob, 0.0, 0.99)
        _number("light_scale", self.light_scale, 0.0, 3.0, lo_open=True)
        if (
            not isinstance(self.body_rows, int)
            or isinstance(self.body_rows, bool)
            or not 0 <= self.body_rows <= 10_000
        ):
            raise ConfigError(f"body_rows must be an int >= 0, got {self.body_rows!r}")
        _number("colour_shift", self.colour_shift, -1.0, 1.0)
        _number("blur", self.blur, 0.0, 10.0)  # 10 px: ~25 ms a frame; beyond, nothing is left
        _number("pixel_noise", self.pixel_noise, 0.0, 255.0)
        _number("frame_drop_prob", self.frame_drop_prob, 0.0, 1.0)
        if self.drop_mode not in DROP_MODES:
            raise ConfigError(f"drop_mode must be one of {DROP_MODES}, got {self.drop_mode!r}")

    # -- the two halves -------------------------------------------------------------------
    def scene(self, base: SceneConfig | None = None) -> SceneConfig:
        """``base`` (default scene when None) with the simulator-level disturbances set."""
        base = base or SceneConfig()
        if self.body_rows > base.image_height:
            raise ConfigError(
                f"body_rows ({self.body_rows}) must not exceed image_height ({base.image_height})"
            )
        return dataclasses.replace(
            base,
            sensor_delay=self.sensor_delay,
            motor_lag=float(self.motor_lag),
            wheel_speed_noise=float(self.wheel_speed_noise),
            command_drop_prob=float(self.command_drop_prob),
            light_intensity=base.light_intensity * self.light_scale,
            ambient=base.ambient * self.light_scale,
        )

    @property
    def affects_frames(self) -> bool:
        """True when ``FrameDisturber`` would change a frame."""
        return bool(
            self.body_rows
            or self.colour_shift
            or self.blur
            or self.pixel_noise
            or self.frame_drop_prob
        )

    # -- files ----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain dict of the fields (JSON-friendly)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Disturbances:
        """Build from a dict, naming any unknown key."""
        check_keys(values, (f.name for f in dataclasses.fields(cls)), what="Disturbances")
        return cls(**values)


CLEAN = Disturbances()
#: The paper's real robot: one frame (33 ms) of delay, 100 ms motor lag, mild noise.
DEFAULT = Disturbances(
    sensor_delay=1, motor_lag=0.1, wheel_speed_noise=0.05, command_drop_prob=0.02, pixel_noise=2.0
)


def chassis_rows(config: SceneConfig | None = None) -> int:
    """Image rows the robot's chassis would cover at the bottom of the onboard frame.

    The chassis top's front edge lies ``camera_setback`` ahead of the camera and
    ``dz = camera_height - (0.02 + robot_height)`` below it (0.02 m ground clearance, as in
    ``sim_render.scene``); seen at ``a = atan(dz / setback) - tilt`` below the optical axis, it
    images at ``v = -f tan(a)`` with ``f = 0.5 H / tan(fovy / 2)``, i.e. the rows from
    ``H/2 + f tan(a)`` to the bottom.
    """
    c = config or SceneConfig()
    dz = c.camera_height - (0.02 + c.robot_height)
    if dz <= 0 or c.camera_setback <= 0:
        return 0  # camera at or below the body's top, or at its front: the body is out of view
    below = math.atan2(dz, c.camera_setback) - math.radians(c.camera_tilt_deg)
    f = 0.5 * c.image_height / math.tan(math.radians(c.camera_fovy_deg) / 2)
    edge = 0.5 * c.image_height + f * math.tan(below)  # image y (down) of the edge
    return int(np.clip(round(c.image_height - edge), 0, c.image_height))


class FrameDisturber:
    """Applies the frame-level disturbances of one ``Disturbances`` to a stream of frames.

    One instance per episode: a ``"repeat"`` drop needs the previous frame. Pixel noise is drawn
    from a bank of pre-rounded Gaussian samples (two frames' worth, drawn once) read from a
    random offset each frame: every pixel's noise is exactly ``N(0, sigma^2)`` rounded, at a
    fraction of the cost of drawing 737,280 normals per frame (11 ms; the render takes 3).
    """

    def __init__(self, disturbances: Disturbances | None = None) -> None:
        self.disturbances = disturbances or CLEAN
        self._previous: np.ndarray | None = None
        self._bank: np.ndarray | None = None

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> FrameDisturber:
        """A disturber for ``Disturbances.to_dict()`` values (the episodes' frame hook)."""
        return cls(Disturbances.from_dict(values))

    def reset(self) -> None:
        """Forget the previous frame (a new episode)."""
        self._previous = None

    def __call__(self, frame: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Same as ``apply`` (so an instance is a frame hook)."""
        return self.apply(frame, rng)

    def apply(self, frame: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The disturbed copy of an (H, W, 3) uint8 frame; the input is left unchanged."""
        import cv2

        d = self.disturbances
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ConfigError(
                f"expected an (H, W, 3) uint8 frame, got {frame.dtype} {tuple(frame.shape)}"
            )
        out = frame
        if d.body_rows:
            out = out.copy()
            out[max(0, out.shape[0] - d.body_rows) :] = BODY_RGB
        if d.colour_shift:
            gains = np.array([1 + d.colour_shift, 1.0, 1 - d.colour_shift], dtype=np.float32)
            out = np.clip(np.rint(out * gains), 0, 255).astype(np.uint8)
        if d.blur > 0:
            out = cv2.GaussianBlur(out, (0, 0), d.blur, borderType=cv2.BORDER_REPLICATE)
        if d.pixel_noise > 0:
            out = self._noise(out, rng)
        # The drop is decided last and from its own draw, so it does not shift the noise stream
        # of frames that arrive.
        if d.frame_drop_prob > 0 and rng.random() < d.frame_drop_prob:
            if d.drop_mode == "black" or self._previous is None:
                out = np.zeros_like(frame)
            else:
                out = self._previous
        if out is frame:
            out = frame.copy()
        self._previous = out
        return out

    def _noise(self, frame: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        n = frame.size
        if self._bank is None or self._bank.size < 2 * n:
            normal = rng.standard_normal(2 * n, dtype=np.float32) * self.disturbances.pixel_noise
            self._bank = np.rint(normal).astype(np.int16)
        start = int(rng.integers(0, self._bank.size - n + 1))
        noisy = frame.reshape(-1).astype(np.int16) + self._bank[start : start + n]
        return np.clip(noisy, 0, 255).astype(np.uint8).reshape(frame.shape)


__all__ = ["CLEAN", "DEFAULT", "Disturbances", "FrameDisturber", "chassis_rows"]


@dataclass(frozen=True)
class Sweep:
    """One disturbance swept over strengths: ``field`` of ``Disturbances`` set to each value."""

    name: str
    field: str
    strengths: tuple[float, ...]
    quick: tuple[float, ...]  # the few strengths of a ``--quick`` run
    label: str  # axis label, with the unit

    def __post_init__(self) -> None:
        if self.field not in {f.name for f in dataclasses.fields(Disturbances)}:
            raise ConfigError(f"sweep {self.name!r}: unknown Disturbances field {self.field!r}")
        if not self.strengths:
            raise ConfigError(f"sweep {self.name!r}: no strengths")

    def at(self, base: Disturbances, strength: float) -> Disturbances:
        """``base`` with this disturbance at ``strength`` (validated)."""
        kind = type(getattr(CLEAN, self.field))
        value = kind(strength)
        if kind is int and value != strength:
            raise ConfigError(f"{self.field} takes whole numbers, got {strength!r}")
        return dataclasses.replace(base, **{self.field: value})


_CHASSIS = chassis_rows()

#: The default sweeps (about the paper's real robot, ``DEFAULT``); strengths include the
#: default level's own value so each sweep passes through the ``DEFAULT`` cell.
SWEEPS: dict[str, Sweep] = {
    s.name: s
    for s in (
        Sweep(
            "sensor_delay", "sensor_delay", (0, 1, 2, 4), (0, 4), "sensor delay (frames of 33 ms)"
        ),
        Sweep(
            "motor_lag",
            "motor_lag",
            (0.0, 0.1, 0.2, 0.3),
            (0.0, 0.3),
            "motor lag time constant (s)",
        ),
        Sweep(
            "wheel_noise",
            "wheel_speed_noise",
            (0.05, 0.15, 0.3),
            (0.0, 0.3),
            "wheel speed noise (relative sigma)",
        ),
        Sweep(
            "command_drop",
            "command_drop_prob",
            (0.02, 0.1, 0.3),
            (0.0, 0.3),
            "dropped commands (probability per period)",
        ),
        Sweep(
            "pixel_noise",
            "pixel_noise",
            (2.0, 8.0, 20.0),
            (0.0, 20.0),
            "pixel noise (grey levels sigma)",
        ),
        Sweep("blur", "blur", (0.0, 1.5, 3.0), (0.0, 3.0), "Gaussian blur (px sigma)"),
        Sweep(
            "light",
            "light_scale",
            (0.5, 1.0, 1.5),
            (0.4, 1.5),
            "light intensity (x scene default)",
        ),
        Sweep(
            "colour_shift",
            "colour_shift",
            (0.0, 0.15, 0.3),
            (0.0, 0.3),
            "white-balance shift s (R x (1+s), B x (1-s))",
        ),
        Sweep(
            "frame_drop",
            "frame_drop_prob",
            (0.0, 0.1, 0.3),
            (0.0, 0.3),
            "black frames (probability)",
        ),
        Sweep(
            "occlusion",
            "body_rows",
            (0, _CHASSIS // 2, _CHASSIS),
            (0, _CHASSIS),
            f"robot body in view (rows; {_CHASSIS} = the modelled chassis)",
        ),
    )
}

__all__ += ["SWEEPS", "Sweep"]
