"""Pure noise is not a ball or a goal; real objects under pixel noise and blur still are.

Before the fill tests (``ball.MIN_BALL_FILL``, ``goal.MIN_GOAL_FILL``) every one of 200
uniform-noise frames was reported with ball and goal visible; now none is. The threshold below
(2 %) allows a few chance blobs in 200 frames without letting the old behaviour back in.
Recall: 100 % of ball and goal on these frames before and after (docs/perception.md, "Pure noise").
"""

import cv2
import numpy as np
import pytest

from lfe_vision.perception import Perception

N_NOISE = 200


def test_uniform_noise_is_not_visible():
    ball = goal = 0
    for s in range(N_NOISE):
        frame = np.random.default_rng(s).integers(0, 256, (480, 512, 3), np.uint8)
        f = Perception().extract(frame)
        ball += bool(f.ball_visible)
        goal += bool(f.goal_visible)
    assert ball / N_NOISE <= 0.02 and goal / N_NOISE <= 0.02, (ball, goal)


@pytest.fixture(scope="module")
def frameset():
    from sim_render.frameset import render_frameset

    return render_frameset(100, seed=7, segmentation=False)


@pytest.mark.parametrize(("sigma", "blur"), [(8.0, 0.0), (2.0, 1.5)])
def test_recall_on_noisy_rendered_frames(frameset, sigma, blur):
    from sim_render.appearance import add_pixel_noise

    rng = np.random.default_rng(1)
    ball, goal = [], []
    for frame in frameset.frames:
        if blur:
            frame = cv2.GaussianBlur(frame, (0, 0), blur, borderType=cv2.BORDER_REPLICATE)
        f = Perception().measure(add_pixel_noise(frame, sigma, rng))
        ball.append(f.ball_visible)
        goal.append(f.goal_visible)
    ball, goal = np.array(ball, bool), np.array(goal, bool)
    assert ball[frameset.ball_visible].mean() >= 0.98
    assert goal[frameset.goal_visible].mean() >= 0.98
