import subprocess
import sys

import numpy as np
import pytest

from lfe_vision.errors import ConfigError
from lfe_vision.features import Features, Side
from lfe_vision.perception.config import SmoothingConfig
from lfe_vision.perception.smoothing import FeatureSmoother

NAN = float("nan")


def obs(ball=None, goal=None):
    b = ball if ball is not None else (NAN, NAN)
    g = goal if goal is not None else (NAN, NAN, NAN)
    return Features.from_vector(np.array([*b, *g]))


def track(n, rng, noise):
    """A ball and goal moving at constant velocity, measured with Gaussian noise."""
    t = np.arange(n, dtype=float)
    truth = np.stack(
        [60 + 0.5 * t, -100 + 3.0 * t, 80 - 0.2 * t, 20 + 1.0 * t, 0.1 + 0 * t], axis=1
    )
    meas = truth + rng.normal(0, noise, truth.shape) * np.array([1, 1, 1, 1, 0.01])
    return truth, meas


def test_smoothing_reduces_noise_on_a_constant_velocity_track():
    rng = np.random.default_rng(0)
    truth, meas = track(200, rng, 2.0)
    sm = FeatureSmoother(SmoothingConfig(enabled=True, process_var=0.01, measurement_var=4.0))
    out = np.array([sm.update(obs(m[:2], m[2:])).vector() for m in meas])
    raw = np.abs(meas[50:, :4] - truth[50:, :4]).mean()
    smooth = np.abs(out[50:, :4] - truth[50:, :4]).mean()
    assert smooth < 0.6 * raw


def test_missed_detections_are_predicted_for_max_missed_frames_then_lost():
    sm = FeatureSmoother(
        SmoothingConfig(enabled=True, max_missed=3, process_var=1e-4, measurement_var=1e-4)
    )
    for k in range(20):  # ball moving 2 px / frame to the right
        f = sm.update(obs((50.0, 10.0 + 2 * k)))
    assert f.ball_pos == pytest.approx(48.0, abs=0.5)
    coasted = [sm.update(obs()) for _ in range(5)]
    assert [c.ball_visible for c in coasted] == [True, True, True, False, False]
    assert coasted[0].ball_pos == pytest.approx(50.0, abs=0.5)  # the prediction keeps moving
    assert coasted[2].ball_pos == pytest.approx(54.0, abs=0.5)
    assert np.isnan(coasted[3].ball_pos) and coasted[3].ball_side == Side.UNKNOWN


def test_reacquisition_after_loss_resets_the_track():
    sm = FeatureSmoother(SmoothingConfig(enabled=True, max_missed=1))
    for k in range(10):
        sm.update(obs((50.0, 10.0 * k)))
    sm.update(obs())
    sm.update(obs())  # now lost
    f = sm.update(obs((30.0, -200.0)))
    assert (f.ball_size, f.ball_pos) == (30.0, -200.0)  # no memory of the old velocity


def test_a_jump_beyond_the_gate_resets_instead_of_smoothing():
    sm = FeatureSmoother(SmoothingConfig(enabled=True, reset_gate=25.0))
    for _ in range(10):
        sm.update(obs(goal=(60.0, 0.0, 0.0)))
    f = sm.update(obs(goal=(60.0, 128.0, 0.5)))  # a pole left the image: goal_pos jumps
    assert f.goal_pos == 128.0 and f.goal_orient == 0.5


def test_without_a_gate_a_jump_is_smoothed():
    sm = FeatureSmoother(SmoothingConfig(enabled=True, reset_gate=None))
    for _ in range(10):
        sm.update(obs(goal=(60.0, 0.0, 0.0)))
    f = sm.update(obs(goal=(60.0, 128.0, 0.5)))
    assert 0.0 < f.goal_pos < 128.0


def test_objects_are_independent_and_orientation_stays_in_range():
    sm = FeatureSmoother(SmoothingConfig(enabled=True))
    f = None
    for k in range(10):
        f = sm.update(obs(ball=(40.0, 5.0), goal=(50.0, 0.0, 1.0) if k < 5 else None))
    assert f.ball_visible and f.goal_visible  # the goal is still coasting
    assert -1.0 <= f.goal_orient <= 1.0


def test_reset_forgets():
    sm = FeatureSmoother()
    sm.update(obs((40.0, 5.0)))
    sm.reset()
    assert not sm.update(obs()).ball_visible


@pytest.mark.parametrize("lead", [2, 6])
def test_lead_frames_reports_the_track_that_many_frames_ahead(lead):
    rng = np.random.default_rng(1)
    truth, meas = track(120, rng, 0.5)
    sm = FeatureSmoother(
        SmoothingConfig(enabled=True, process_var=0.01, measurement_var=0.25, lead_frames=lead)
    )
    out = np.array([sm.update(obs(m[:2], m[2:])).vector() for m in meas])
    ahead = truth + lead * (truth[1] - truth[0])  # constant velocity: the future is linear
    err = out[60:, :4] - ahead[60:, :4]  # the velocity's noise grows with the lead
    assert np.abs(err).mean() < 0.7 and np.abs(err).max() < 3.0
    assert np.abs(err.mean(axis=0)).max() < 0.3  # unbiased
    assert np.abs(out[60:, 1] - truth[60:, 1]).min() > 3.0 * lead - 1.5  # really ahead


def test_lead_frames_is_validated():
    with pytest.raises(ConfigError, match="lead_frames"):
        SmoothingConfig(lead_frames=-1)


def test_filterpy_is_imported_only_when_smoothing_is_asked_for():
    """filterpy loads SciPy's statistics (most of a second at every start of a command that
    measures frames); the default pipeline, smoothing off, never needs it."""
    code = (
        "import sys, numpy as np\n"
        "from lfe_vision.perception import Perception, PerceptionConfig\n"
        "from lfe_vision.perception.config import SmoothingConfig\n"
        "frame = np.zeros((480, 512, 3), np.uint8)\n"
        "Perception().extract(frame)\n"
        "print('filterpy' in sys.modules)\n"
        "on = PerceptionConfig(smoothing=SmoothingConfig(enabled=True))\n"
        "Perception(on).extract(frame)\n"
        "print('filterpy' in sys.modules)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["False", "True"], res.stdout
