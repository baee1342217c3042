"""The camera model applied to a rendered frame: motion blur, exposure, colour, noise, JPEG.

MuJoCo renders an ideal image; a real camera smears it along the image's motion while the
shutter is open, scales it by exposure and gain, tints it by its white balance, darkens the
corners (vignetting), adds signal-dependent noise and compresses it. ``SensorModel.apply`` does
this in that order on a uint8 RGB frame, drawing the noise from a seeded generator (same seed,
same bytes). The noise is Poisson-Gaussian: a pixel of value ``s``
(grey levels, after exposure) becomes ``gain * Poisson(s / gain) + Normal(0, read_noise)``, so
its variance is ``gain * s + read_noise^2``: shot noise grows with the signal, read noise does not.

Motion blur comes from the robot's own turning: with yaw rate ``w`` the image moves sideways at
about ``focal_px * w`` px/s (``SoccerSim.image_speed``), so over a shutter of ``shutter_ms``
every pixel is the mean of a horizontal segment of that length, centred on it (a box kernel,
fractional ends).
The frame is rendered at the pose of the middle of the exposure, so the ground truth of that
pose stays exact for the blurred frame. Driving straight is not blurred: its image motion is
radial and small (a point 1 m ahead at the image border moves under 1 px in 5.6 ms at 0.5 m/s,
against about 8 px for turning on the spot). A still robot's frame is not blurred at all.

The default model is the identity and draws nothing, so frames of the studio look are unchanged.
There is no lens distortion on purpose: the features are defined for a pinhole camera and the
perception's ball fit assumes one, so the model delivers rectified frames (as a real camera does
after ``cv2.undistort``) and the exact ground truth stays valid for the frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfe_vision.errors import ConfigError


@dataclass(frozen=True)
class SensorModel:
    """Camera effects on a rendered frame (module docstring); the default changes nothing."""

    exposure: float = 1.0  # multiplies the signal (exposure time x analogue gain)
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)  # per-channel gains (R, G, B)
    vignetting: float = 0.0  # relative darkening in the corners: 1 - v * (r / r_corner)^2
    shot_noise_gain: float = 0.0  # grey levels per photo-electron (0: no shot noise)
    read_noise: float = 0.0  # sigma of the signal-independent noise, grey levels
    jpeg_quality: int | None = None  # JPEG round trip at this quality (None: none)
    shutter_ms: float = 0.0  # exposure time: with the image's speed, the motion blur's length

    def __post_init__(self) -> None:
        if not 0.0 <= self.shutter_ms <= 100.0:
            raise ConfigError(f"shutter_ms must be in [0, 100], got {self.shutter_ms!r}")
        if not 0.0 < self.exposure <= 10.0:
            raise ConfigError(f"exposure must be in (0, 10], got {self.exposure!r}")
        if len(self.white_balance) != 3 or not all(0.0 < g <= 3.0 for g in self.white_balance):
            raise ConfigError(
                f"white_balance must be three gains in (0, 3], got {self.white_balance!r}"
            )
        if not 0.0 <= self.vignetting < 1.0:
            raise ConfigError(f"vignetting must be in [0, 1), got {self.vignetting!r}")
        if self.shot_noise_gain < 0 or self.read_noise < 0:
            raise ConfigError("shot_noise_gain and read_noise must be >= 0")
        q = self.jpeg_quality
        if q is not None and (not isinstance(q, int) or not 1 <= q <= 100):
            raise ConfigError(f"jpeg_quality must be an int in [1, 100] or None, got {q!r}")

    @property
    def is_identity(self) -> bool:
        """Nothing to do: the frame passes through unchanged."""
        return self == SensorModel()

    def apply(
        self, frame: np.ndarray, rng: np.random.Generator, image_speed: float = 0.0
    ) -> np.ndarray:
        """The frame as this camera would deliver it, uint8 RGB of the same shape.

        ``image_speed``: the image's sideways speed in px/s during the exposure
        (``SoccerSim.image_speed``); 0 for a still robot.
        """
        if self.is_identity:
            return frame
        x = frame.astype(np.float32)
        blur = abs(float(image_speed)) * 1e-3 * self.shutter_ms
        if blur > 0:
            x = motion_blur(x, blur)
        gains = self.exposure * np.asarray(self.white_balance, dtype=np.float32)
        if self.vignetting > 0:
            x *= _vignette(frame.shape[0], frame.shape[1], self.vignetting)[..., None] * gains
        else:
            x *= gains
        if self.shot_noise_gain > 0:
            g = self.shot_noise_gain
            x = g * rng.poisson(np.maximum(x, 0.0) / g).astype(np.float32)
        if self.read_noise > 0:
            x += rng.normal(0.0, self.read_noise, x.shape).astype(np.float32)
        out = np.clip(np.rint(x), 0, 255).astype(np.uint8)
        if self.jpeg_quality is not None and self.jpeg_quality < 100:
            out = jpeg_round_trip(out, self.jpeg_quality)
        return out


def _vignette(height: int, width: int, strength: float) -> np.ndarray:
    """Gain map 1 - strength * (r / r_corner)^2 over the image (float32)."""
    v = (np.arange(height, dtype=np.float32) + 0.5 - height / 2) / (height / 2)
    u = (np.arange(width, dtype=np.float32) + 0.5 - width / 2) / (width / 2)
    r2 = (u[None, :] ** 2 + v[:, None] ** 2) / 2.0
    return 1.0 - strength * r2


def blur_kernel(length: float) -> np.ndarray:
    """A centred box of ``length`` px (ends weighted by the fraction they cover), sum 1."""
    if length <= 1.0:
        return np.ones(1, dtype=np.float32)
    half = 0.5 * length
    n = int(np.ceil(half - 0.5))  # taps each side of the centre
    k = np.ones(2 * n + 1, dtype=np.float32)
    k[0] = k[-1] = half - (n - 0.5)  # the part of the end pixels the segment covers
    return k / k.sum()


def motion_blur(image: np.ndarray, length: float) -> np.ndarray:
    """``image`` (H, W, C) float32 smeared horizontally over ``length`` px, centred."""
    import cv2

    k = blur_kernel(length)
    if len(k) == 1:
        return image
    return cv2.filter2D(image, -1, k[None, :], borderType=cv2.BORDER_REPLICATE)


def jpeg_round_trip(frame: np.ndarray, quality: int) -> np.ndarray:
    """Encode an RGB frame as JPEG at ``quality`` and decode it again (deterministic)."""
    import cv2

    ok, buf = cv2.imencode(".jpg", frame[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV always encodes a uint8 image
        raise ConfigError("JPEG encoding failed")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1].copy()


__all__ = ["SensorModel", "blur_kernel", "jpeg_round_trip", "motion_blur"]
