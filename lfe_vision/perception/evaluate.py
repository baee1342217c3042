"""Accuracy of perceived features against ground truth: per-feature error tables.

Errors are absolute differences over the frames where both the perceived and the true value
are visible (finite); visibility agreement counts frames whose ball and goal flags both match.
"""

from __future__ import annotations

import numpy as np

from lfe_vision.features import FEATURE_NAMES, N_FEATURES


def error_table(perceived: np.ndarray, truth: np.ndarray) -> dict[str, dict[str, float]]:
    """Per feature: ``n``, ``median``, ``p95``, ``max`` of |perceived - truth| (NaN when n = 0).

    Args:
        perceived: (N, 5) perceived vectors (NaN where not visible).
        truth: (N, 5) true vectors.
    """
    p = np.asarray(perceived, dtype=np.float64).reshape(-1, N_FEATURES)
    t = np.asarray(truth, dtype=np.float64).reshape(-1, N_FEATURES)
    out: dict[str, dict[str, float]] = {}
    for k, name in enumerate(FEATURE_NAMES):
        both = np.isfinite(p[:, k]) & np.isfinite(t[:, k])
        err = np.abs(p[both, k] - t[both, k])
        if len(err):
            out[name] = {
                "n": int(len(err)),
                "median": float(np.median(err)),
                "p95": float(np.percentile(err, 95)),
                "max": float(err.max()),
            }
        else:
            out[name] = {"n": 0, "median": float("nan"), "p95": float("nan"), "max": float("nan")}
    return out


def visibility_agreement(perceived: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Fractions of frames whose ball flag, goal flag, and both flags match the truth."""
    p = np.asarray(perceived, dtype=np.float64).reshape(-1, N_FEATURES)
    t = np.asarray(truth, dtype=np.float64).reshape(-1, N_FEATURES)
    ball = np.isfinite(p[:, 0]) == np.isfinite(t[:, 0])
    goal = np.isfinite(p[:, 2]) == np.isfinite(t[:, 2])
    n = max(len(p), 1)
    return {
        "ball": float(ball.sum() / n),
        "goal": float(goal.sum() / n),
        "both": float((ball & goal).sum() / n),
        "frames": int(len(p)),
    }


def format_table(columns: dict[str, dict[str, dict[str, float]]]) -> str:
    """A text table of error tables side by side, e.g. ``{"before": t0, "after": t1}``."""
    names = list(columns)
    head = f"{'feature':<12} " + " ".join(f"{n + ' med/p95/max':>27}" for n in names)
    lines = [head, "-" * len(head)]
    for feat in FEATURE_NAMES:
        cells = []
        for n in names:
            e = columns[n][feat]
            digits = 3 if feat == "goal_orient" else 2
            cells.append(
                f"{e['median']:>8.{digits}f} {e['p95']:>8.{digits}f} {e['max']:>9.{digits}f}"
            )
        lines.append(f"{feat:<12} " + " ".join(cells))
    return "\n".join(lines)


__all__ = ["error_table", "format_table", "visibility_agreement"]
