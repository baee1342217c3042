import numpy as np
import pytest

from lfe_vision.errors import ConfigError
from sim_render.frameset import DEFAULT_MIX, KINDS, iter_frames, render_frameset
from sim_render.render import SEG_BALL


@pytest.fixture(scope="module")
def small():
    return render_frameset(20, seed=5)


def test_shapes_kinds_and_records(small):
    assert small.frames.shape == (20, 480, 512, 3) and small.frames.dtype == np.uint8
    assert small.segmentation.shape == (20, 480, 512)
    assert small.truth.shape == (20, 5)
    assert set(small.kinds) <= set(KINDS)
    counts = {k: small.kinds.count(k) for k in KINDS}
    assert counts == {k: round(20 * f) for k, f in DEFAULT_MIX.items()}
    rec = small[3]
    assert rec.features == small.features[3] and rec.kind == small.kinds[3]
    assert np.array_equal(rec.frame, small.frames[3])
    assert len(list(small)) == 20


def test_truth_flags_match_the_vectors(small):
    assert np.array_equal(small.ball_visible, np.isfinite(small.truth[:, 0]))
    assert np.array_equal(small.goal_visible, np.isfinite(small.truth[:, 2]))


def test_segmentation_agrees_with_ball_visibility(small):
    ball_px = (small.segmentation == SEG_BALL).reshape(20, -1).sum(axis=1)
    assert np.all(ball_px[small.ball_visible] >= 20)
    assert np.all(ball_px[~small.ball_visible] <= 40)


def test_same_seed_same_frames():
    a = [r.frame for r in iter_frames(3, seed=11, segmentation=False)]
    b = [r.frame for r in iter_frames(3, seed=11, segmentation=False)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_border_kinds_put_objects_at_the_border():
    fs = render_frameset(12, seed=2, mix={"ball_border": 1.0}, segmentation=False, appearance=False)
    u = np.abs(fs.truth[fs.ball_visible, 1])
    assert len(u) >= 8 and np.median(u) > 180


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mix": {"sideways": 1.0}}, r"unknown frame kind key\(s\) \['sideways'\]; known: "),
        ({"mix": {"visible": -1.0}}, "mix fractions must be >= 0 with a positive sum"),
    ],
)
def test_bad_arguments_are_named(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        list(iter_frames(1, **kwargs))


def test_bad_count_is_named():
    with pytest.raises(ConfigError, match="n must be an int >= 0, got -1"):
        list(iter_frames(-1))
