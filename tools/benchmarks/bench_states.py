"""``lfe bench states``: state-map classification speed and the wall time of a full build.

- ``classify_per_s``: vectors per second through ``StateMap.classify`` (all states at once,
  stacked whitening matrices), median of repeats, on a map of ``n_states`` random states;
- ``loop_classify_per_s``: the same vectors through a plain per-vector, per-state loop measured
  in the same run, and ``speed_ratio`` between the two;
- ``build_seconds``: a full fast-runner build with the default settings (skipped with
  ``--quick``, which builds one small level instead and reports it as ``quick_build_seconds``).
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np


def _random_map(rng: np.random.Generator, k: int):
    from lfe_vision.states.statemap import State, StateMap

    states = []
    for j in range(k):
        a = rng.standard_normal((5, 5)) * 0.3
        states.append(
            State(
                rng.normal([4.5, 0, 4, 0, 0], 0.4),
                a @ a.T + 0.05 * np.eye(5),
                j % 9,
                1 + j % 4,
                7.0,
            )
        )
    return StateMap(states)


def run(settings: Any) -> dict:
    """Measure and return the benchmark record.

    ``settings``: anything with ``repeats`` and ``quick`` (an ``argparse.Namespace``).
    """
    from lfe_tools.rollouts.runners import FastTrialRunner
    from lfe_vision.states.builder import StateSpaceBuilder
    from lfe_vision.states.transform import inverse_transform, transform

    quick = getattr(settings, "quick", False)
    repeats = max(1, int(settings.repeats))
    rng = np.random.default_rng(0)
    smap = _random_map(rng, 33)
    n = 200_000 if quick else 1_000_000
    X = inverse_transform(rng.normal([4.5, 0, 4, 0, 0], 0.6, (n, 5)))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        smap.classify(X)
        times.append(time.perf_counter() - t0)
    fast = n / statistics.median(times)
    # Baseline: one vector and one state at a time.
    m = 2000
    Z = transform(X[:m])
    inv = [np.linalg.inv(s.covariance) for s in smap.states]
    t0 = time.perf_counter()
    labels = np.empty(m, dtype=np.int64)
    for i, z in enumerate(Z):
        best, best_d = -1, np.inf
        for j, s in enumerate(smap.states):
            d = (z - s.mean) @ inv[j] @ (z - s.mean)
            if d <= s.boundary and d < best_d:
                best, best_d = j, d
        labels[i] = best
    loop = m / (time.perf_counter() - t0)
    result = {
        "loop_agrees": bool((smap.classify(X[:m]) == labels).all()),
        "classify_per_s": fast,
        "loop_classify_per_s": loop,
        "speed_ratio": fast / loop,
        "n_states": len(smap),
        "vectors": n,
        "repeats": repeats,
        "quick": quick,
    }
    runner = FastTrialRunner()
    try:
        t0 = time.perf_counter()
        if quick:
            b = StateSpaceBuilder(starts_per_level=40, max_levels=1).fit(runner)
            result["quick_build_seconds"] = time.perf_counter() - t0
        else:
            b = StateSpaceBuilder().fit(runner)
            result["build_seconds"] = time.perf_counter() - t0
        result["build_states"] = len(b.state_map_)
        result["build_search_steps"] = b.search_steps_
    finally:
        runner.close()
    result["targets"] = {"classify_per_s>=1e6": fast >= 1e6}
    if not quick:
        result["targets"]["build_seconds<=120"] = result["build_seconds"] <= 120
    return result
