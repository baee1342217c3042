"""Ball measurement: the red blob, its outline's edge points, and a circle fitted to them.

Two fits, both to edge points only (so a ball cut by the image border keeps its true centre and
diameter, and the shaded lower half counts as long as the colour box includes it):

- ``fit_sphere`` (default, needs the focal length): the silhouette of a sphere is the set of
  image rays at a fixed angle ``alpha`` from the ray ``c`` to its centre, i.e. a circle on the
  unit sphere of ray directions. With unit rays ``d_i`` that circle is the plane
  ``d . n = 1`` (``n = c / cos(alpha)``), a linear least-squares fit. Its image is the exact
  perspective ellipse; with ``theta`` the angle of ``c`` from the optical axis::

      k     = cos^2(theta) - sin^2(alpha)
      rho   = f sin(theta) cos(theta) / k      (distance of the ellipse centre from the
                                                principal point, along c's direction)
      a     = f sin(alpha) cos(alpha) / k      (semi-axis along that direction)
      b     = f sin(alpha) / sqrt(k)           (semi-axis across it)

  and the ball's features are ``ball_pos = u`` of the ellipse centre, ``ball_size = a + b``
  (the diameter of the circle with the mean semi-axis), the ground truth's definitions.
- ``fit_circle`` (``focal_px=None``): an algebraic circle fit in the image,
  ``x^2 + y^2 + D x + E y + F = 0``; ``ball_size = 2 r``. Near the border a perspective ball is
  an ellipse up to 1.3 times longer than wide: on a ball cut by the border this fit is off by
  tens of px (p95 about 50 px on the evaluation frames, against under 1 px for the sphere).

Coordinates: centred image coordinates (u right, v up, origin at the image centre), as in
``lfe_vision.features``; edge points come in continuous pixel coordinates ``(x, y)`` and are
converted with ``u = x - W/2``, ``v = H/2 - y``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from lfe_vision.perception.config import PerceptionConfig
from lfe_vision.perception.edges import outline_points
from lfe_vision.perception.masks import CoarseGrid, classify
from lfe_vision.perception.sphere import BallFit, cone_ellipse, fit_on_floor

#: Fewest edge points a fit accepts.
MIN_FIT_POINTS = 5
#: Smallest share of ball-coloured pixels inside the fitted outline (clipped to the image) for
#: the ball to count as visible. A real ball fills its outline (0.95 and more, also under pixel
#: noise of sigma 20 and blur of 3 px); an outline fitted to a blob of noise holds about the
#: share of noise pixels that fall in the colour box by chance (under 0.2). See
#: docs/perception.md, "Pure noise".
MIN_BALL_FILL = 0.5
#: Samples per axis of the fitted outline's bounding box for the fill test.
_FILL_SAMPLES = 24
#: Roundness: a blob counts as the ball only when at least ``MIN_ROUND_SHARE`` of its outline's
#: edge points lie within ``ROUND_TOL_PX + ROUND_TOL_RATIO * radius`` of the fitted silhouette.
#: A ball's outline fits within 0.016 of its radius (rms, p95 of 200 ``clutter`` and
#: ``randomized`` frames, sim_render.presets); on a box of the ball's colour about a third of the
#: outline lies near any circle (the middles of its sides).
ROUND_TOL_PX = 1.0
ROUND_TOL_RATIO = 0.03
MIN_ROUND_SHARE = 0.6
#: An outline that is not round may be a ball merged with a box of its colour behind it: circles
#: through ``ROBUST_TRIALS`` triples of its edge points are tried, and the ball's arc is the
#: circle that holds at least ``MIN_ARC_SHARE`` of the points within the tolerance.
ROBUST_TRIALS = 200
MIN_ARC_SHARE = 0.45
#: ... and whose points form one arc of at least this many degrees: the ball's visible outline
#: is one arc, a box's sides touch any circle in short separate pieces.
MIN_ARC_DEG = 180.0
#: Blobs of the ball's colour examined, largest first, until one is round and filled.
MAX_BALL_CANDIDATES = 5


def _to_centred(points_xy: np.ndarray, width: int, height: int) -> np.ndarray:
    """(N, 2) pixel coordinates (x, y) to centred (u, v) = (x - W/2, H/2 - y)."""
    return points_xy * (1.0, -1.0) + (-0.5 * width, 0.5 * height)


def fit_circle(points_uv: np.ndarray) -> BallFit | None:
    """Algebraic circle fit to points (N, 2) in centred coordinates; None when degenerate.

    Least squares on ``u^2 + v^2 + D u + E v + F = 0``: centre ``(-D/2, -E/2)``,
    ``r = sqrt(D^2/4 + E^2/4 - F)``.
    """
    pts = np.asarray(points_uv, dtype=np.float64)
    n = len(pts)
    if n < MIN_FIT_POINTS:
        return None
    m = pts.sum(axis=0) / n  # centre the data for conditioning
    a = np.ones((n, 3))
    a[:, :2] = pts - m
    rhs = -(a[:, :2] ** 2).sum(axis=1)
    ok, sol = cv2.solve(a.T @ a, (a.T @ rhs).reshape(3, 1))  # normal equations
    if not ok:
        return None
    d, e, f = sol.ravel()
    r2 = 0.25 * (d * d + e * e) - f
    if not np.isfinite(r2) or r2 <= 0:
        return None
    uc, vc, r = -0.5 * d + m[0], -0.5 * e + m[1], math.sqrt(r2)
    res = np.sqrt(((pts - (uc, vc)) ** 2).sum(axis=1)) - r
    return BallFit(float(uc), float(vc), r, r, 0.0, n, float(np.sqrt(res @ res / n)), "circle")


def fit_sphere(points_uv: np.ndarray, focal_px: float) -> BallFit | None:
    """Perspective-exact sphere silhouette fit (see the module docstring); None when degenerate.

    Args:
        points_uv: edge points (N, 2) in centred image coordinates.
        focal_px: the camera's focal length in px.
    """
    pts = np.asarray(points_uv, dtype=np.float64)
    n = len(pts)
    if n < MIN_FIT_POINTS:
        return None
    f = float(focal_px)
    d = np.empty((n, 3))
    d[:, :2] = pts
    d[:, 2] = f
    d /= np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]  # unit rays
    # Plane d . n = 1 through the unit rays: normal equations (D^T D) n = D^T 1.
    a_mat = d.T @ d
    b_vec = d.sum(axis=0)
    ok, sol = cv2.solve(a_mat, b_vec.reshape(3, 1))
    if not ok:
        return None
    nv = sol.ravel()
    nx, ny, nz = float(nv[0]), float(nv[1]), float(nv[2])
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    if not math.isfinite(norm) or norm <= 1.0 + 1e-12 or nz <= 0:
        return None
    cos_a = 1.0 / norm
    sin_a = math.sqrt(1.0 - cos_a * cos_a)
    cos_t = nz / norm
    # rms residual: sum (d . n - 1)^2 = n^T A n - 2 n^T b + N (no pass over the points). A ray
    # delta rad off the cone has d . n - 1 ~ -delta tan(alpha); a radian near the cone's axis is
    # about f / cos^2(theta) px in the image.
    ss = max(float(nv @ a_mat @ nv) - 2.0 * float(nv @ b_vec) + n, 0.0)
    rms = math.sqrt(ss / n) * (cos_a / sin_a) * f / (cos_t * cos_t)
    return cone_ellipse(nx, ny, cos_t, cos_a, sin_a, f, n, rms, "sphere")


def fit_ball(points_uv: np.ndarray, config: PerceptionConfig) -> tuple[BallFit | None, np.ndarray]:
    """Fit with the configured model, drop points further than ``fit_trim_px``, fit again.

    Returns the fit (None when degenerate) and the boolean mask of the edge points used.
    """
    pts = np.asarray(points_uv, dtype=np.float64)
    used = np.ones(len(pts), dtype=bool)

    def fit(p: np.ndarray) -> BallFit | None:
        if config.focal_px is None:
            return fit_circle(p)
        return fit_sphere(p, config.focal_px)

    result = fit(pts)
    if result is None or config.fit_trim_px <= 0 or result.rms <= 0.5 * config.fit_trim_px:
        return result, used
    res = residuals_px(pts, result, config)
    keep = np.abs(res) <= config.fit_trim_px
    if keep.sum() >= max(MIN_FIT_POINTS, len(pts) // 2) and not keep.all():
        again = fit(pts[keep])
        if again is not None:
            return again, keep
    return result, used


def residuals_px(points_uv: np.ndarray, fit: BallFit, config: PerceptionConfig) -> np.ndarray:
    """Signed distances (px, approximately; outside positive) of points from a fitted outline."""
    pts = np.asarray(points_uv, dtype=np.float64)
    if fit.model == "circle" or config.focal_px is None:
        return np.hypot(pts[:, 0] - fit.u, pts[:, 1] - fit.v) - fit.semi_major
    # Ellipse in its own axes: (x/a)^2 + (y/b)^2 = 1; radial residual ~ (q - 1) * mean radius / 2.
    ca, sa = math.cos(fit.angle), math.sin(fit.angle)
    du, dv = pts[:, 0] - fit.u, pts[:, 1] - fit.v
    x = (du * ca + dv * sa) / fit.semi_major
    y = (-du * sa + dv * ca) / fit.semi_minor
    return (np.sqrt(x * x + y * y) - 1.0) * 0.5 * fit.size


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class BallMeasurement:
    """What the ball stage found: visibility, the fit, its edge points and the blob's area."""

    visible: bool
    fit: BallFit | None
    edge_points: np.ndarray  # (N, 2) continuous pixel coordinates (x, y) of the outline
    used: np.ndarray  # (N,) bool: points kept by the final fit
    area: float  # px^2 of the blob inside the image (estimated from the grid when large)
    bbox: tuple[int, int, int, int] | None  # x, y, w, h (full resolution) of the region
    fill: float = float("nan")  # share of ball-coloured pixels inside the fit (``ball_fill``)

    @classmethod
    def none(cls) -> BallMeasurement:
        """No ball in the frame."""
        return cls(False, None, np.empty((0, 2)), np.empty(0, dtype=bool), 0.0, None)


def largest_blob(mask: np.ndarray, max_components: int) -> np.ndarray | None:
    """The largest external contour of a uint8 mask (holes ignored), or None."""
    blobs = largest_blobs(mask, max_components, 1)
    return blobs[0] if blobs else None


def largest_blobs(mask: np.ndarray, max_components: int, k: int) -> list[np.ndarray]:
    """Up to ``k`` external contours of a uint8 mask, largest (pixel count) first."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if len(contours) <= 1:
        return list(contours)
    if len(contours) > 4 * max_components:  # a noisy frame: rank the biggest boxes only
        boxes = np.array([cv2.boundingRect(c)[2:] for c in contours])
        order = np.argsort(-(boxes[:, 0] * boxes[:, 1]))[:max_components]
        contours = [contours[i] for i in order]
    # Pixel count of a filled pixel polygon ~ area + perimeter / 2 + 1 (Pick's theorem).
    sizes = [cv2.contourArea(c) + 0.5 * cv2.arcLength(c, True) + 1.0 for c in contours]
    order = np.argsort(-np.asarray(sizes), kind="stable")[:k]
    return [contours[i] for i in order]


def round_share(points_uv: np.ndarray, fit: BallFit, config: PerceptionConfig) -> float:
    """Share of the edge points within the roundness tolerance of the fitted outline."""
    tol = ROUND_TOL_PX + ROUND_TOL_RATIO * 0.5 * fit.size
    return float(np.mean(np.abs(residuals_px(points_uv, fit, config)) <= tol))


def _longest_arc_deg(angles: np.ndarray, bins: int = 36) -> float:
    """Longest run of occupied 10-degree bins (circular) among ``angles`` (rad), in degrees."""
    occupied = np.zeros(bins, dtype=bool)
    occupied[((angles + math.pi) / (2 * math.pi) * bins).astype(int) % bins] = True
    if occupied.all():
        return 360.0
    run = best = 0
    for k in np.concatenate([occupied, occupied]):
        run = run + 1 if k else 0
        best = max(best, run)
    return 360.0 * min(best, bins) / bins


def robust_fit(
    points_uv: np.ndarray, config: PerceptionConfig
) -> tuple[BallFit | None, np.ndarray]:
    """The ball's arc in an outline that is partly something else (RANSAC over circles).

    ``ROBUST_TRIALS`` triples of edge points (a fixed seed: same points, same fit) each give a
    circle; the one with the most points within the roundness tolerance wins, and the
    configured fit is refitted on those points. None when no circle holds ``MIN_ARC_SHARE``.
    """
    pts = np.asarray(points_uv, dtype=np.float64)
    n = len(pts)
    if n < MIN_FIT_POINTS:
        return None, np.zeros(n, dtype=bool)
    tri = pts[np.random.default_rng(0).integers(0, n, (ROBUST_TRIALS, 3))]
    (ax, ay), (bx, by), (cx, cy) = (tri[:, k].T for k in range(3))
    d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    ok = np.abs(d) > 1e-9
    d = np.where(ok, d, 1.0)
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
    uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    r = np.hypot(ax - ux, ay - uy)
    span = np.ptp(pts, axis=0).max()
    ok &= (r > 2.0) & (r < span)  # no near-straight "circles" along a box's side
    res = np.abs(
        np.hypot(pts[None, :, 0] - ux[:, None], pts[None, :, 1] - uy[:, None]) - r[:, None]
    )
    inliers = res <= (ROUND_TOL_PX + ROUND_TOL_RATIO * r)[:, None]
    counts = np.where(ok, inliers.sum(axis=1), -1)
    best = int(np.argmax(counts))
    keep = inliers[best]
    angles = np.arctan2(pts[keep, 1] - uy[best], pts[keep, 0] - ux[best])
    if counts[best] < MIN_ARC_SHARE * n or _longest_arc_deg(angles) < MIN_ARC_DEG:
        return None, np.zeros(n, dtype=bool)
    fit, sub = fit_ball(pts[keep], config)
    used = keep.copy()
    used[np.flatnonzero(keep)] = sub
    return fit, used


def ball_fill(frame: np.ndarray, fit: BallFit, config: PerceptionConfig) -> float:
    """Share of ball-coloured pixels inside the fitted outline, within the image.

    Sampled on an evenly spaced grid of ``_FILL_SAMPLES`` x ``_FILL_SAMPLES`` points over the
    part of the outline's bounding box inside the image; NaN when no sample falls inside.
    """
    height, width = frame.shape[:2]
    r = fit.semi_major
    cx, cy = fit.u + 0.5 * width, 0.5 * height - fit.v  # centre in pixel coordinates
    # The grid covers the part of the outline's box inside the image (a ball cut by the
    # border is tested on its visible part).
    x_lo, x_hi = max(cx - r, 0.0), min(cx + r, width - 1e-6)
    y_lo, y_hi = max(cy - r, 0.0), min(cy + r, height - 1e-6)
    if x_lo > x_hi or y_lo > y_hi:
        return float("nan")
    gx, gy = np.meshgrid(
        np.linspace(x_lo, x_hi, _FILL_SAMPLES), np.linspace(y_lo, y_hi, _FILL_SAMPLES)
    )
    ca, sa = math.cos(fit.angle), math.sin(fit.angle)
    du, dv = gx - cx, cy - gy
    x = (du * ca + dv * sa) / fit.semi_major
    y = (-du * sa + dv * ca) / fit.semi_minor
    q = x * x + y * y
    inside = q <= 0.8  # a little inside the outline: blur and anti-aliasing
    if inside.sum() < 8:  # a thin sliver of a ball at the border: the whole outline
        inside = q <= 1.0
    if not inside.any():
        return float("nan")
    px = frame[gy[inside].astype(np.intp), gx[inside].astype(np.intp)]
    return float(np.count_nonzero(classify(px, config.ball_hsv))) / len(px)


def region_at_border(bbox: tuple[int, int, int, int], width: int, height: int) -> bool:
    """Whether a blob's full-resolution region ``(x, y, w, h)`` reaches the image border."""
    x, y, w, h = bbox
    return x <= 0 or y <= 0 or x + w >= width or y + h >= height


def measure_ball(
    frame: np.ndarray, coarse_mask: np.ndarray, grid: CoarseGrid, config: PerceptionConfig
) -> BallMeasurement:
    """Find the ball in ``frame`` from its coarse mask and fit its outline at full resolution.

    Blobs are examined largest first (up to ``MAX_BALL_CANDIDATES``); the first whose outline
    is round (``round_share``, else the ball's arc found by ``robust_fit``) and filled
    (``MIN_BALL_FILL``) is the ball, so a box or cone of the ball's colour is not taken for it.
    Returns the largest blob's measurement when none passes. Per blob: the blob on the coarse
    grid gives a region (one sample beyond the blob on every side). Its rows and columns are
    scanned at full resolution - all of them in a small region, every 2nd or 4th one in larger
    ones - and each scan line's outermost cracks are the edge points (``outline_points``).
    """
    blobs = largest_blobs(coarse_mask, config.max_components, MAX_BALL_CANDIDATES)
    if not blobs:
        return BallMeasurement.none()
    first = None
    for contour in blobs:
        m = _measure_blob(frame, coarse_mask, contour, grid, config)
        if m.visible:
            return m
        first = first or m
    return first


def _measure_blob(
    frame: np.ndarray,
    coarse_mask: np.ndarray,
    contour: np.ndarray,
    grid: CoarseGrid,
    config: PerceptionConfig,
) -> BallMeasurement:
    """Fit one blob's outline at full resolution; visible when filled and round."""
    j0, i0, bw, bh = cv2.boundingRect(contour)
    rows, cols = grid.rows, grid.cols
    nr, nc = grid.shape
    height, width = grid.height, grid.width
    x0 = int(cols[max(j0 - 1, 0)])
    x1 = int(cols[min(j0 + bw, nc - 1)]) + 1
    y0 = int(rows[max(i0 - 1, 0)])
    y1 = int(rows[min(i0 + bh, nr - 1)]) + 1
    size = max(x1 - x0, y1 - y0)
    step = 1 if size <= 32 else (2 if size <= 72 else 4)
    colour = config.ball_hsv
    if step == 1:
        scan_rows = scan_cols = classify(frame[y0:y1, x0:x1], colour)
    else:  # both scans in one colour test
        rows_px = frame[y0:y1:step, x0:x1]
        cols_px = frame[y0:y1, x0:x1:step]
        both = classify(np.concatenate([rows_px.reshape(-1, 3), cols_px.reshape(-1, 3)]), colour)
        scan_rows = both[: rows_px.shape[0] * rows_px.shape[1]].reshape(rows_px.shape[:2])
        scan_cols = both[rows_px.shape[0] * rows_px.shape[1] :].reshape(cols_px.shape[:2])
    if step == 1:
        area = float(np.count_nonzero(scan_rows))
    else:  # coarse samples of the blob, each standing for step^2 px
        area = float(cv2.countNonZero(coarse_mask[i0 : i0 + bh, j0 : j0 + bw])) * grid.step**2
    points = outline_points(scan_rows, scan_cols, x0, y0, step, width, height)
    bbox = (x0, y0, x1 - x0, y1 - y0)
    if area < config.min_ball_area or len(points) < MIN_FIT_POINTS:
        return BallMeasurement(False, None, points, np.zeros(len(points), bool), area, bbox)
    uv = _to_centred(points, width, height)
    fit, used = fit_ball(uv, config)
    if fit is None:
        return BallMeasurement(False, None, points, used, area, bbox)
    if round_share(uv, fit, config) < MIN_ROUND_SHARE:  # a box of its colour, or merged with one
        fit, used = robust_fit(uv, config)
        if fit is None or round_share(uv[used], fit, config) < MIN_ROUND_SHARE:
            return BallMeasurement(False, fit, points, used, area, bbox)
    # A blob of noise also gets an outline; a ball fills it (``MIN_BALL_FILL``).
    fill = ball_fill(frame, fit, config)
    visible = bool(np.isfinite(fill) and fill >= MIN_BALL_FILL)
    at_border = region_at_border(bbox, width, height)
    if visible and at_border and config.ball_floor is not None and fit.model == "sphere":
        # Cut by the border: the floor prior fixes the size a short arc cannot.
        on_floor = fit_on_floor(
            uv[used], fit, config.focal_px, config.ball_floor, config.ball_floor_spread
        )
        fit = on_floor or fit
    return BallMeasurement(visible, fit, points, used, area, bbox, fill)


__all__ = [
    "BallFit",
    "BallMeasurement",
    "MIN_BALL_FILL",
    "ball_fill",
    "fit_ball",
    "fit_circle",
    "fit_sphere",
    "robust_fit",
    "round_share",
    "largest_blob",
    "largest_blobs",
    "measure_ball",
    "region_at_border",
    "residuals_px",
]
