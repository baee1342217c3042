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
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace

import numpy as np

from lfe_vision.errors import ConfigError
from lfe_vision.perception.ball import region_at_border
from lfe_vision.perception.config import PerceptionConfig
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


def whole_ball_fits(frames: Iterable[np.ndarray], config: PerceptionConfig) -> list[BallFit]:
    """The sphere fits of the balls seen whole (not touching the border) in ``frames``."""
    from lfe_vision.perception.pipeline import Perception

    perception = Perception(replace(config, ball_floor=None))
    fits = []
    for frame in frames:
        ball = perception.debug(frame).ball
        if not ball.visible or ball.fit is None or ball.fit.model != "sphere":
            continue
        if not region_at_border(ball.bbox, config.image_width, config.image_height):
            fits.append(ball.fit)
    return fits


def with_floor_prior(
    config: PerceptionConfig, frames: Iterable[np.ndarray], *, required: bool = True
) -> PerceptionConfig:
    """``config`` with the floor prior learned from its own whole balls in ``frames``.

    No labels. ConfigError without ``focal_px`` or with too few whole balls; with ``required``
    False, ``config`` unchanged in those cases instead (no prior rather than a bad one).
    """
    if config.focal_px is None:
        if not required:
            return config
        raise ConfigError("the floor prior needs focal_px (the sphere fit), got focal_px None")
    fits = whole_ball_fits(frames, config)
    if len(fits) < MIN_CALIBRATION_FITS and not required:
        return config
    floor, spread = calibrate_floor(fits, config.focal_px)
    return replace(config, ball_floor=floor, ball_floor_spread=spread)


__all__ = [
    "MIN_CALIBRATION_FITS",
    "calibrate_floor",
    "whole_ball_fits",
    "with_floor_prior",
]
