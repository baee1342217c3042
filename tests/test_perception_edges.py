import numpy as np

from lfe_vision.perception.config import PerceptionConfig
from lfe_vision.perception.edges import crack_points, outline_points
from lfe_vision.perception.masks import classify

H, W = 480, 512


def test_cracks_of_a_rectangle_are_its_pixel_edges():
    m = np.zeros((10, 12), dtype=bool)
    m[2:5, 3:9] = True  # rows 2..4, columns 3..8: the region [3, 9] x [2, 5]
    pts = crack_points(m, x0=100, y0=50)
    xs, ys = pts[:, 0], pts[:, 1]
    vertical = np.isclose(ys % 1, 0.5)  # cracks between columns
    assert sorted(set(xs[vertical])) == [103.0, 109.0]
    assert sorted(set(ys[~vertical])) == [52.0, 55.0]
    assert len(pts) == 2 * 3 + 2 * 6


def test_no_cracks_against_the_border():
    m = np.ones((5, 5), dtype=bool)
    assert len(crack_points(m)) == 0


def disc(cx, cy, r):
    yy, xx = np.mgrid[0:H, 0:W] + 0.5
    return (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r


def scan(mask, x0, y0, x1, y1, step):
    rows = mask[y0:y1:step, x0:x1]
    cols = mask[y0:y1, x0:x1:step]
    return outline_points(rows, cols, x0, y0, step, W, H)


def test_outline_points_are_outer_cracks_on_the_scan_lines():
    m = disc(203.3, 151.7, 57.0)
    truth = {tuple(p) for p in crack_points(m)}
    pts = scan(m, 140, 90, 270, 215, 4)
    assert len(pts) > 100
    assert all(tuple(p) in truth for p in pts)
    on_row = np.isin(pts[:, 1] - 0.5, np.arange(90, 215, 4))
    on_col = np.isin(pts[:, 0] - 0.5, np.arange(140, 270, 4))
    assert np.all(on_row | on_col)


def test_holes_and_inner_edges_give_no_points():
    m = disc(250.0, 240.0, 60.0) & ~disc(250.0, 240.0, 30.0)  # a ring
    pts = scan(m, 180, 170, 320, 310, 2)
    r = np.hypot(pts[:, 0] - 250.0, pts[:, 1] - 240.0)
    assert r.min() > 55.0


def test_no_points_against_the_image_border():
    m = disc(-10.0, 470.0, 50.0)
    pts = scan(m, 0, 410, 45, 480, 1)
    assert len(pts) > 20
    assert np.all((pts[:, 0] > 0) & (pts[:, 1] < H))


def test_outline_of_a_classified_frame():
    frame = np.full((H, W, 3), (77, 133, 77), dtype=np.uint8)
    frame[disc(300.0, 200.0, 20.0)] = (220, 20, 15)
    inside = classify(frame[170:231, 270:331], PerceptionConfig().ball_hsv)
    pts = outline_points(inside, inside, 270, 170, 1, W, H)
    r = np.hypot(pts[:, 0] - 300.0, pts[:, 1] - 200.0)
    assert np.abs(r - 20.0).max() < 1.0


def test_empty_scan_lines():
    empty = np.zeros((3, 4), dtype=bool)
    assert outline_points(empty, empty.T, 0, 0, 1, W, H).shape == (0, 2)
