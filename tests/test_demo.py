"""``lfe demo``: what it makes exists and holds what it should, and what it prints is what it measured."""

import cv2
import numpy as np
import pytest

from lfe_vision.errors import ConfigError
from lfe_vision.jsonfile import read_json


def _png(path):
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, path
    return image[..., ::-1]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    from lfe_tools.experiments.demo import run_demo

    out = tmp_path_factory.mktemp("demo") / "demo"
    (out / "dataset").mkdir(parents=True)
    (out / "dataset" / "dataset.json").write_text("{}")  # an earlier run's: made anew
    lines: list[str] = []
    res = run_demo(
        out, episodes=1, record=1, dataset_episodes=1, dataset_frames=6, say=lines.append
    )
    return out, res, lines


@pytest.mark.slow
def test_the_dataset_is_made_by_the_writer_and_verified(demo):
    from lfe_vision.dataset.reader import Dataset
    from lfe_vision.dataset.verify import verify_dataset

    out, res, _ = demo
    ds = Dataset.open(out / "dataset")
    assert len(ds) == 1 and ds.n_frames == res["dataset"]["frames_written"] >= 1
    assert verify_dataset(out / "dataset").ok and res["dataset"]["verified"]["ok"]
    # driven by the map the demo replays: the recipe names it
    meta = read_json(out / "dataset" / "dataset.json", what="dataset", error=ConfigError)
    assert meta["recipe"]["policy"]["path"] == res["maps"]["memoryless"]["state_map"]


@pytest.mark.slow
def test_the_strip_shows_the_replays_first_episode_with_the_perception_drawn(demo):
    from lfe_tools.experiments.demo import STRIP_FRAMES

    out, res, _ = demo
    strip = res["strip"]
    first = res["maps"]["memoryless"]["replay"]["visible"]["episodes_detail"][0]
    # The same episode run again in this process (the replay ran it in a worker).
    assert (strip["outcome"], strip["episode_steps"]) == (first["outcome"], first["steps"])
    assert len(strip["frames"]) == min(STRIP_FRAMES, first["steps"])
    assert strip["steps"][0] == 0 and strip["steps"][-1] == first["steps"] - 1
    images = [_png(p) for p in strip["frames"]]
    whole = _png(strip["strip"])
    h, w = images[0].shape[:2]
    assert whole.shape[:2] == (h // 2, len(images) * (w // 2))
    # the caption is drawn: white text pixels in the top-left corner of every frame
    for image in images:
        assert (image[5:60, :260] > 230).all(axis=-1).sum() > 30


@pytest.mark.slow
def test_the_recording_holds_the_episodes_and_their_perception(demo):
    from rerun.chunk import RrdReader

    out, res, _ = demo
    reader = RrdReader(res["rrd"])
    assert any(r.application_id == "lfe_replay" for r in reader.recordings())
    entities = {c.entity_path for c in reader.stream().to_chunks()}
    assert {"/ep_000/camera", "/ep_000/features/ball_size", "/ep_000/action"} <= entities
    assert not any(e.startswith("/ep_001") for e in entities)  # record=1


@pytest.mark.slow
def test_the_printed_figures_are_the_measured_ones(demo):
    from lfe_tools.experiments.demo import TABLE1_FULL, format_demo

    _, res, lines = demo
    text = format_demo(res)
    for m in res["maps"].values():
        for kind, r in m["replay"].items():
            outcomes = [d["outcome"] for d in r["episodes_detail"]]
            scored = outcomes.count("SCORED")
            assert r["successes"] == scored and r["episodes"] == len(outcomes) == 1
            assert f"{kind}: {scored}/1 scored = {scored:.1%}" in text
    plain, mem = (res["maps"][k]["replay"] for k in ("memoryless", "memory"))
    line = next(x for x in text.splitlines() if "without / with memory" in x)
    for kind in ("visible", "anywhere"):
        assert f"{kind} {plain[kind]['success_rate']:.1%} / {mem[kind]['success_rate']:.1%}" in line
    # the committed full-scale headline, row by row from the JSON itself
    table = read_json(TABLE1_FULL, what="Table 1", error=ConfigError)
    for row in table["rows"]:
        assert f"{row['vision_visible']['success_rate']:.1%}" in text, row["method"]
    assert "make table1-small" in text and "make table1-full" in text
    # one progress line per step, numbered, and the replays' own lines carry an ETA
    steps = [x for x in lines if x[:1].isdigit()]
    assert [x.split(" ", 1)[0] for x in steps] == ["1/4", "2/4", "3/4", "4/4"]
    assert any("episodes: 1/1 episodes, ETA" in x for x in lines)


def test_the_committed_maps_are_the_ones_the_demo_says():
    """Built with the builder's defaults (seed 0), and over memory with the study's setting."""
    from lfe_tools.experiments.demo import COMMITTED, MEMORY_LEVELS
    from lfe_vision.states.builder import builder_defaults
    from lfe_vision.states.statemap import StateMap

    defaults = builder_defaults()
    plain = StateMap.load(COMMITTED["memoryless"]).metadata["builder"]
    memory = StateMap.load(COMMITTED["memory"]).metadata["builder"]
    for key in ("starts_per_level", "max_levels", "coverage_samples", "min_points", "seed"):
        assert plain[key] == defaults[key], key
    assert "memory" not in plain and memory["memory"] is True
    assert memory["max_levels"] == MEMORY_LEVELS
    assert memory["starts_per_level"] == defaults["starts_per_level"]


def test_draw_perception_marks_the_ball_and_the_poles_and_nothing_else():
    """On a rendered frame: the drawn pixels lie on the fitted silhouette and pole axes."""
    from lfe_vision.perception import Perception
    from lfe_vision.perception.viz import draw_perception, ellipse_strip
    from sim_render.frameset import render_frameset

    frame = render_frameset(1, seed=1, mix={"visible": 1.0}, segmentation=False).frames[0]
    dbg = Perception().debug(frame)
    assert dbg.ball_ellipse() is not None and dbg.pole_segments()
    drawn = draw_perception(frame, dbg)
    assert drawn.shape == frame.shape and not np.shares_memory(drawn, frame)
    changed = (drawn != frame).any(axis=-1)
    # every changed pixel is near the silhouette or a pole axis (within the line width)
    mask = np.zeros(frame.shape[:2], np.uint8)
    pts = np.round(ellipse_strip(*dbg.ball_ellipse())).astype(np.int32)
    cv2.polylines(mask, [pts], True, 1, 6)
    for top, bottom in dbg.pole_segments():
        a, b = (tuple(int(round(v)) for v in p) for p in (top, bottom))
        cv2.line(mask, a, b, 1, 7)
    assert changed.any() and not (changed & (mask == 0)).any()
    x, y = (int(round(v)) for v in pts[0])
    assert tuple(drawn[y, x]) == (0, 255, 255)  # the silhouette is cyan
    # a caption adds text at the top left and nothing else; scale resizes the whole
    captioned = draw_perception(frame, dbg, ("step 0: FF",))
    text = (captioned != drawn).any(axis=-1)
    assert text[:30, :120].sum() > 30 and not text[30:, :].any() and not text[:, 120:].any()
    half = draw_perception(frame, dbg, scale=0.5)
    assert half.shape == (frame.shape[0] // 2, frame.shape[1] // 2, 3)


@pytest.mark.slow
def test_with_build_the_demo_drives_with_the_map_it_built(tmp_path):
    from lfe_tools.experiments.demo import format_demo, run_demo
    from lfe_vision.states.statemap import StateMap

    res = run_demo(
        tmp_path / "demo",
        build=True,
        starts=8,
        levels=1,
        memory=False,
        episodes=1,
        record=1,
        dataset_episodes=1,
        dataset_frames=4,
        say=lambda s: None,
    )
    m = res["maps"]["memoryless"]
    assert m["state_map"] == str(tmp_path / "demo" / "state_map_memoryless.json")
    built = StateMap.load(m["state_map"])
    assert built.metadata["builder"]["starts_per_level"] == 8 and len(built) == m["n_states"]
    assert "built here (8 starts per level)" in format_demo(res)
    assert "memory" not in res["maps"] and "without / with memory" not in format_demo(res)
