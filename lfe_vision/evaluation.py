"""Success rates with confidence intervals, and episode summaries."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from typing import Any


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion (good also near 0 and 1).

    p_hat = k / n;  centre = (p_hat + z^2 / 2n) / (1 + z^2 / n);
    half = z sqrt(p_hat (1 - p_hat) / n + z^2 / 4n^2) / (1 + z^2 / n).
    """
    if n <= 0:
        return (float("nan"), float("nan"))
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarize_episodes(
    outcomes: Sequence[str], steps: Sequence[int], success: str = "SCORED"
) -> dict[str, Any]:
    """Success rate, its 95 % interval, mean steps to score and the count of each failure cause."""
    n = len(outcomes)
    k = sum(1 for o in outcomes if o == success)
    scored_steps = [s for o, s in zip(outcomes, steps, strict=True) if o == success]
    return {
        "episodes": n,
        "successes": k,
        "success_rate": k / n if n else float("nan"),
        "ci95": list(wilson_interval(k, n)),
        "mean_steps": sum(scored_steps) / len(scored_steps) if scored_steps else float("nan"),
        "failure_causes": dict(Counter(o for o in outcomes if o != success)),
    }


def reason_shares(counts: Sequence[int]) -> dict[str, float]:
    """Shares of control periods by what chose the action, from counts per reason.

    ``counts`` are ordered as ``lfe_vision.control.REASONS`` (state, hold, fallback). The
    three shares sum to 1; ``unknown_share`` (periods in no state) is ``1 - state_share``.
    """
    total = float(sum(counts))
    if not total:
        nan = float("nan")
        return {"state_share": nan, "hold_share": nan, "fallback_share": nan, "unknown_share": nan}
    state, hold, fallback = (float(c) / total for c in counts)
    return {
        "state_share": state,
        "hold_share": hold,
        "fallback_share": fallback,
        "unknown_share": hold + fallback,
    }


def paired_ratio(values: Sequence[float]) -> float:
    """Median over back-to-back pairs ``(values[0::2], values[1::2])`` of second / first.

    Benchmarks alternate a baseline and a candidate run; the ratio of each pair cancels most of
    a shared machine's slow drift in load. 0.0 when no pair has a positive baseline.
    """
    import statistics

    pairs = [b / a for a, b in zip(values[0::2], values[1::2], strict=True) if a > 0]
    return statistics.median(pairs) if pairs else 0.0
