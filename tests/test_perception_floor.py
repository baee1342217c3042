"""The floor priors of balls and poles cut by the border: learned from whole ones without
labels, checked against the geometry."""

import numpy as np
import pytest

from lfe_tools.experiments.perception_conditions import ball_fraction
from lfe_vision.errors import ConfigError
from lfe_vision.perception import Perception, PerceptionConfig
from lfe_vision.perception.floor_prior import (
    MIN_CALIBRATION_FITS,
    calibrate_floor,
    calibrate_pole_floor,
    whole_ball_fits,
    whole_objects,
    with_floor_prior,
)
from lfe_vision.perception.goal import pole_height_prior
from lfe_vision.perception.tuning import fit_config
from sim_render.frameset import render_frameset


@pytest.fixture(scope="module")
def frames():
    """Calibration frames and test frames of other placements (studio look)."""
    return render_frameset(150, seed=3, segmentation=False), render_frameset(
        400, seed=4, segmentation=False
    )


def _cut_errors(config: PerceptionConfig, fs) -> np.ndarray:
    """|perceived - true| ball position (px) on balls less than half in view, seen."""
    p = np.array([Perception(config).measure(f).vector() for f in fs.frames])
    cut = fs.ball_visible & (ball_fraction(fs) < 0.5) & np.isfinite(p[:, 0])
    return np.abs(p[cut, 1] - fs.truth[cut, 1])


def test_the_prior_learned_from_whole_balls_places_cut_balls(frames):
    calibration, test = frames
    start = PerceptionConfig()
    tuned = with_floor_prior(start, calibration.frames)
    # A camera fixed above a flat floor: the size-from-direction relation is nearly exact.
    assert tuned.ball_floor is not None and tuned.ball_floor_spread < 0.01
    before, after = _cut_errors(start, test), _cut_errors(tuned, test)
    assert len(after) == len(before) >= 30  # the prior loses no cut ball
    assert np.percentile(after, 95) <= 1.0  # against the geometry's exact ball position
    assert np.percentile(after, 95) < 0.5 * np.percentile(before, 95)
    assert after.max() < before.max()
    # Balls the border does not cut are fitted as before.
    p0 = np.array([Perception(start).measure(f).vector() for f in test.frames])
    p1 = np.array([Perception(tuned).measure(f).vector() for f in test.frames])
    whole = test.ball_visible & (ball_fraction(test) >= 0.999)
    assert whole.sum() > 100
    assert np.allclose(p0[whole, :2], p1[whole, :2], atol=0.05, equal_nan=True)


def test_calibration_needs_whole_balls_and_the_prior_a_focal_length(frames):
    calibration, _ = frames
    fits = whole_ball_fits(calibration.frames, PerceptionConfig())
    with pytest.raises(ConfigError, match=f"at least {MIN_CALIBRATION_FITS} whole balls, got 3"):
        calibrate_floor(fits[:3], PerceptionConfig().focal_px)
    with pytest.raises(ConfigError, match="ball_floor needs focal_px"):
        PerceptionConfig(focal_px=None, ball_floor=(0.0, -0.5, 0.2))
    with pytest.raises(ConfigError, match="ball_floor must be 3 finite numbers"):
        PerceptionConfig(ball_floor=(0.0, float("nan"), 0.2))
    with pytest.raises(ConfigError, match="ball_floor_spread must be a number > 0"):
        PerceptionConfig(ball_floor_spread=0.0)
    cfg = PerceptionConfig(ball_floor=[0.0, -0.5, 0.2], ball_floor_spread=0.01)
    assert cfg.ball_floor == (0.0, -0.5, 0.2)  # a JSON list becomes a tuple
    assert PerceptionConfig.from_json(cfg.to_json()) == cfg


def test_tuning_learns_the_floor_prior_without_labels(frames):
    calibration, _ = frames
    fs = render_frameset(60, seed=5)
    tuned, _ = fit_config(fs.frames, fs.segmentation, fs.truth, pole_aspects=(0.0,),
                          crossbar_aspects=(0.0,))  # fmt: skip
    alone = with_floor_prior(tuned.replace(ball_floor=None), fs.frames)
    assert tuned.ball_floor == alone.ball_floor  # the chosen config's own whole balls
    assert tuned.pole_floor == alone.pole_floor is not None  # ... and poles
    untuned, _ = fit_config(fs.frames, fs.segmentation, fs.truth, pole_aspects=(0.0,),
                            crossbar_aspects=(0.0,), floor=False)  # fmt: skip
    assert untuned.ball_floor is None and untuned.pole_floor is None
    few, _ = fit_config(fs.frames[:5], fs.segmentation[:5], fs.truth[:5], pole_aspects=(0.0,),
                        crossbar_aspects=(0.0,))  # fmt: skip
    assert few.ball_floor is None  # too few whole balls: no prior rather than a bad one
    assert few.pole_floor is None


@pytest.fixture(scope="module")
def calibrated(frames):
    """The default config and the same with both priors learned on the calibration frames."""
    calibration, _ = frames
    return PerceptionConfig(), with_floor_prior(PerceptionConfig(), calibration.frames)


def test_the_pole_prior_gives_the_height_of_poles_where_they_stand(frames, calibrated):
    _, test = frames
    _, tuned = calibrated
    assert tuned.pole_floor is not None
    errors = []
    for g in test.geometry:  # the geometry's poles wholly in view, at their exact bottom
        for pole in g.poles:
            top, bottom = float(pole.top[0]), float(pole.bottom[0])
            if (
                pole.visible[0]
                and top == pole.top_unclipped[0]
                and bottom == pole.bottom_unclipped[0]
            ):
                predicted = pole_height_prior(float(pole.u[0]), bottom, tuned)
                errors.append(abs(predicted / (top - bottom) - 1.0))
    assert len(errors) >= 200
    assert np.percentile(errors, 95) <= 0.05  # measured: 3.7 %, median 1.3 %


def _vectors(config: PerceptionConfig, fs) -> np.ndarray:
    return np.array([Perception(config).measure(f).vector() for f in fs.frames])


def test_the_pole_prior_keeps_slivers_of_poles_outside_the_image_out(frames, calibrated):
    """Near the border a pole counts only with its axis in the image: without the prior a
    sliver's widest row stands in for its width, and its axis lands inside the image."""
    _, test = frames
    start, tuned = calibrated
    near = np.array(
        [
            any(np.isfinite(q.u[0]) and 226 <= abs(q.u[0]) <= 286 for q in g.poles)
            for g in test.geometry
        ]
    )
    assert near.sum() >= 80
    p0, p1 = _vectors(start, test), _vectors(tuned, test)
    truth = test.goal_visible
    false0 = near & np.isfinite(p0[:, 2]) & ~truth
    false1 = near & np.isfinite(p1[:, 2]) & ~truth
    assert false0.sum() >= 2 and false1.sum() < false0.sum()  # measured: 4 and 2
    missed1 = near & ~np.isfinite(p1[:, 2]) & truth
    assert missed1.sum() == (near & ~np.isfinite(p0[:, 2]) & truth).sum() == 0
    both = near & truth
    e0 = np.abs(p0[both, 3] - test.truth[both, 3])
    e1 = np.abs(p1[both, 3] - test.truth[both, 3])
    assert np.percentile(e1, 95) <= np.percentile(e0, 95) + 0.05


def test_the_pole_prior_rejects_what_is_not_as_tall_and_thin_as_a_pole_there(calibrated):
    """A blue block standing where a pole would, but 2.6 times too wide or a third as tall, is
    no pole with the prior; one drawn at the prior's height and width is one with and without."""
    start, tuned = calibrated
    W, H = start.image_width, start.image_height
    bottom_row = 330
    height = pole_height_prior(0.0, 0.5 * H - bottom_row, tuned)
    width = height / start.pole_aspect

    def frame_with(h: float, w: float) -> np.ndarray:
        img = np.full((H, W, 3), (40, 120, 40), np.uint8)
        x0, x1 = int(W / 2 - w / 2), int(W / 2 + w / 2)
        img[int(bottom_row - h) : bottom_row, x0:x1] = (20, 20, 200)
        return img

    pole, squat, short = (
        frame_with(height, width),
        frame_with(height, 2.6 * width),
        frame_with(0.3 * height, width),
    )
    assert Perception(start).measure(pole).goal_visible
    assert Perception(tuned).measure(pole).goal_visible
    for not_a_pole in (squat, short):
        assert Perception(start).measure(not_a_pole).goal_visible  # the baseline: a "pole"
        assert not Perception(tuned).measure(not_a_pole).goal_visible


def test_the_pole_prior_needs_whole_poles_and_a_focal_length(frames):
    calibration, _ = frames
    _, poles = whole_objects(calibration.frames, PerceptionConfig())
    with pytest.raises(ConfigError, match=f"at least {MIN_CALIBRATION_FITS} whole poles, got 3"):
        calibrate_pole_floor(poles[:3], PerceptionConfig().focal_px)
    with pytest.raises(ConfigError, match="pole_floor needs focal_px"):
        PerceptionConfig(focal_px=None, pole_floor=(0.0, -1.2, 0.55))
    with pytest.raises(ConfigError, match="pole_floor must be 3 finite numbers"):
        PerceptionConfig(pole_floor=(0.0, 1.0))
    cfg = PerceptionConfig(pole_floor=[0.0, -1.2, 0.55])
    assert cfg.pole_floor == (0.0, -1.2, 0.55)
    assert PerceptionConfig.from_json(cfg.to_json()) == cfg
