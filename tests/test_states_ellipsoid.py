"""Concentration ellipsoid against a known uniform ellipsoid."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lfe_vision.errors import FeatureError, StateMapError
from lfe_vision.states.ellipsoid import ConcentrationEllipsoid


def uniform_in_ellipsoid(rng, n, mean, axes):
    """n points uniform in {mean + A u : |u| <= 1} with A = axes (m x m)."""
    m = len(mean)
    u = rng.standard_normal((n, m))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u *= rng.uniform(0, 1, (n, 1)) ** (1 / m)
    return mean + u @ axes.T


@pytest.fixture
def known():
    rng = np.random.default_rng(0)
    m = 5
    q, _ = np.linalg.qr(rng.standard_normal((m, m)))
    axes = q @ np.diag([3.0, 1.0, 0.5, 2.0, 0.2])
    mean = np.array([1.0, -2.0, 0.5, 4.0, 0.0])
    return rng, mean, axes


def test_recovers_mean_and_covariance(known):
    rng, mean, axes = known
    x = uniform_in_ellipsoid(rng, 20000, mean, axes)
    e = ConcentrationEllipsoid(reg=0.0).fit(x)
    true_cov = axes @ axes.T / (5 + 2)  # uniform on an ellipsoid: Sigma = A A^T / (m + 2)
    np.testing.assert_allclose(e.mean_, mean, atol=0.05)
    np.testing.assert_allclose(e.covariance_, true_cov, atol=0.03)
    assert e.boundary_ == 7.0
    # The boundary's semi-axes are the true ellipsoid's: sqrt(lambda_i (m + 2)).
    lengths, _ = e.semi_axes
    np.testing.assert_allclose(np.sort(lengths), [0.2, 0.5, 1.0, 2.0, 3.0], rtol=0.03)
    # Almost every sample lies inside the fitted boundary; points just outside the true one don't.
    assert e.contains(x).mean() > 0.97
    outside = mean + 1.15 * (axes @ np.eye(5)).T  # 15 % beyond the true surface on each axis
    assert not e.contains(outside).any()


def test_mahalanobis_matches_plain_formula(known):
    rng, mean, axes = known
    x = uniform_in_ellipsoid(rng, 500, mean, axes)
    e = ConcentrationEllipsoid(reg=0.01).fit(x)
    inv = np.linalg.inv(e.covariance_)
    plain = np.array([(v - e.mean_) @ inv @ (v - e.mean_) for v in x[:50]])
    np.testing.assert_allclose(e.mahalanobis(x[:50]), plain, rtol=1e-9)


@given(n=st.integers(2, 6), seed=st.integers(0, 1000))
@settings(max_examples=30, deadline=None)
def test_collinear_or_few_points_never_singular(n, seed):
    rng = np.random.default_rng(seed)
    t = rng.standard_normal((n, 1))
    x = t @ np.ones((1, 5))  # all on one line
    e = ConcentrationEllipsoid(reg=1e-3).fit(x)
    assert np.isfinite(e.mahalanobis(x)).all()
    assert np.linalg.eigvalsh(e.covariance_).min() > 0


def test_unfitted_and_bad_input_errors():
    with pytest.raises(StateMapError, match="not fitted"):
        ConcentrationEllipsoid().mahalanobis(np.zeros((1, 5)))
    with pytest.raises(FeatureError, match="at least 3 vectors"):
        ConcentrationEllipsoid(min_points=3).fit(np.zeros((2, 5)))
    with pytest.raises(FeatureError, match="finite 2-D array"):
        ConcentrationEllipsoid().fit(np.full((4, 5), np.nan))


def test_nan_rows_are_outside(known):
    rng, mean, axes = known
    e = ConcentrationEllipsoid().fit(uniform_in_ellipsoid(rng, 200, mean, axes))
    assert not e.contains(np.full((1, 5), np.nan))[0]
