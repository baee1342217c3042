import numpy as np
import pytest

from lfe_vision.perception.config import PerceptionConfig
from lfe_vision.perception.goal import measure_goal, split_goal
from lfe_vision.perception.masks import CoarseGrid, coarse_masks
from lfe_vision.perception.vector import goal_vector

H, W = 480, 512
GREEN = (77, 133, 77)
BLUE = (20, 46, 217)


def blank():
    return np.full((H, W, 3), GREEN, dtype=np.uint8)


def draw_pole(frame, x_centre_at_bottom, y_top, y_bottom, width, slope=0.0):
    """Pixels whose centre is within width/2 of the axis x = xb + slope * (y - y_bottom)."""
    yy, xx = np.mgrid[0:H, 0:W] + 0.5
    axis = x_centre_at_bottom + slope * (yy - y_bottom)
    frame[(np.abs(xx - axis) <= width / 2) & (yy >= y_top) & (yy <= y_bottom)] = BLUE
    return frame


def draw_bar(frame, x0, x1, y0, y1):
    frame[y0:y1, max(x0, 0) : min(x1, W)] = BLUE
    return frame


def measure(frame, cfg=None):
    cfg = cfg or PerceptionConfig()
    g = CoarseGrid.make(H, W, cfg.grid_step)
    _, goal = coarse_masks(frame, cfg, g)
    return measure_goal(frame, goal, g, cfg, full=True)


def test_two_upright_poles_and_a_crossbar():
    f = blank()
    draw_pole(f, 106.0, 80, 150, 12)  # columns 100..111, rows 80..149
    draw_pole(f, 406.0, 85, 150, 12)
    draw_bar(f, 112, 400, 80, 88)
    g = measure(f)
    assert g.visible
    left, right = g.ends
    assert (left.kind, right.kind) == ("pole", "pole")
    assert left.u == pytest.approx(106 - 256, abs=0.3)
    assert right.u == pytest.approx(406 - 256, abs=0.3)
    assert left.height == pytest.approx(70, abs=1.0)  # rows 80..149
    assert right.height == pytest.approx(65, abs=1.0)  # rows 85..149
    size, pos, orient = goal_vector(g)
    assert size == pytest.approx(67.5, abs=1.0)
    assert pos == pytest.approx(0.0, abs=0.3)
    assert orient == pytest.approx(5 / 67.5, abs=0.02)


def test_tilted_poles_report_the_axis_at_mid_height():
    f = blank()
    draw_pole(f, 60.0, 100, 200, 10, slope=0.3)  # leans left going up (x smaller at the top)
    draw_pole(f, 450.0, 100, 200, 10, slope=-0.3)
    draw_bar(f, 40, 470, 100, 108)
    g = measure(f)
    left, right = g.ends
    mid = 150.5  # middle of rows 100..200
    assert left.u == pytest.approx(60.0 + 0.3 * (mid - 200) - 256, abs=1.0)
    assert right.u == pytest.approx(450.0 - 0.3 * (mid - 200) - 256, abs=1.0)
    assert left.height == pytest.approx(101, abs=1.5)


def test_pole_outside_is_replaced_by_the_crossbar_at_the_border():
    f = blank()
    draw_pole(f, 206.0, 120, 190, 12)
    draw_bar(f, 212, 600, 120, 132)  # the crossbar leaves the image on the right
    g = measure(f)
    left, right = g.ends
    assert left.kind == "pole" and right.kind == "crossbar"
    assert right.u == W / 2
    assert right.height == pytest.approx(12, abs=0.5)
    size, pos, orient = goal_vector(g)
    assert size == pytest.approx((70 + 12) / 2, abs=1.0)
    assert pos == pytest.approx((206 - 256 + 256) / 2, abs=0.5)
    assert orient == 1.0  # (70 - 12) / 41 > 1: clipped to [-1, 1]


def test_near_goal_only_the_crossbar_spans_the_image():
    f = blank()
    draw_bar(f, -10, 600, 60, 110)  # 50 px thick band across the whole image
    g = measure(f)
    assert [e.kind for e in g.ends] == ["crossbar", "crossbar"]
    size, pos, orient = goal_vector(g)
    assert (size, pos, orient) == pytest.approx((50.0, 0.0, 0.0), abs=0.5)


@pytest.mark.parametrize(("x_centre", "visible"), [(2.0, True), (-2.0, False)])
def test_pole_cut_by_the_border_counts_when_its_axis_is_inside(x_centre, visible):
    f = blank()
    draw_pole(f, x_centre, 100, 180, 12)
    draw_bar(f, int(x_centre + 6), 300, 100, 112)  # crossbar as thick as the pole is wide
    draw_pole(f, 306.0, 100, 180, 12)
    g = measure(f)
    border = [p for p in g.poles if p.border == -1]
    assert len(border) == 1 and border[0].visible is visible
    assert border[0].u == pytest.approx(x_centre - 256, abs=1.0)
    left = g.ends[0]
    assert left.kind == ("pole" if visible else "crossbar")


def test_short_crossbar_alone_is_not_a_goal():
    f = blank()
    draw_bar(f, 200, 208, 100, 105)  # 8 px long < min_crossbar_length = 12
    assert not measure(f).visible


def test_empty_frame_has_no_goal():
    g = measure(blank())
    assert (
        not g.visible
        and g.ends is None
        and goal_vector(g) == pytest.approx((np.nan,) * 3, nan_ok=True)
    )


def test_split_goal_separates_poles_from_the_crossbar():
    m = np.zeros((30, 60), dtype=np.uint8)
    m[2:5, 5:55] = 255  # crossbar, 3 thick
    m[2:28, 5:8] = 255  # poles, 3 wide
    m[2:26, 52:55] = 255
    bar, poles, width = split_goal(m, 2.0)
    assert width == pytest.approx(3.0, rel=0.35)
    assert bar[3, 30] and not poles[3, 30]
    assert poles[20, 6] and poles[20, 53] and not bar[20, 6]
