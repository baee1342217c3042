"""Accuracy on 300 rendered frames against the simulator's exact ground truth."""

import numpy as np
import pytest

from lfe_vision.features import FEATURE_NAMES
from lfe_vision.perception import Perception
from lfe_vision.perception.baseline import HoughBaseline

N_FRAMES = 300
SEED = 2024


#: Renders 300 frames first (about 9 s): make test-fast leaves the module out.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def frameset():
    from sim_render.frameset import render_frameset

    return render_frameset(N_FRAMES, seed=SEED, segmentation=False)


@pytest.fixture(scope="module")
def perceived(frameset):
    p = Perception()
    return np.array([p.measure(f).vector() for f in frameset.frames])


def errors(perceived, truth, k):
    both = np.isfinite(perceived[:, k]) & np.isfinite(truth[:, k])
    return np.abs(perceived[both, k] - truth[both, k])


def test_the_set_covers_partial_views(frameset):
    kinds = set(frameset.kinds)
    assert {"visible", "anywhere", "ball_border", "goal_border", "near_goal"} <= kinds
    t = frameset.truth
    cut_ball = frameset.ball_visible & (np.abs(t[:, 1]) + t[:, 0] / 2 > 256)
    assert cut_ball.sum() >= 20  # balls cut by the border
    assert (~frameset.ball_visible).sum() >= 20 and (~frameset.goal_visible).sum() >= 10
    assert (frameset.goal_visible & (np.abs(t[:, 3]) > 120)).sum() >= 20


@pytest.mark.parametrize(
    ("name", "median", "p95"),
    [
        ("ball_size", 1.0, 3.0),
        ("ball_pos", 1.0, 3.0),
        ("goal_size", 2.0, None),
        ("goal_pos", 1.0, None),
        ("goal_orient", 0.02, None),
    ],
)
def test_feature_errors(frameset, perceived, name, median, p95):
    e = errors(perceived, frameset.truth, FEATURE_NAMES.index(name))
    assert len(e) >= 150
    assert np.median(e) <= median
    if p95 is not None:
        assert np.percentile(e, 95) <= p95


def test_visibility_flags(frameset, perceived):
    ball = np.isfinite(perceived[:, 0]) == frameset.ball_visible
    goal = np.isfinite(perceived[:, 2]) == frameset.goal_visible
    assert (ball & goal).mean() >= 0.995


def test_more_accurate_than_the_generic_baseline(frameset, perceived):
    base = HoughBaseline()
    sub = slice(0, 120)
    b = np.array([base.extract(f).vector() for f in frameset.frames[sub]])
    for k, name in enumerate(FEATURE_NAMES):
        ours = np.median(errors(perceived[sub], frameset.truth[sub], k))
        theirs = np.median(errors(b, frameset.truth[sub], k))
        assert ours <= theirs, name
