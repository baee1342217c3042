"""The memory study at a tiny scale: its measurements, resume, and the generated docs text."""

import json

import pytest

from lfe_tools.experiments import memory_study as study
from lfe_tools.rollouts.closed_loop import run_map_fast
from lfe_tools.rollouts.protocol import HELD_OUT_SEED
from sim_render import PlacementSampler

pytestmark = pytest.mark.slow  # full builds of two variants, rendered episodes

TINY = {"starts_per_level": 8, "max_levels": 1, "coverage_samples": 10, "min_points": 10,
        "min_trials": 2}  # fmt: skip


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    variants = {
        "memoryless": ("tiny, no memory", dict(TINY)),
        "memory": ("tiny, memory", {**TINY, "memory": True}),
    }
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(study, "VARIANTS", variants)
        doc = study.memory_study(
            out, seeds=(0, 1), episodes=6, vision_episodes=1, workers=1, say=lambda s: None
        )
        again = study.memory_study(
            out, seeds=(0, 1), episodes=6, vision_episodes=1, workers=1, say=lambda s: None
        )
    return out, doc, again


def test_every_build_is_measured_on_the_held_out_placements(tiny_study):
    from lfe_vision.states.statemap import StateMap

    out, doc, _ = tiny_study
    assert [(r["variant"], r["seed"]) for r in doc["rows"]] == [
        ("memoryless", 0), ("memoryless", 1), ("memory", 0), ("memory", 1),
    ]  # fmt: skip
    places = PlacementSampler(kind="anywhere").sample(6, seed=HELD_OUT_SEED)
    for row in doc["rows"]:
        smap = StateMap.load(out / "maps" / f"{row['variant']}_seed{row['seed']}.json")
        direct = run_map_fast(smap, places)  # an independent run of the saved map
        assert row["exact_anywhere"]["successes"] == direct["successes"]
        assert row["n_states"] == len(smap) and row["search_steps"] == smap.metadata["search_steps"]
        assert ("vision_visible" in row) == (row["seed"] == 0)
        assert ("failures_anywhere" in row) == (row["seed"] == 0)
    mean = sum(r["exact_visible"]["success_rate"] for r in doc["rows"][:2]) / 2
    assert doc["summary"]["memoryless"]["exact_visible"]["mean"] == pytest.approx(mean)
    saved = json.loads((out / "memory_study.json").read_text())
    assert saved["rows"] == json.loads(json.dumps(doc["rows"]))
    assert saved["provenance"]["commit"] is not None


def test_a_study_run_again_reuses_what_it_measured(tiny_study):
    out, doc, again = tiny_study
    assert again["rows"] == json.loads(json.dumps(doc["rows"]))
    assert sorted(p.name for p in (out / "maps").glob("*.json")) == [
        "memory_seed0.json", "memory_seed1.json", "memoryless_seed0.json",
        "memoryless_seed1.json",
    ]  # fmt: skip


def test_the_generated_text_names_every_build_and_each_target(tiny_study):
    _, doc, _ = tiny_study
    table = study.memory_markdown(doc)
    assert table.count("\n| memory |") == 2 and table.count("\n| memoryless |") == 2
    assert "| **memory, mean (range) over seeds 0, 1** |" in table
    findings = study.memory_findings_markdown(doc)
    for target in ("target 60 %", "target 50 %", "target +10", "target 95 %", "target 0.90"):
        assert target in findings
    # A made-up study that meets the anywhere target says so.
    fake = json.loads(json.dumps(doc))
    fake["summary"]["memory"]["exact_anywhere"] = {"mean": 0.7, "min": 0.55, "max": 0.8}
    assert "(target 60 %: met)" in study.memory_findings_markdown(fake)
    assert "(target 60 %: missed)" in findings  # a one-level tiny build does not reach it
    assert "By what the robot saw at its start" in study.memory_failures_markdown(doc)


def test_the_keep_states_sentence_reads_its_study(tiny_study):
    """The README's keep-states sentence from a study of those two variants (the tiny study's
    rows renamed): its figures, and whether it meets the target, follow the JSON."""
    _, doc, _ = tiny_study
    names = {"memoryless": "defaults", "memory": "keep_states"}
    fake = json.loads(json.dumps(doc))
    for row in fake["rows"]:
        row["variant"] = names[row["variant"]]
    fake["summary"] = {names[k]: v for k, v in fake["summary"].items()}
    text = study.keep_states_summary_markdown(fake)
    keep = fake["summary"]["keep_states"]["exact_anywhere"]["mean"]
    assert f"placements: {keep:.1%}" in text and "still below the 60 % target" in text
    fake["summary"]["keep_states"]["exact_anywhere"] = {"mean": 0.7, "min": 0.6, "max": 0.8}
    assert "placements: 70.0%" in study.keep_states_summary_markdown(fake)
    assert "meeting the 60 % target" in study.keep_states_summary_markdown(fake)


def test_an_unknown_study_is_refused_before_anything_runs(tmp_path):
    from lfe_vision.errors import ConfigError

    with pytest.raises(ConfigError, match="study must be one of"):
        study.memory_study(tmp_path / "s", study="nope", say=lambda s: None)
    assert not (tmp_path / "s").exists()
