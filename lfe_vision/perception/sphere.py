"""The sphere's silhouette: the fitted outline, its cone of rays, and the fit with the floor prior.

``BallFit`` is what every ball fit returns; ``cone_ellipse`` images the cone of rays at angle
``alpha`` round the ray to the sphere's centre (``ball.fit_sphere``'s last step), ``fit_cone``
inverts it, and ``fit_on_floor`` refits the edge rays of a ball cut by the border with the floor
prior (``lfe_vision.perception.floor_prior``, which learns the prior).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Edge points' noise (px) against which the floor prior is weighed.
EDGE_SIGMA_PX = 0.5


@dataclass(frozen=True)
class BallFit:
    """A fitted ball outline in centred image coordinates.

    ``u, v``: centre of the silhouette ellipse; ``semi_major``, ``semi_minor``: its semi-axes
    (equal for the circle fit); ``angle``: direction of the major axis (rad, from +u towards +v);
    ``rms``: rms distance (px, approximately) of the used edge points from the fit.
    """

    u: float
    v: float
    semi_major: float
    semi_minor: float
    angle: float
    n_points: int
    rms: float
    model: str

    @property
    def size(self) -> float:
        """``ball_size``: ``semi_major + semi_minor``."""
        return self.semi_major + self.semi_minor


def cone_ellipse(
    nx: float,
    ny: float,
    cos_t: float,
    cos_a: float,
    sin_a: float,
    f: float,
    n: int,
    rms: float,
    model: str,
) -> BallFit | None:
    """The image ellipse of the cone of rays at angle ``alpha`` round the ray to the centre.

    ``(nx, ny)``: the centre ray's direction across the optical axis (any scale), ``cos_t``:
    the cosine of its angle ``theta`` from the axis; None when the cone reaches behind the camera.
    """
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    k = cos_t * cos_t - sin_a * sin_a  # > 0: the whole cone is in front of the camera
    if k <= 1e-9:
        return None
    rho = f * sin_t * cos_t / k
    a = f * sin_a * cos_a / k
    b = f * sin_a / math.sqrt(k)
    phi = math.atan2(ny, nx) if sin_t > 1e-12 else 0.0
    return BallFit(rho * math.cos(phi), rho * math.sin(phi), a, b, phi, n, rms, model)


def fit_cone(fit: BallFit, focal_px: float) -> tuple[np.ndarray, float]:
    """The unit ray to the sphere's centre and ``sin(alpha)`` of a ``fit_sphere`` fit.

    The inverse of ``cone_ellipse``: ``tan(alpha) = b^2 / (f a)``, ``sqrt(k) = cos(alpha) b / a``
    and ``cos^2(theta) = k + sin^2(alpha)``; the ray points along the major axis's direction.
    """
    a, b, f = fit.semi_major, fit.semi_minor, float(focal_px)
    alpha = math.atan2(b * b, f * a)
    sin_a, cos_a = math.sin(alpha), math.cos(alpha)
    k = (cos_a * b / a) ** 2
    cos_t = math.sqrt(min(1.0, k + sin_a * sin_a))
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    ray = np.array([sin_t * math.cos(fit.angle), sin_t * math.sin(fit.angle), cos_t])
    return ray, sin_a


def fit_on_floor(
    points_uv: np.ndarray,
    start: BallFit,
    focal_px: float,
    floor: tuple[float, float, float],
    spread: float,
) -> BallFit | None:
    """The sphere fit of ``points_uv`` with the floor prior; None when it does not converge.

    Unknowns: the ray ``(u / f, v / f, 1)`` to the centre and ``sin(alpha)``, from ``start``
    (a ``fit_sphere`` fit of the same points). Residuals: each edge ray's angle from the cone,
    in px over ``EDGE_SIGMA_PX``, and ``(sin(alpha) - m . c) / (spread m . c)``.
    """
    from scipy.optimize import least_squares

    f = float(focal_px)
    m = np.asarray(floor, dtype=np.float64)
    pts = np.asarray(points_uv, dtype=np.float64)
    d = np.column_stack([pts / f, np.ones(len(pts))])
    d /= np.linalg.norm(d, axis=1)[:, None]
    ray0, sin0 = fit_cone(start, f)
    if ray0[2] <= 0:
        return None
    edge_w = f / EDGE_SIGMA_PX

    def unit(x: np.ndarray) -> tuple[np.ndarray, float]:
        c = np.array([x[0], x[1], 1.0])  # the centre ray in tangent coordinates (u/f, v/f)
        norm = float(np.linalg.norm(c))
        return c / norm, norm

    def residuals(x: np.ndarray) -> np.ndarray:
        c, _ = unit(x)
        prior = max(float(c @ m), 1e-6)
        sin_a = min(max(x[2], 1e-6), 0.999)
        edges = (np.arccos(np.clip(d @ c, -1.0, 1.0)) - math.asin(sin_a)) * edge_w
        return np.append(edges, (sin_a - prior) / (spread * prior))

    def jacobian(x: np.ndarray) -> np.ndarray:
        c, norm = unit(x)
        dc = (np.eye(3)[:2] - np.outer(c[:2], c)) / norm  # d c / d (x, y), rows
        g = np.clip(d @ c, -1.0 + 1e-12, 1.0 - 1e-12)
        prior = max(float(c @ m), 1e-6)
        sin_a = min(max(x[2], 1e-6), 0.999)
        jac = np.empty((len(d) + 1, 3))
        jac[:-1, :2] = -(d @ dc.T) / np.sqrt(1.0 - g * g)[:, None] * edge_w
        jac[:-1, 2] = -edge_w / math.sqrt(1.0 - sin_a * sin_a)
        jac[-1, :2] = -sin_a / (spread * prior * prior) * (dc @ m)
        jac[-1, 2] = 1.0 / (spread * prior)
        return jac

    x0 = np.array([ray0[0] / ray0[2], ray0[1] / ray0[2], sin0])
    try:
        sol = least_squares(residuals, x0, jac=jacobian, method="lm")
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not sol.success or not np.all(np.isfinite(sol.x)) or not 0 < sol.x[2] < 1:
        return None
    (c, _), sin_a = unit(sol.x), float(sol.x[2])
    rms = float(np.sqrt(np.mean(sol.fun[:-1] ** 2))) * EDGE_SIGMA_PX
    return cone_ellipse(
        float(c[0]), float(c[1]), float(c[2]), math.sqrt(1.0 - sin_a * sin_a), sin_a, f,
        len(pts), rms, "floor",
    )  # fmt: skip


__all__ = ["BallFit", "EDGE_SIGMA_PX", "cone_ellipse", "fit_cone", "fit_on_floor"]
