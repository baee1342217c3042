import numpy as np
import pytest

from lfe_vision.perception.config import HsvRange, PerceptionConfig
from lfe_vision.perception.masks import (
    CoarseGrid,
    classify,
    coarse_masks,
    colour_masks,
    hsv_mask,
    to_hsv,
)

RED = (220, 20, 15)
DARK_RED = (62, 6, 5)  # the shaded lower half of a lit ball
BLUE = (20, 46, 217)
GREEN = (77, 133, 77)
GREY = (158, 163, 168)
WHITE = (235, 235, 235)


@pytest.mark.parametrize(
    ("rgb", "ball", "goal"),
    [
        (RED, True, False),
        (DARK_RED, True, False),
        (BLUE, False, True),
        (GREEN, False, False),
        (GREY, False, False),
        (WHITE, False, False),
        ((0, 0, 0), False, False),
    ],
)
def test_default_boxes_separate_the_scene_colours(rgb, ball, goal):
    cfg = PerceptionConfig()
    px = np.array([[rgb]], dtype=np.uint8)
    assert classify(px, cfg.ball_hsv)[0, 0] == ball
    assert classify(px, cfg.goal_hsv)[0, 0] == goal


def test_classify_keeps_any_pixel_shape():
    cfg = PerceptionConfig()
    px = np.array([RED, BLUE, GREEN] * 4, dtype=np.uint8).reshape(2, 2, 3, 3)
    out = classify(px, cfg.ball_hsv)
    assert out.shape == (2, 2, 3) and out.dtype == bool
    assert out.reshape(-1).tolist() == [True, False, False] * 4


def test_wrapping_hue_box_takes_both_ends():
    hsv = np.array([[[178, 200, 200], [2, 200, 200], [90, 200, 200]]], dtype=np.uint8)
    mask = hsv_mask(hsv, HsvRange(170, 10, 100, 255, 30, 255))
    assert mask.tolist() == [[255, 255, 0]]


def test_to_hsv_matches_opencv_convention():
    hsv = to_hsv(np.array([[RED, BLUE]], dtype=np.uint8))
    assert hsv[0, 0, 0] in (0, 1, 179) and 110 <= hsv[0, 1, 0] <= 120  # H in 0..179


def test_grid_includes_last_row_and_column():
    g = CoarseGrid.make(480, 512, 4)
    assert g.rows[0] == 0 and g.rows[-1] == 479 and g.cols[-1] == 511
    assert g.shape == (121, 129)
    assert np.all(np.diff(g.rows[:-1]) == 4)


@pytest.mark.parametrize("step", [1, 2, 4, 8])
def test_grid_sample_is_nearest_sampling(step):
    rng = np.random.default_rng(step)
    frame = rng.integers(0, 256, (480, 512, 3), dtype=np.uint8)
    g = CoarseGrid.make(480, 512, step)
    assert np.array_equal(g.sample(frame), frame[np.ix_(g.rows, g.cols)])


def test_grid_sample_for_sizes_that_do_not_divide():
    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, (37, 51, 3), dtype=np.uint8)
    g = CoarseGrid.make(37, 51, 4)
    assert np.array_equal(g.sample(frame), frame[np.ix_(g.rows, g.cols)])


def test_coarse_masks_see_a_sliver_at_the_right_border():
    cfg = PerceptionConfig()
    frame = np.full((480, 512, 3), GREEN, dtype=np.uint8)
    frame[100:140, 511] = RED  # one column wide, never on the regular 4-px grid
    frame[300:340, 510:512] = BLUE
    g = CoarseGrid.make(480, 512, 4)
    ball, goal = coarse_masks(frame, cfg, g)
    assert ball[:, -1].any() and goal[:, -1].any()


def test_full_resolution_masks():
    cfg = PerceptionConfig()
    frame = np.full((480, 512, 3), GREEN, dtype=np.uint8)
    frame[10:20, 30:50] = RED
    frame[200:260, 300:310] = BLUE
    m = colour_masks(frame, cfg)
    assert np.count_nonzero(m.ball) == 200 and np.count_nonzero(m.goal) == 600
    assert m.ball.dtype == np.uint8 and m.ball.max() == 255
