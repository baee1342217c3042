"""The concentration ellipsoid (Cramér 1951): the paper's shape of one state.

A uniform distribution on the solid ellipsoid ``{x : (x - mu)^T A^-1 (x - mu) <= 1}`` in ``m``
dimensions has mean ``mu`` and covariance ``Sigma = A / (m + 2)``. Fitting mean and covariance
to a cluster and taking the ellipsoid with that uniform distribution gives the boundary

    (x - mu)^T Sigma^-1 (x - mu) = m + 2                                        (paper, eq. 1)

without any threshold to choose. ``Sigma`` is regularised as ``Sigma + reg * diag(scale^2)``
so that too few or collinear vectors never give a singular matrix; the inverse is never formed
explicitly: distances use the Cholesky factor ``Sigma = L L^T`` as ``|L^-1 (x - mu)|^2``.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, solve_triangular

from lfe_vision.errors import ConfigError, FeatureError, StateMapError


class ConcentrationEllipsoid:
    """One concentration ellipsoid; scikit-learn estimator shape (``fit`` returns ``self``).

    Args:
        reg: regularisation weight added as ``reg * diag(scale^2)`` to the covariance.
        scale: per-dimension scale of the regularisation (default: ones).
        min_points: fewer vectors than this cannot be fitted (ValueError).
        boundary: the Mahalanobis boundary; None = ``m + 2`` (the concentration ellipsoid).
    """

    def __init__(
        self,
        *,
        reg: float = 1e-2,
        scale: np.ndarray | None = None,
        min_points: int = 2,
        boundary: float | None = None,
    ) -> None:
        self.reg = reg
        self.scale = scale
        self.min_points = min_points
        self.boundary = boundary

    # -------------------------------------------------------------------------------------
    def fit(self, X: np.ndarray, sample_weight: np.ndarray | None = None) -> ConcentrationEllipsoid:
        """Fit mean and (regularised) covariance to the rows of ``X`` (n, m)."""
        if self.reg < 0:
            raise ConfigError(f"reg must be >= 0, got {self.reg!r}")
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or not np.isfinite(X).all():
            raise FeatureError(f"expected a finite 2-D array of vectors, got shape {X.shape}")
        n, m = X.shape
        if n < max(1, self.min_points):
            raise FeatureError(f"need at least {max(1, self.min_points)} vectors to fit, got {n}")
        w = np.ones(n) if sample_weight is None else np.asarray(sample_weight, dtype=np.float64)
        w = w / w.sum()
        mean = w @ X
        d = X - mean
        cov = (d * w[:, None]).T @ d
        if n > 1:
            cov *= n / (n - 1)  # unbiased
        scale = np.ones(m) if self.scale is None else np.asarray(self.scale, dtype=np.float64)
        return self._set(mean, cov + self.reg * np.diag(scale**2), n)

    @classmethod
    def from_params(
        cls, mean: np.ndarray, cov: np.ndarray, *, boundary: float | None = None, n_samples: int = 0
    ) -> ConcentrationEllipsoid:
        """An ellipsoid with the given mean and covariance (already regularised)."""
        e = cls(boundary=boundary)
        return e._set(
            np.asarray(mean, dtype=np.float64), np.asarray(cov, dtype=np.float64), n_samples
        )

    def _set(self, mean: np.ndarray, cov: np.ndarray, n: int) -> ConcentrationEllipsoid:
        m = len(mean)
        try:
            chol = cho_factor(cov, lower=True)[0]
        except np.linalg.LinAlgError as exc:
            raise StateMapError(f"covariance is not positive definite: {exc}") from exc
        self.mean_ = mean
        self.covariance_ = cov
        self._chol = np.tril(chol)
        self.boundary_ = float(m + 2) if self.boundary is None else float(self.boundary)
        self.n_samples_ = int(n)
        # Whitening W with |W^T (x - mu)|^2 = (x - mu)^T Sigma^-1 (x - mu): W = L^-T.
        self.whitener_ = solve_triangular(self._chol, np.eye(m), lower=True).T
        return self

    def _check(self) -> None:
        if not hasattr(self, "mean_"):
            raise StateMapError("this ConcentrationEllipsoid is not fitted yet; call fit(X) first")

    # -------------------------------------------------------------------------------------
    def mahalanobis(self, X: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distance ``Delta = (x - mu)^T Sigma^-1 (x - mu)`` per row."""
        self._check()
        d = np.atleast_2d(np.asarray(X, dtype=np.float64)) - self.mean_
        y = d @ self.whitener_
        return np.einsum("ij,ij->i", y, y)

    def contains(self, X: np.ndarray) -> np.ndarray:
        """Rows inside the ellipsoid (``Delta <= boundary``); NaN rows are outside."""
        delta = self.mahalanobis(X)
        return np.nan_to_num(delta, nan=np.inf) <= self.boundary_

    @property
    def semi_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """Semi-axis lengths and their directions (columns) of the boundary surface."""
        self._check()
        lam, vec = np.linalg.eigh(self.covariance_)
        return np.sqrt(lam * self.boundary_), vec
