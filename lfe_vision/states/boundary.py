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

import numpy as np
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


def bounded_boundary(
    d_pos: np.ndarray, d_neg: np.ndarray, full: float, precision_target: float, min_points: int
) -> tuple[float, float, int]:
    """Largest boundary ``b <= full`` whose inside has precision >= target.

    Returns ``(b, precision, positives inside)``; ``b = 0`` when no boundary qualifies.
    """
    cand = np.sort(d_pos[d_pos <= full])
    if len(cand) < min_points:
        return 0.0, 0.0, 0
    neg = np.sort(d_neg)
    n_pos = np.arange(1, len(cand) + 1)
    n_neg = np.searchsorted(neg, cand, side="right")
    prec = n_pos / (n_pos + n_neg)
    ok = (prec >= precision_target) & (n_pos >= min_points)
    if not ok.any():
        return 0.0, float(prec.max()), 0
    j = int(np.flatnonzero(ok)[-1])
    # Extend to just below the next negative (or the full boundary): same inside, larger margin.
    nxt_neg = neg[n_neg[j]] if n_neg[j] < len(neg) else np.inf
    nxt_pos = cand[j + 1] if j + 1 < len(cand) else np.inf
    b = (
        min(full, 0.5 * (cand[j] + min(nxt_neg, nxt_pos)))
        if np.isfinite(min(nxt_neg, nxt_pos))
        else full
    )
    b = max(b, cand[j])
    return float(b), float(prec[j]), int(n_pos[j])
