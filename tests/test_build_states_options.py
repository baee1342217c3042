"""``lfe build-states`` options that shape the build: the LEM schedule and split count."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
from lfe_vision.tools.build_states import build, parse_difficulty

from lfe_vision.errors import ConfigError
from lfe_vision.states.statemap import StateMap


def test_difficulty_schedule_parses():
    assert parse_difficulty("0-0.4, 0-1,0.4-1") == ((0.0, 0.4), (0.0, 1.0), (0.4, 1.0))


@pytest.mark.parametrize("bad", ["0.4", "1-0.2", "0-1.5", "a-b", "0-0.4,"])
def test_bad_difficulty_ranges_are_named(bad):
    with pytest.raises(argparse.ArgumentTypeError, match="difficulty range"):
        parse_difficulty(bad)


def test_options_reach_the_builder(tmp_path):
    out = tmp_path / "m.json"
    build(out, mode="split", starts=16, max_levels=1, max_split=5, difficulty=((0.1, 0.3),))
    params = StateMap.load(out).metadata["builder"]
    assert params["max_split"] == 5
    assert params["difficulty_schedule"] == [[0.1, 0.3]]


def test_noise_from_a_dataset_is_fitted_and_recorded(tmp_path):
    reference = Path(__file__).resolve().parents[1] / "datasets" / "reference" / "reference_clean"
    out = tmp_path / "noisy.json"
    build(out, starts=16, max_levels=1, noise_from=reference)
    noise = StateMap.load(out).metadata["feature_noise"]
    assert noise["fit_report"]["dataset"] == str(reference)
    assert noise["sigma"][0] > 0  # perception's ball size is never exact
    with pytest.raises(ConfigError, match="noise-from is for the fast runner"):
        build(tmp_path / "r.json", runner="rendered", noise_from=reference)
