"""``lfe bench states``: what its record holds (its speeds are measured by running it, not here)."""

from argparse import Namespace

from lfe_tools.benchmarks import bench_states


def test_the_quick_run_classifies_as_the_loop_does_and_builds_one_level():
    result = bench_states.run(Namespace(repeats=1, quick=True))
    assert result["loop_agrees"] is True
    assert result["build_states"] >= 1 and result["build_search_steps"] > 0
    assert result["quick_build_seconds"] > 0
    # The full build, its physics baseline and the 60 s target belong to full runs only.
    assert "build_seconds" not in result and "physics_seconds" not in result
    assert set(result["targets"]) == {"classify_per_s>=1e6"}


def test_the_physics_baseline_runs_on_a_small_batch():
    us = bench_states.physics_us_per_period(batch=8, periods=3)
    assert 0 < us < 1e6  # microseconds a world-period: positive and finite
