"""Slices of state ellipsoids with some coordinates fixed (the paper's Figure 5 view).

For ``Delta(x) = (x - mu)^T P (x - mu)`` with ``P = Sigma^-1``, fixing the coordinates ``b`` at
``x_b`` leaves, in the free coordinates ``a``,

    Delta = (x_a - c)^T P_aa (x_a - c) + d_b^T Sigma_bb^-1 d_b,
    c = mu_a - P_aa^-1 P_ab d_b,   d_b = x_b - mu_b

(the Schur complement of ``P_aa`` in ``P`` is ``Sigma_bb^-1``). The slice of the boundary
``Delta <= beta`` is the ellipsoid ``(x_a - c)^T P_aa (x_a - c) <= beta - d_b^T Sigma_bb^-1 d_b``,
empty when the right side is not positive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class EllipsoidSlice:
    """A slice in the free coordinates: centre, semi-axis lengths and axis directions (columns)."""

    center: np.ndarray
    half_sizes: np.ndarray
    axes: np.ndarray

    def contains(self, xa: np.ndarray) -> np.ndarray:
        """Points (n, k) of the free coordinates inside the slice."""
        y = (np.atleast_2d(xa) - self.center) @ self.axes / self.half_sizes
        return (y**2).sum(axis=1) <= 1.0


def slice_ellipsoid(
    mean: np.ndarray, cov: np.ndarray, boundary: float, fixed: dict[int, float]
) -> EllipsoidSlice | None:
    """Slice of ``Delta <= boundary`` with coordinates ``fixed`` {index: value}; None if empty."""
    m = len(mean)
    b = np.array(sorted(fixed), dtype=int)
    a = np.array([i for i in range(m) if i not in fixed], dtype=int)
    prec = np.linalg.inv(cov)
    d_b = np.array([fixed[i] for i in b]) - mean[b]
    p_aa = prec[np.ix_(a, a)]
    p_ab = prec[np.ix_(a, b)]
    center = mean[a] - np.linalg.solve(p_aa, p_ab @ d_b)
    r2 = boundary - d_b @ np.linalg.solve(cov[np.ix_(b, b)], d_b)
    if r2 <= 0:
        return None
    lam, vec = np.linalg.eigh(p_aa)
    if np.linalg.det(vec) < 0:  # a proper rotation, for quaternions
        vec[:, 0] *= -1
    return EllipsoidSlice(center, np.sqrt(r2 / lam), vec)
