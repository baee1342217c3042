"""The floor prior of balls cut by the border: learned from whole balls, checked on geometry."""

import numpy as np
import pytest

from lfe_tools.experiments.perception_conditions import ball_fraction
from lfe_vision.errors import ConfigError
from lfe_vision.perception import Perception, PerceptionConfig
from lfe_vision.perception.floor_prior import (
    MIN_CALIBRATION_FITS,
    calibrate_floor,
    whole_ball_fits,
    with_floor_prior,
)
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
    untuned, _ = fit_config(fs.frames, fs.segmentation, fs.truth, pole_aspects=(0.0,),
                            crossbar_aspects=(0.0,), floor=False)  # fmt: skip
    assert untuned.ball_floor is None
    few, _ = fit_config(fs.frames[:5], fs.segmentation[:5], fs.truth[:5], pole_aspects=(0.0,),
                        crossbar_aspects=(0.0,))  # fmt: skip
    assert few.ball_floor is None  # too few whole balls: no prior rather than a bad one
