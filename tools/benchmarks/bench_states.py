"""``lfe bench states``: state-map classification speed and the wall time of a full build.

- ``classify_per_s``: vectors per second through ``StateMap.classify`` (all states at once,
  stacked whitening matrices), median of repeats, on a map of ``n_states`` random states;
- ``loop_classify_per_s``: the same vectors through a plain per-vector, per-state loop measured
  in the same run, and ``speed_ratio`` between the two;
- ``build_seconds``: a full fast-runner build with the default settings, the median of
  ``min(repeats, 3)`` builds (``build_seconds_runs``; skipped with ``--quick``, which builds one
  small level instead and reports it as ``quick_build_seconds``);
- the baseline, measured after each build: the physics alone, ``BatchSim.step`` on a batch of
  ``PHYSICS_BATCH`` worlds under random actions (``physics_us_per_period``, wall microseconds a
  world-period, median), and what the build's ``build_search_steps`` periods would cost at that
  rate (``physics_seconds``); ``build_vs_physics`` is the build's time over that, the share of
  the build that is not the simulator (robust to how busy this shared machine is).

The targets are issue 24's (a full default build within 60 s here) and 1e6 vectors/s.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from lfe_tools.running.provenance import provenance

#: Issue 24: ``lfe bench states`` builds the default map within this many seconds here.
BUILD_TARGET_SECONDS = 60.0
#: Vectors a second ``StateMap.classify`` should sort through the random 33-state map.
CLASSIFY_TARGET = 1e6
#: Worlds stepped together by the physics baseline (about a trial level's running worlds).
PHYSICS_BATCH = 300
#: Full builds a run makes at most (one takes about two minutes here).
MAX_BUILDS = 3


def physics_us_per_period(batch: int = PHYSICS_BATCH, periods: int = 60) -> float:
    """Wall microseconds one world-period costs in ``BatchSim.step`` alone (random actions)."""
    from sim_render.batch import BatchSim
    from sim_render.placement import PlacementSampler

    rng = np.random.default_rng(0)
    with BatchSim() as sim:
        sim.reset(PlacementSampler().sample(batch, seed=0))
        sim.step(rng.integers(0, 9, batch))  # warm the thread pool
        stepped, t0 = 0, time.perf_counter()
        for _ in range(periods):
            stepped += int(sim.active.sum())
            sim.step(rng.integers(0, 9, batch))
        return 1e6 * (time.perf_counter() - t0) / max(stepped, 1)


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
    builds, physics = [], []
    for _ in range(1 if quick else min(repeats, MAX_BUILDS)):
        runner = FastTrialRunner()
        try:
            t0 = time.perf_counter()
            if quick:
                b = StateSpaceBuilder(starts_per_level=40, max_levels=1).fit(runner)
            else:
                b = StateSpaceBuilder().fit(runner)
            builds.append(time.perf_counter() - t0)
        finally:
            runner.close()
        if not quick:
            physics.append(physics_us_per_period())
    result["build_states"] = len(b.state_map_)
    result["build_search_steps"] = b.search_steps_
    result["targets"] = {"classify_per_s>=1e6": fast >= CLASSIFY_TARGET}
    if quick:
        result["quick_build_seconds"] = builds[0]
        return result
    us = statistics.median(physics)
    result.update(
        build_seconds=statistics.median(builds),
        build_seconds_runs=builds,
        physics_us_per_period=us,
        physics_seconds=b.search_steps_ * us / 1e6,
    )
    result["build_vs_physics"] = result["build_seconds"] / result["physics_seconds"]
    result["targets"]["build_seconds<=60"] = result["build_seconds"] <= BUILD_TARGET_SECONDS
    result["provenance"] = provenance()
    return result


def speed_markdown(bench: dict) -> str:
    """The README's and docs/states.md's sentence on the build's wall time (a full run's JSON)."""
    seconds, target = bench["build_seconds"], BUILD_TARGET_SECONDS
    verdict = "met" if seconds <= target else "missed"
    classify = "met" if bench["classify_per_s"] >= CLASSIFY_TARGET else "missed"
    per_step = seconds / bench["build_search_steps"]  # wall seconds a search step, all in
    return (
        f"`lfe bench states` builds the default map in {seconds:.0f} s here (median of "
        f"{len(bench['build_seconds_runs'])} builds, "
        + ", ".join(f"{s:.0f}" for s in bench["build_seconds_runs"])
        + f" s): {verdict} against the target of at most {target:.0f} s. The simulator alone "
        f"would take {bench['physics_seconds']:.0f} s of it (the build's "
        f"{bench['build_search_steps']:,} search steps at {bench['physics_us_per_period']:.0f} us "
        f"a world-period, `BatchSim.step` on {PHYSICS_BATCH} worlds right after each build), so "
        f"the build takes {bench['build_vs_physics']:.1f}x its physics; at the build's cost per "
        f"search step, {target:.0f} s allows about {target / per_step / 1e6:.2f} M search steps. "
        f"`StateMap.classify` runs {bench['classify_per_s']:,.0f} vectors/s through "
        f"{bench['n_states']} states, {bench['speed_ratio']:.0f}x a per-vector loop in the same "
        f"run: {classify} against the bench's own target of {CLASSIFY_TARGET:,.0f} vectors/s.\n"
    )
