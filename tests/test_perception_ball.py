import math

import numpy as np
import pytest

from lfe_vision.perception.ball import fit_circle, fit_sphere, measure_ball
from lfe_vision.perception.config import PerceptionConfig
from lfe_vision.perception.masks import CoarseGrid, coarse_masks

H, W = 480, 512
GREEN = (77, 133, 77)
RED = (220, 20, 15)
DARK_RED = (60, 6, 5)


def disc_frame(cx, cy, r, *, shaded=False):
    """A green frame with a red disc: pixel (row, col) is red when its centre is inside."""
    yy, xx = np.mgrid[0:H, 0:W] + 0.5
    inside = (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
    frame = np.full((H, W, 3), GREEN, dtype=np.uint8)
    frame[inside] = RED
    if shaded:  # the lower half of a lit ball is dark red
        frame[inside & (yy > cy)] = DARK_RED
    return frame


def ellipse_frame(u, v, a, b, axis):
    """Frame with the pixels inside an ellipse (centred coords, major axis direction ``axis``)."""
    yy, xx = np.mgrid[0:H, 0:W] + 0.5
    du, dv = xx - W / 2 - u, H / 2 - yy - v
    p = du * axis[0] + dv * axis[1]
    q = -du * axis[1] + dv * axis[0]
    frame = np.full((H, W, 3), GREEN, dtype=np.uint8)
    frame[(p / a) ** 2 + (q / b) ** 2 <= 1.0] = RED
    return frame


def measure(frame, cfg):
    g = CoarseGrid.make(H, W, cfg.grid_step)
    ball, _ = coarse_masks(frame, cfg, g)
    return measure_ball(frame, ball, g, cfg)


def true_ball(robot, ball):
    """The simulator's exact silhouette (sim_render.camera, an independent computation)."""
    from sim_render import SoccerSim

    sim = SoccerSim()
    gt = sim.camera.compute(np.array([robot]), np.array([ball]))
    bi = gt.ball
    return bi.u[0], bi.v[0], bi.semi_major[0], bi.semi_minor[0], bi.axes[0][:, 0], gt


@pytest.mark.parametrize(
    ("robot", "ball"),
    [
        ((0.0, 0.0, 0.0), (0.6, 0.0, 0.09)),  # ahead, large
        ((0.0, 0.0, 0.0), (0.6, 0.25, 0.09)),  # to the left, elongated by perspective
        ((0.0, 0.0, 0.3), (0.9, -0.35, 0.09)),
        ((0.0, 0.0, 0.0), (1.8, 0.5, 0.09)),  # far and small
    ],
)
def test_sphere_fit_recovers_the_exact_silhouette(robot, ball):
    u, v, a, b, axis, _ = true_ball(robot, ball)
    t = np.linspace(0, 2 * math.pi, 200, endpoint=False)
    minor = np.array([-axis[1], axis[0]])
    pts = np.array([u, v]) + np.outer(a * np.cos(t), axis) + np.outer(b * np.sin(t), minor)
    fit = fit_sphere(pts, PerceptionConfig().focal_px)
    assert fit.u == pytest.approx(u, abs=1e-6)
    assert fit.v == pytest.approx(v, abs=1e-6)
    assert fit.size == pytest.approx(a + b, abs=1e-6)
    assert fit.semi_major == pytest.approx(a, abs=1e-6)


def test_sphere_fit_on_a_partial_arc():
    u, v, a, b, axis, _ = true_ball((0.0, 0.0, 0.0), (0.5, 0.3, 0.09))
    t = np.linspace(0, 2 * math.pi, 400, endpoint=False)
    minor = np.array([-axis[1], axis[0]])
    pts = np.array([u, v]) + np.outer(a * np.cos(t), axis) + np.outer(b * np.sin(t), minor)
    pts = pts[pts[:, 0] > -W / 2 + 0]  # only the part inside the image
    pts = pts[pts[:, 0] > u]  # and only its right half
    fit = fit_sphere(pts, PerceptionConfig().focal_px)
    assert fit.u == pytest.approx(u, abs=1e-6) and fit.size == pytest.approx(a + b, abs=1e-6)


def test_circle_fit_is_exact_on_a_circle():
    t = np.linspace(0, 1.0, 30)  # a short arc
    pts = np.stack([-300 + 80 * np.cos(t), 20 + 80 * np.sin(t)], axis=1)
    fit = fit_circle(pts)
    assert (fit.u, fit.v, fit.size) == pytest.approx((-300, 20, 160), abs=1e-6)


@pytest.mark.parametrize("points", [np.zeros((3, 2)), np.zeros((10, 2))])
def test_degenerate_fits_return_none(points):
    assert fit_circle(points) is None
    assert fit_sphere(points, 342.0) is None


@pytest.mark.parametrize(
    ("cx", "cy", "r"),
    [
        (203.3, 151.7, 57.0),
        (-21.0, 300.5, 60.0),
        (530.2, 100.0, 45.0),
        (250.0, 470.0, 30.0),
        (100.4, 100.6, 6.0),
    ],
)
@pytest.mark.parametrize("shaded", [False, True])
def test_drawn_disc_cut_by_the_border_gets_its_true_centre_and_diameter(cx, cy, r, shaded):
    cfg = PerceptionConfig(focal_px=None)  # a drawn disc is a circle: the plain circle fit
    m = measure(disc_frame(cx, cy, r, shaded=shaded), cfg)
    assert m.visible
    assert m.fit.u == pytest.approx(cx - W / 2, abs=1.0)
    assert m.fit.v == pytest.approx(H / 2 - cy, abs=1.0)
    assert m.fit.size == pytest.approx(2 * r, abs=1.0)
    # Edge points never lie on the image border (the cut is not an outline).
    x, y = m.edge_points[:, 0], m.edge_points[:, 1]
    assert np.all((x > 0) & (x < W) & (y > 0) & (y < H))


@pytest.mark.parametrize(
    ("robot", "ball"),
    [
        ((0.0, 0.0, 0.0), (0.55, 0.0, 0.09)),
        ((0.0, 0.0, 0.0), (0.6, 0.33, 0.09)),
        ((0.0, 0.0, -0.05), (0.7, 0.45, 0.09)),
        ((0.0, 0.0, -0.1), (0.7, 0.45, 0.09)),
    ],
)
def test_rasterised_perspective_silhouette(robot, ball):
    u, v, a, b, axis, gt = true_ball(robot, ball)
    m = measure(ellipse_frame(u, v, a, b, axis), PerceptionConfig())
    assert m.visible
    assert m.fit.u == pytest.approx(u, abs=0.5)  # centre outside the image for two of them
    assert m.fit.size == pytest.approx(a + b, abs=0.8)
    assert m.area == pytest.approx(gt.ball.visible_area[0], rel=0.1)


def test_small_blob_is_not_a_ball():
    frame = np.full((H, W, 3), GREEN, dtype=np.uint8)
    frame[200:205, 300:305] = RED  # 25 px^2 < min_ball_area = 30
    m = measure(frame, PerceptionConfig())
    assert not m.visible and m.area == 25


def test_largest_red_blob_wins():
    frame = disc_frame(300.0, 200.0, 40.0)
    frame[20:26, 20:26] = RED
    m = measure(frame, PerceptionConfig(focal_px=None))
    assert m.fit.u == pytest.approx(300.0 - W / 2, abs=0.5)


def test_no_red_no_ball():
    m = measure(np.full((H, W, 3), GREEN, dtype=np.uint8), PerceptionConfig())
    assert not m.visible and m.fit is None and len(m.edge_points) == 0
