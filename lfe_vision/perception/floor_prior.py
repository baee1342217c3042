"""The ball rests on the floor: a prior on its size from where it is, for balls cut by the border.

A sphere of radius r lying on a flat floor, seen by a camera fixed at height h above it, has an
angular radius ``alpha`` with ``sin(alpha) = r / |C|`` and its centre C on the plane at height
``h - r``; so ``sin(alpha) = (r / (h - r)) (c . g)`` with ``c`` the unit ray to the centre and
``g`` the floor's downward normal in the camera frame. One vector ``m = (r / (h - r)) g``
therefore ties the ball's size to its direction: ``sin(alpha) = m . c``, whatever the camera's
tilt. The robot knows neither r, h nor the tilt; it learns ``m`` from its own fits of whole
balls (``calibrate_floor``: linear least squares, no labels), with the relative spread of that
relation (``spread``; a fixed camera gives about 0.001, a camera whose pose changes from episode
to episode much more).

A thin sliver of a ball at the image border has too short an arc to fix its size: the plain
sphere fit of a 300 px ball showing 0.5 % of itself was off by 25 px. ``sphere.fit_on_floor``
fits the cone of edge rays with the prior as one more residual, weighted by ``spread``: with a
tight prior the arc only has to give the direction, with a loose one the arc decides wherever
it can.

Poles stand on the same floor: a vertical pole of height ``H_p`` whose bottom is seen at
centred image point ``(u, v)`` is ``f H_p / Z`` px tall, with ``Z = h (f / (g . (u, v, f)))``
the depth of its bottom; so its height is one linear function ``m . (u, v, f)`` of where it
stands (``calibrate_pole_floor``, from the pipeline's own whole poles). A pole cut by the border
with none of its width in view takes its width from that height (``PerceptionConfig.
pole_floor``): without it the widest visible row stands in, and a sliver of a pole whose axis is
outside the image was placed inside it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace

import numpy as np

from lfe_vision.errors import ConfigError
from lfe_vision.perception.ball import region_at_border
from lfe_vision.perception.config import PerceptionConfig
from lfe_vision.perception.goal import PoleMeasurement
from lfe_vision.perception.sphere import BallFit, fit_cone

#: Fewest whole-ball fits ``calibrate_floor`` accepts.
MIN_CALIBRATION_FITS = 20
#: Smallest relative spread of the prior (numerical floor of a perfect calibration).
MIN_SPREAD = 1e-3


def calibrate_floor(
    fits: Iterable[BallFit], focal_px: float
) -> tuple[tuple[float, float, float], float]:
    """``m`` and its relative spread from sphere fits of whole balls (``fit_sphere``).

    ``m`` minimises ``sum (m . c_i - sin(alpha_i))^2``; the spread is the robust (MAD) standard
    deviation of the relative residuals ``(m . c_i - sin(alpha_i)) / sin(alpha_i)``. ConfigError
    with fewer than ``MIN_CALIBRATION_FITS`` fits.
    """
    cones = [fit_cone(f, focal_px) for f in fits if f.model == "sphere"]
    if len(cones) < MIN_CALIBRATION_FITS:
        raise ConfigError(
            f"the floor prior needs at least {MIN_CALIBRATION_FITS} whole balls, got {len(cones)}"
        )
    rays = np.array([c for c, _ in cones])
    sins = np.array([s for _, s in cones])
    m, *_ = np.linalg.lstsq(rays, sins, rcond=None)
    rel = (rays @ m - sins) / sins
    spread = max(1.4826 * float(np.median(np.abs(rel - np.median(rel)))), MIN_SPREAD)
    return (float(m[0]), float(m[1]), float(m[2])), spread


def calibrate_pole_floor(
    poles: Iterable[tuple[float, float, float]], focal_px: float
) -> tuple[tuple[float, float, float], float]:
    """``m`` with ``height = m . (u, v, focal_px)`` and its relative spread, from whole poles.

    ``poles``: ``(u, v, height)`` of each pole's bottom (centred px) and its height (px). Least
    squares, then once more without the poles more than 3 spreads off (a bottom hidden behind
    the ball, a top in the crossbar's shadow); the spread as in ``calibrate_floor``.
    ConfigError with fewer than ``MIN_CALIBRATION_FITS`` poles.
    """
    data = np.array(list(poles), dtype=np.float64).reshape(-1, 3)
    if len(data) < MIN_CALIBRATION_FITS:
        raise ConfigError(
            f"the pole prior needs at least {MIN_CALIBRATION_FITS} whole poles, got {len(data)}"
        )
    rays = np.column_stack([data[:, 0], data[:, 1], np.full(len(data), focal_px)])
    heights = data[:, 2]
    keep = np.ones(len(data), dtype=bool)
    for _ in range(2):
        m, *_ = np.linalg.lstsq(rays[keep], heights[keep], rcond=None)
        rel = (rays @ m - heights) / heights
        mad = float(np.median(np.abs(rel[keep] - np.median(rel[keep]))))
        spread = max(1.4826 * mad, MIN_SPREAD)
        keep = np.abs(rel - np.median(rel[keep])) <= 3.0 * spread
    return (float(m[0]), float(m[1]), float(m[2])), spread


def whole_ball_fits(frames: Iterable[np.ndarray], config: PerceptionConfig) -> list[BallFit]:
    """The sphere fits of the balls seen whole (not touching the border) in ``frames``."""
    return whole_objects(frames, config)[0]


def whole_objects(
    frames: Iterable[np.ndarray], config: PerceptionConfig
) -> tuple[list[BallFit], list[tuple[float, float, float]]]:
    """Whole balls' sphere fits and whole poles' ``(u, v, height)`` of bottom and height.

    Whole: not touching the border; a pole also upright (at least 3 widths tall), visible and
    with no ball in view below its bottom (a bottom hidden behind the ball is not where it
    stands). Measured without the priors, so a calibration never feeds on itself.
    """
    from lfe_vision.perception.pipeline import Perception

    perception = Perception(replace(config, ball_floor=None, pole_floor=None))
    W, H = config.image_width, config.image_height
    fits, poles = [], []
    for frame in frames:
        seen = perception.debug(frame)
        ball = seen.ball
        if ball.visible and ball.fit is not None and ball.fit.model == "sphere":
            if not region_at_border(ball.bbox, W, H):
                fits.append(ball.fit)
        for p in seen.goal.poles:
            if not (p.visible and p.border == 0 and 0.0 < p.y_top and p.y_bottom < H - 1):
                continue
            if p.height < 3.0 * p.width or (ball.bbox is not None and _ball_below(ball.bbox, p)):
                continue
            poles.append((p.x0 + p.k * p.y_bottom - 0.5 * W, 0.5 * H - p.y_bottom, p.height))
    return fits, poles


def _ball_below(bbox: tuple[int, int, int, int], pole: PoleMeasurement) -> bool:
    """Whether the pole's bottom ends on the ball's box (within a pole width sideways).

    Such a bottom may be hidden behind the ball, not where the pole stands.
    """
    x, y, w, h = bbox
    xb = pole.x0 + pole.k * pole.y_bottom
    return x - pole.width <= xb <= x + w + pole.width and y <= pole.y_bottom + 2.0 <= y + h + 2.0


def with_floor_prior(
    config: PerceptionConfig, frames: Iterable[np.ndarray], *, required: bool = True
) -> PerceptionConfig:
    """``config`` with the floor priors learned from its own whole balls and poles in ``frames``.

    No labels. ConfigError without ``focal_px`` or with too few whole balls or poles; with
    ``required`` False, ``config`` without the prior it cannot learn instead (no prior rather
    than a bad one).
    """
    if config.focal_px is None:
        if not required:
            return config
        raise ConfigError("the floor prior needs focal_px (the sphere fit), got focal_px None")
    fits, poles = whole_objects(frames, config)
    if len(fits) < MIN_CALIBRATION_FITS and not required:
        return config
    floor, spread = calibrate_floor(fits, config.focal_px)
    config = replace(config, ball_floor=floor, ball_floor_spread=spread)
    if len(poles) < MIN_CALIBRATION_FITS and not required:
        return config
    pole_floor, _ = calibrate_pole_floor(poles, config.focal_px)
    return replace(config, pole_floor=pole_floor)


__all__ = [
    "MIN_CALIBRATION_FITS",
    "calibrate_floor",
    "calibrate_pole_floor",
    "whole_ball_fits",
    "whole_objects",
    "with_floor_prior",
]
