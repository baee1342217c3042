"""The perception noise model of the fast runners, fitted against known and measured errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lfe_tools.rollouts.feature_noise import FeatureNoise
from lfe_tools.rollouts.runners import FastTrialRunner
from lfe_vision.dataset import Dataset, load_arrays
from lfe_vision.errors import ConfigError
from lfe_vision.perception import Perception

REFERENCE = Path(__file__).resolve().parents[1] / "datasets" / "reference"


def _truth(n: int, rng: np.random.Generator) -> np.ndarray:
    t = np.c_[
        rng.uniform(10, 80, n),
        rng.uniform(-1, 1, n),
        rng.uniform(50, 400, n),
        rng.uniform(-1, 1, n),
        rng.uniform(-0.5, 0.5, n),
    ]
    t[rng.random(n) < 0.2, 0:2] = np.nan  # ball out of view
    return t


def test_fit_recovers_a_known_model_despite_gross_errors():
    rng = np.random.default_rng(0)
    known = FeatureNoise(
        sigma=(0.5, 0.02, 2.0, 0.03, 0.01), bias=(-0.4, 0.01, 1.0, 0.0, -0.005),
        miss_ball=0.05, miss_goal=0.1,
    )  # fmt: skip
    truth = _truth(40_000, rng)
    perceived = known.apply(truth, rng)
    gross = rng.random(len(truth)) < 0.02
    perceived[gross] += rng.normal(0, 50, (gross.sum(), 5))  # e.g. a ball half behind a post
    fitted = FeatureNoise.estimate(perceived, truth)
    np.testing.assert_allclose(fitted.sigma, known.sigma, rtol=0.08)
    bias_error = np.abs(np.subtract(fitted.bias, known.bias))
    assert (bias_error < 0.05 * np.asarray(known.sigma)).all(), bias_error
    assert fitted.miss_ball == pytest.approx(0.05, abs=0.005)
    assert fitted.miss_goal == pytest.approx(0.1, abs=0.005)
    # The gross errors are reported, not modelled.
    np.testing.assert_allclose(fitted.fit_report["gross"], 0.02, atol=0.004)


def test_apply_keeps_hidden_objects_hidden_and_its_input():
    rng = np.random.default_rng(1)
    truth = _truth(1000, rng)
    before = truth.copy()
    assert FeatureNoise().apply(truth, rng) is truth  # the zero model costs nothing
    out = FeatureNoise(sigma=(1, 1, 1, 1, 1)).apply(truth, rng)
    np.testing.assert_array_equal(truth, before)
    np.testing.assert_array_equal(np.isnan(out), np.isnan(truth))
    seeded = [FeatureNoise(sigma=(1,) * 5).apply(truth, np.random.default_rng(7)) for _ in "ab"]
    np.testing.assert_array_equal(*seeded)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sigma": (1, 1, 1)}, "sigma must be 5"),
        ({"sigma": (-1, 0, 0, 0, 0)}, "sigma must be >= 0"),
        ({"bias": (np.nan, 0, 0, 0, 0)}, "bias must be 5 finite"),
        ({"miss_goal": 1.5}, "miss_goal must be in"),
    ],
)
def test_bad_models_are_named(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        FeatureNoise(**kwargs)


def test_model_from_the_reference_dataset_matches_perceptions_errors():
    """Applied to the dataset's truth, the fitted model errs like perception did on its frames."""
    path = REFERENCE / "reference_clean"
    noise = FeatureNoise.from_dataset(path, frames=None)
    fs = load_arrays(Dataset.open(path))
    perception = Perception()
    perceived = np.stack([perception.extract(f).vector() for f in fs.frames])
    simulated = noise.apply(fs.truth, np.random.default_rng(0))
    for k in range(5):
        both = np.isfinite(perceived[:, k]) & np.isfinite(fs.truth[:, k])
        real = np.median(np.abs(perceived[both, k] - fs.truth[both, k]))
        sim = np.median(np.abs(simulated[both, k] - fs.truth[both, k]))
        if real == 0:
            assert sim == 0
        else:
            assert real / 2 < sim < 2 * real, (k, real, sim)
    assert noise.fit_report["dataset"] == str(path)


def test_fast_runner_uses_the_model():
    noise = FeatureNoise(miss_ball=1.0)
    runner = FastTrialRunner(noise=noise)
    try:
        starts = runner.starts(4, seed=0)
        res = runner.run(starts, np.zeros(4, int), target=None, verify=False, max_steps=5, seed=0)
    finally:
        runner.close()
    assert len(res.vectors) and np.isnan(res.vectors[:, 0:2]).all()  # the ball is never "seen"
