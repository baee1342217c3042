"""The committed reference datasets: intact, small, and reproducible byte for byte."""

from __future__ import annotations

from pathlib import Path

import pytest

from lfe_tools.data.episode_render import EpisodeRenderer
from lfe_tools.data.recipe import load_recipe
from lfe_vision.dataset import Dataset, verify_dataset
from lfe_vision.dataset.format import EPISODE_FILE, load_json

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "datasets" / "reference"
RECIPES = ROOT / "datasets" / "recipes"
NAMES = ("reference_clean", "reference_noisy")


@pytest.mark.parametrize("name", NAMES)
def test_reference_dataset_is_intact_and_matches_its_recipe(name: str) -> None:
    report = verify_dataset(REFERENCE / name)
    assert report.ok, report.problems
    ds = Dataset.open(REFERENCE / name)
    assert ds.recipe == load_recipe(RECIPES / f"{name}.toml").to_dict()
    assert len(ds) >= 2


def test_reference_datasets_are_small() -> None:
    total = sum(p.stat().st_size for p in REFERENCE.rglob("*") if p.is_file())
    assert total <= 20e6, f"{total / 1e6:.1f} MB"


def test_reference_episode_rerenders_byte_identical(tmp_path: Path) -> None:
    """Render episode 1 of reference_clean again: every file must equal the committed one.

    If this fails after an intended change to the scene, renderer, simulator or encoders,
    re-render the reference datasets (commands in their recipes) and commit them with it.
    """
    committed = REFERENCE / "reference_clean" / "episodes" / "ep_00001"
    recipe = load_recipe(RECIPES / "reference_clean.toml")
    renderer = EpisodeRenderer(recipe)
    try:
        record = renderer.render(1, tmp_path / "ep")
    finally:
        renderer.close()
    assert record == load_json(committed / EPISODE_FILE)
    for rel in record["files"]:
        assert (tmp_path / "ep" / rel).read_bytes() == (committed / rel).read_bytes(), rel


#: Bounds on the median and 95th percentile of the absolute error per feature (px; goal_orient
#: is a ratio) on the reference datasets, and on the share of frames whose visibility flags
#: perception gets right. Measured (reference_clean): medians 0.38, 0.06, 0.24, 0.04, 0.000;
#: p95 1.32, 0.58, 0.89, 0.11, 0.000.
MEDIAN_BOUNDS = {
    "ball_size": 1.0,
    "ball_pos": 0.5,
    "goal_size": 1.0,
    "goal_pos": 0.5,
    "goal_orient": 0.02,
}
P95_BOUNDS = {
    "ball_size": 3.0,
    "ball_pos": 2.0,
    "goal_size": 3.0,
    "goal_pos": 1.0,
    "goal_orient": 0.05,
}
MIN_VISIBILITY_AGREEMENT = 0.98


@pytest.mark.parametrize("name", NAMES)
def test_perception_accuracy_on_reference_frames(name: str) -> None:
    """Perception is checked on stored frames: no rendering needed."""
    from lfe_vision.dataset.replay import replay_dataset
    from lfe_vision.perception import Perception

    result = replay_dataset(Dataset.open(REFERENCE / name), Perception())
    assert result.frames == Dataset.open(REFERENCE / name).n_frames
    for feature, row in result.errors.items():
        assert row["n"] > 0, feature
        assert row["median"] <= MEDIAN_BOUNDS[feature], (feature, row)
        assert row["p95"] <= P95_BOUNDS[feature], (feature, row)
    assert result.visibility["both"] >= MIN_VISIBILITY_AGREEMENT, result.visibility
    assert all(sum(v.values()) == result.frames for v in result.detections.values())
