"""Where a state's region ends before bounding: the concentration ellipsoid or a Gaussian threshold.

Both rules use the same fitted mean ``mu`` and covariance ``Sigma`` and the same squared
Mahalanobis distance ``Delta = (x - mu)^T Sigma^-1 (x - mu)``; they differ only in the largest
boundary a state may have (the builder's ``full``, which the precision bound then lowers):

- ``"concentration"`` (the paper, eq. 1): ``Delta <= m + 2``. A uniform distribution on that
  solid ellipsoid has mean ``mu`` and covariance ``Sigma``, so no threshold is chosen.
- ``"gaussian"`` (the paper's discussion: "a Gaussian probability density ... needs a
  threshold"): the state is where the fitted Gaussian density ``N(x; mu, Sigma)`` exceeds a
  threshold. The density is a decreasing function of ``Delta`` alone, so a density threshold is
  a Mahalanobis threshold; we choose it as the ``quantile`` of ``chi2(m)``, the distribution of
  ``Delta`` under the Gaussian, so the boundary holds that share of the Gaussian's mass
  (quantile 0.9, m = 5: ``Delta <= 9.236``; the concentration boundary 7 holds 77.9 % of it).

Classification among overlapping states is the same for both (the smallest ``Delta``).
"""

from __future__ import annotations

from scipy.stats import chi2

from lfe_vision.errors import ConfigError

#: Boundary rules of the state builder (``StateSpaceBuilder(boundary=...)``).
BOUNDARIES = ("concentration", "gaussian")


def full_boundary(kind: str, m: int, quantile: float = 0.9) -> float:
    """The largest Mahalanobis boundary of a state in ``m`` dimensions under rule ``kind``.

    ``concentration``: ``m + 2``; ``gaussian``: ``chi2.ppf(quantile, m)``.
    """
    if kind == "concentration":
        return float(m + 2)
    if kind == "gaussian":
        if not 0.0 < quantile < 1.0:
            raise ConfigError(f"gaussian_quantile must be in (0, 1), got {quantile!r}")
        return float(chi2.ppf(quantile, m))
    raise ConfigError(f"boundary must be one of {BOUNDARIES}, got {kind!r}")
