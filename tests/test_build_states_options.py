"""``lfe build-states`` options that shape the build: the LEM schedule and split count."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from lfe_tools.training.build import build, parse_difficulty
from lfe_vision.errors import ConfigError
from lfe_vision.states.statemap import StateMap


def test_difficulty_schedule_parses():
    assert parse_difficulty("0-0.4, 0-1,orbit:0.4-1,anywhere:0-1") == (
        ("visible", 0.0, 0.4),
        ("visible", 0.0, 1.0),
        ("orbit", 0.4, 1.0),
        ("anywhere", 0.0, 1.0),
    )


@pytest.mark.parametrize("bad", ["0.4", "1-0.2", "0-1.5", "a-b", "0-0.4,", "spin:0-1"])
def test_bad_difficulty_ranges_are_named(bad):
    with pytest.raises(argparse.ArgumentTypeError, match="schedule entry"):
        parse_difficulty(bad)


def test_options_reach_the_builder(tmp_path):
    out = tmp_path / "m.json"
    build(
        out, mode="split", starts=16, max_levels=1, max_split=5, difficulty=(("visible", 0.1, 0.3),)
    )
    params = StateMap.load(out).metadata["builder"]
    assert params["max_split"] == 5
    assert params["difficulty_schedule"] == [["visible", 0.1, 0.3]]


def test_left_out_options_take_the_builders_defaults(tmp_path):
    from lfe_vision.states.builder import builder_defaults

    out = tmp_path / "d.json"
    build(out, starts=8, max_levels=1, coverage_samples=10, precision=None)
    params = StateMap.load(out).metadata["builder"]
    assert params["precision_target"] == builder_defaults()["precision_target"]
    assert params["min_points"] == builder_defaults()["min_points"]


def test_unknown_build_settings_are_refused(tmp_path):
    with pytest.raises(
        ConfigError, match=r"unknown build key\(s\) \['strats'\]; known: \[.*'starts'"
    ):
        build(tmp_path / "x.json", strats=3)


def test_noise_from_a_dataset_is_fitted_and_recorded(tmp_path):
    reference = Path(__file__).resolve().parents[1] / "datasets" / "reference" / "reference_clean"
    out = tmp_path / "noisy.json"
    build(out, starts=16, max_levels=1, noise_from=reference)
    noise = StateMap.load(out).metadata["feature_noise"]
    assert noise["fit_report"]["dataset"] == str(reference)
    assert noise["sigma"][0] > 0  # perception's ball size is never exact
    with pytest.raises(ConfigError, match="noise-from is for the fast runner"):
        build(tmp_path / "r.json", runner="rendered", noise_from=reference)
