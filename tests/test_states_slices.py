import numpy as np

from lfe_vision.states.slices import slice_ellipsoid


def test_slice_membership_equals_full_ellipsoid():
    rng = np.random.default_rng(4)
    a = rng.standard_normal((5, 5))
    cov = a @ a.T + 0.2 * np.eye(5)
    mean = rng.standard_normal(5)
    fixed = {3: mean[3] + 0.3, 4: mean[4] - 0.2}
    sl = slice_ellipsoid(mean, cov, 7.0, fixed)
    assert sl is not None
    pts = sl.center + rng.standard_normal((4000, 3)) * 2.0
    full = np.column_stack([pts, np.full(4000, fixed[3]), np.full(4000, fixed[4])])
    d = full - mean
    inside_full = np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov), d) <= 7.0
    np.testing.assert_array_equal(sl.contains(pts), inside_full)
    assert 0.05 < inside_full.mean() < 0.95


def test_slice_outside_is_empty():
    assert slice_ellipsoid(np.zeros(5), np.eye(5), 7.0, {3: 5.0, 4: 0.0}) is None
