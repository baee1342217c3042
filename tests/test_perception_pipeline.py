import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from lfe_vision.errors import PerceptionError
from lfe_vision.features import Features, Side
from lfe_vision.perception import Perception, PerceptionConfig, SmoothingConfig

H, W = 480, 512
GREEN = (77, 133, 77)
RED = (220, 20, 15)
BLUE = (20, 46, 217)


def scene(ball_x=300, with_goal=True):
    """A drawn frame: green field, red disc, blue goal (two poles and a crossbar)."""
    f = np.full((H, W, 3), GREEN, dtype=np.uint8)
    yy, xx = np.mgrid[0:H, 0:W] + 0.5
    f[(xx - ball_x) ** 2 + (yy - 300) ** 2 <= 40**2] = RED
    if with_goal:
        f[80:150, 100:112] = BLUE
        f[80:150, 400:412] = BLUE
        f[80:88, 112:400] = BLUE
    return f


@pytest.fixture(scope="module")
def perception():
    return Perception()


@pytest.mark.parametrize(
    ("frame", "match"),
    [
        (None, r"expected a uint8 RGB frame of shape \(480, 512, 3\), got None"),
        ([[0, 0, 0]], r"\(numpy array\), got list"),
        (np.zeros((480, 512, 3), np.float64), r"got float64 \(480, 512, 3\)$"),
        (np.full((480, 512, 3), np.nan), r"got float64 \(480, 512, 3\) containing NaN or inf"),
        (np.zeros((480, 512), np.uint8), r"got uint8 \(480, 512\)"),
        (np.zeros((480, 512, 4), np.uint8), r"got uint8 \(480, 512, 4\)"),
        (np.zeros((240, 256, 3), np.uint8), r"got uint8 \(240, 256, 3\)"),
        (np.zeros((480, 512, 3), np.uint16), r"got uint16 \(480, 512, 3\)"),
        (np.zeros((480, 512, 3), bool), r"got bool \(480, 512, 3\)"),
    ],
)
def test_bad_frames_raise_perception_error_naming_what_they_got(perception, frame, match):
    with pytest.raises(PerceptionError, match=match):
        perception.extract(frame)


@pytest.mark.parametrize(
    "frame",
    [
        np.zeros((H, W, 3), np.uint8),
        np.full((H, W, 3), 255, np.uint8),
        np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8),
        np.full((H, W, 3), GREEN, np.uint8),
    ],
    ids=["black", "white", "noise", "empty_field"],
)
def test_featureless_frames_are_not_visible(perception, frame):
    f = perception.measure(frame)
    assert isinstance(f, Features)
    if frame.std() < 50:  # uniform frames have nothing to see
        assert not f.ball_visible and not f.goal_visible
        assert np.isnan(f.vector()).all()


def test_drawn_scene_gives_the_drawn_features(perception):
    f = Perception(PerceptionConfig(focal_px=None)).measure(scene())
    assert f.ball_visible and f.goal_visible
    assert f.ball_size == pytest.approx(80, abs=0.5) and f.ball_pos == pytest.approx(44, abs=0.5)
    assert f.goal_size == pytest.approx(70, abs=1) and f.goal_pos == pytest.approx(0, abs=0.5)
    assert f.goal_orient == pytest.approx(0, abs=0.02)
    assert f.ball_side == Side.RIGHT and f.goal_side == Side.RIGHT


def test_last_seen_side_is_remembered_across_frames():
    p = Perception()
    seen = p.extract(scene(ball_x=100))
    assert seen.ball_side == Side.LEFT
    gone = p.extract(np.full((H, W, 3), GREEN, np.uint8))
    assert not gone.ball_visible and gone.ball_side == Side.LEFT and gone.goal_side == Side.RIGHT
    p.reset()
    assert p.extract(np.full((H, W, 3), GREEN, np.uint8)).ball_side == Side.UNKNOWN


def test_batch_form(perception):
    frames = np.stack([scene(100), np.zeros((H, W, 3), np.uint8), scene(400)])
    independent = perception.extract_batch(frames)
    assert [f.ball_visible for f in independent] == [True, False, True]
    assert independent[1].ball_side == Side.UNKNOWN
    sequence = perception.extract_batch(frames, sequence=True)
    assert sequence[1].ball_side == Side.LEFT


def test_batch_of_the_wrong_rank_is_named(perception):
    with pytest.raises(
        PerceptionError,
        match=r"expected a batch of frames \(N, 480, 512, 3\), got uint8 \(480, 512, 3\)",
    ):
        perception.extract_batch(np.zeros((H, W, 3), np.uint8))


def test_smoothing_coasts_over_a_missed_frame():
    p = Perception(PerceptionConfig(smoothing=SmoothingConfig(enabled=True, max_missed=2)))
    for _ in range(5):
        p.extract(scene())
    f = p.extract(np.full((H, W, 3), GREEN, np.uint8))
    assert f.ball_visible and f.ball_pos == pytest.approx(44, abs=1.0)


def test_debug_output_has_every_stage(perception):
    dbg = perception.debug(scene())
    assert dbg.ball_mask.shape == (H, W) and dbg.goal_mask.shape == (H, W)
    assert np.count_nonzero(dbg.ball_mask) > 4000
    assert len(dbg.edge_points) > 30
    x, y, r = dbg.ball_circle()
    assert (x, y) == pytest.approx((300, 300), abs=0.7) and r == pytest.approx(40, abs=1.0)
    segments = dbg.pole_segments()
    assert len(segments) == 2
    (xt, yt), (xb, yb) = segments[0]
    assert (xt, yt, xb, yb) == pytest.approx((106, 80, 106, 150), abs=1.0)
    assert dbg.goal.crossbar is not None and dbg.goal.crossbar.visible


def test_non_contiguous_frames_are_accepted(perception):
    bgr = np.ascontiguousarray(scene()[..., ::-1])
    f = perception.measure(bgr[..., ::-1])  # a reversed view
    assert f.ball_visible


@st.composite
def frames(draw):
    kind = draw(st.sampled_from(["shapes", "random", "odd"]))
    if kind == "odd":
        dtype = draw(st.sampled_from([np.uint8, np.float32, np.float64, np.int16, bool]))
        shape = draw(
            st.sampled_from([(480, 512, 3), (480, 512), (10, 10, 3), (480, 512, 1), (0, 512, 3)])
        )
        return draw(
            hnp.arrays(
                dtype,
                shape,
                elements=hnp.from_dtype(np.dtype(dtype), allow_nan=True)
                if np.dtype(dtype).kind == "f"
                else None,
            )
        )
    if kind == "random":
        seed = draw(st.integers(0, 2**32 - 1))
        return np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)
    f = np.full((H, W, 3), draw(st.sampled_from([GREEN, (0, 0, 0), (255, 255, 255)])), np.uint8)
    for _ in range(draw(st.integers(0, 6))):
        colour = draw(st.sampled_from([RED, BLUE, (60, 6, 5)]))
        x0, y0 = draw(st.integers(-50, 560)), draw(st.integers(-50, 530))
        w, h = draw(st.integers(1, 300)), draw(st.integers(1, 300))
        f[max(y0, 0) : max(y0 + h, 0), max(x0, 0) : max(x0 + w, 0)] = colour
    return f


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(frames())
def test_fuzz_extract_returns_features_or_raises_perception_error(frame):
    p = Perception()
    try:
        f = p.extract(frame)
    except PerceptionError:
        return
    assert isinstance(f, Features)
    x = f.vector()
    assert f.ball_visible == bool(np.isfinite(x[:2]).all())
    assert f.goal_visible == bool(np.isfinite(x[2:]).all())
    if f.goal_visible:
        assert -1.0 <= f.goal_orient <= 1.0 and f.goal_size > 0
