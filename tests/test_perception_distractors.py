"""Objects of the ball's colour that are not round are not taken for the ball."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lfe_vision.perception import Perception, PerceptionConfig
from lfe_vision.perception.ball import measure_ball
from lfe_vision.perception.masks import CoarseGrid, coarse_masks

H, W = 480, 512
GREEN = (77, 133, 77)
RED = (220, 20, 15)  # the ball's colour
DARK_RED = (115, 10, 10)  # a dark red box (sim_render.presets.DISTRACTORS)


def _frame() -> np.ndarray:
    return np.full((H, W, 3), GREEN, dtype=np.uint8)


def _disc(frame: np.ndarray, cx: float, cy: float, r: float) -> None:
    yy, xx = np.mgrid[0:H, 0:W] + 0.5
    frame[(xx - cx) ** 2 + (yy - cy) ** 2 <= r * r] = RED


def _box(frame: np.ndarray, x0: int, y0: int, x1: int, y1: int, colour=RED, angle=0.0) -> None:
    centre = ((x0 + x1) / 2, (y0 + y1) / 2)
    pts = cv2.boxPoints((centre, (x1 - x0, y1 - y0), angle)).astype(np.int32)
    cv2.fillPoly(frame, [pts], colour)


def _ball(frame: np.ndarray):
    cfg = PerceptionConfig()
    grid = CoarseGrid.make(H, W, cfg.grid_step)
    mask, _ = coarse_masks(frame, cfg, grid)
    return measure_ball(frame, mask, grid, cfg)


@pytest.mark.parametrize("angle", [0.0, 20.0, 45.0])
@pytest.mark.parametrize("size", [(60, 60), (90, 50), (40, 80)])
def test_a_box_of_the_ball_colour_is_not_a_ball(size, angle) -> None:
    frame = _frame()
    _box(frame, 200, 150, 200 + size[0], 150 + size[1], angle=angle)
    assert not Perception().measure(frame).ball_visible


def test_the_ball_is_found_beside_a_larger_box_of_its_colour() -> None:
    frame = _frame()
    _box(frame, 60, 100, 200, 220)  # larger than the ball: the first blob examined
    _disc(frame, 380.0, 300.0, 30.0)
    f = Perception().measure(frame)
    assert f.ball_visible
    assert f.ball_pos == pytest.approx(380.0 - W / 2, abs=1.0)


def test_the_ball_is_measured_when_merged_with_a_box_behind_it() -> None:
    """A dark red box touching the ball from above (seen in the clutter preset): one blob."""
    frame = _frame()
    _box(frame, 225, 150, 295, 215, colour=DARK_RED)  # as wide as the ball, 65 px tall
    _disc(frame, 256.0, 240.0, 36.0)
    m = _ball(frame)
    assert m.visible
    u = m.fit.u + W / 2
    assert u == pytest.approx(256.0, abs=1.5)
    assert 0.5 * m.fit.size == pytest.approx(36.0, abs=1.5)


def test_a_lone_ball_is_still_found() -> None:
    frame = _frame()
    _disc(frame, 200.0, 260.0, 25.0)
    assert Perception().measure(frame).ball_visible
