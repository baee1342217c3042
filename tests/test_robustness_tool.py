"""``lfe robustness``: a small sweep end to end, its files, its numbers and resuming."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from lfe_tools.cli.lfe import build_parser
from lfe_tools.experiments import robustness as rob
from lfe_vision.actions import Action
from lfe_vision.evaluation import wilson_interval
from lfe_vision.states.statemap import State, StateMap


@pytest.fixture(scope="module")
def map_path(tmp_path_factory):
    # A forward state (ball and goal ahead) and a turn state; the fallback does the rest.
    smap = StateMap(
        [
            State(np.array([5.0, 0, 4.5, 0, 0]), np.eye(5) * 0.3, int(Action.FF), 1, 7.0),
            State(np.array([4.0, 0.3, 4.0, 0, 0]), np.eye(5) * 0.3, int(Action.FS), 2, 7.0),
        ]
    )
    path = tmp_path_factory.mktemp("rob") / "map.json"
    smap.save(path)
    return path


def test_method_specs():
    assert rob.parse_method("qlearn=out/q.json") == rob.Method("qlearn", rob.Path("out/q.json"))
    for bad in ("out/q.json", "=x.json", "q="):
        with pytest.raises(argparse.ArgumentTypeError, match="NAME=PATH"):
            rob.parse_method(bad)
    args = build_parser().parse_args(["robustness", "--state-map", "m.json", "--quick"])
    assert args.func.__module__ == "lfe_tools.cli.robustness" and args.quick


def test_small_sweep_end_to_end_and_resume(map_path, tmp_path):
    lines: list[str] = []
    kw = dict(
        disturbances=["frame_drop"],
        episodes=2,
        base_episodes=2,
        max_steps=40,
        out=tmp_path,
        workers=1,
        quick=True,
    )
    report = rob.robustness(map_path, progress=lines.append, **kw)
    # 2 strengths (one of them the base level) x 2 variants = 4 cells.
    assert len(lines) == 4 and all("scored" in ln for ln in lines)
    assert report["lines"] == ["proposed/raw", "proposed/kalman"]
    sweep = report["sweeps"][0]
    assert sweep["name"] == "frame_drop" and sweep["strengths"] == [0.0, 0.3]
    # Every reported cell agrees with the cached episodes it came from.
    cells = [json.loads(p.read_text()) for p in sorted((tmp_path / "cells").glob("*.json"))]
    assert len(cells) == 4
    for c in cells:
        s = c["summary"]
        k = s["outcomes"].count("SCORED")
        assert s["successes"] == k and s["episodes"] == len(s["outcomes"]) == 2
        assert s["ci95"] == pytest.approx(list(wilson_interval(k, 2)))
    # Independent truth: the strongest raw cell is the paper's robot (DEFAULT, written out here)
    # with 30 % black frames. Run directly from that literal spec, the episodes must give the
    # cell's numbers. Outcomes alone prove nothing (40 steps: every episode times out, with or
    # without the disturbance), so the reason shares are compared too: measured, the 30 % drop
    # makes 18 of the 80 periods holds (hold_share 0.225), the same run without drops none.
    from lfe_tools.rollouts.episodes import EpisodeSpec, run_episodes
    from sim_render import PlacementSampler, SceneConfig

    robot = {"sensor_delay": 1, "motor_lag": 0.1, "wheel_speed_noise": 0.05}
    robot |= {"command_drop_prob": 0.02, "light_scale": 1.0}
    frames = {"body_rows": 0, "colour_shift": 0.0, "blur": 0.0, "pixel_noise": 2.0}
    dropped = {**robot, **frames, "frame_drop_prob": 0.3, "drop_mode": "black"}
    scene = SceneConfig(max_steps=40, **{k: robot[k] for k in robot if k != "light_scale"})
    places = PlacementSampler(SceneConfig(), "visible").sample(2, seed=report["seed"])

    def direct(hook_config: dict) -> dict:
        spec = EpisodeSpec(
            scene,
            json.loads(map_path.read_text()),
            None,  # default perception: no Kalman smoothing (the "raw" variant)
            frame_hook="lfe_tools.rollouts.disturbances:FrameDisturber.from_dict",
            frame_hook_config=hook_config,
        )
        return run_episodes(spec, places, seed=report["seed"], workers=1)

    def raw_cell(drop: float) -> dict:
        (cell,) = [
            c
            for c in cells
            if c["cell"]["disturbances"]["frame_drop_prob"] == drop
            and not c["cell"]["perception"].get("smoothing", {}).get("enabled", False)
        ]
        return cell

    shares = ("state_share", "hold_share", "fallback_share")
    for drop, cell in ((0.3, raw_cell(0.3)), (0.0, raw_cell(0.0))):
        want = {**dropped, "frame_drop_prob": drop}
        assert cell["cell"]["disturbances"] == want
        run = direct(want)
        assert [e["outcome"] for e in run["episodes_detail"]] == cell["summary"]["outcomes"]
        assert [e["steps"] for e in run["episodes_detail"]] == cell["summary"]["steps"]
        for k in shares:
            assert cell["summary"][k] == pytest.approx(run[k]), (drop, k)
    # The drop showed in the frames: held periods with it, none without (so a sweep that
    # ignored the disturbance would fail the comparison above).
    assert raw_cell(0.3)["summary"]["hold_share"] >= 0.1
    assert raw_cell(0.0)["summary"]["hold_share"] == 0.0
    # Files: JSON, Markdown with one row per strength, one plot per disturbance.
    on_disk = json.loads((tmp_path / "robustness.json").read_text())
    assert on_disk["sweeps"] == json.loads(json.dumps(report["sweeps"]))
    md = (tmp_path / "robustness.md").read_text()
    section = md[md.index("## frame_drop") :].splitlines()
    rows = [r for r in section if r.startswith("| 0")]
    assert len(rows) == 2 and all(r.count("|") == 2 + len(report["lines"]) for r in rows)
    assert "(base)" in rows[0]
    import matplotlib.image

    png = matplotlib.image.imread(tmp_path / "frame_drop.png")
    assert png.ndim == 3 and png.shape[0] > 100
    # Resume: nothing is run again and the report is the same.
    again: list[str] = []
    report2 = rob.robustness(map_path, progress=again.append, **kw)
    assert len(again) == 4 and all(ln.endswith("cached") for ln in again)
    assert report2["sweeps"] == report["sweeps"]
    # A subset (base level only, one variant) comes from the same cache.
    only: list[str] = []
    sub = rob.robustness(map_path, progress=only.append, base_only=True, variants=["kalman"], **kw)
    assert only == ["[1/1] proposed/kalman base: cached"]
    assert sub["sweeps"] == [] and list(sub["base_level"]) == ["proposed/kalman"]
    assert sub["base_level"]["proposed/kalman"] == report["base_level"]["proposed/kalman"]


@pytest.mark.slow
def test_the_base_level_under_appearance_presets(map_path, tmp_path):
    """--appearance runs the base level's cell again on each preset, from the same starts."""
    from lfe_tools.rollouts.episodes import EpisodeSpec, run_episodes
    from lfe_vision.errors import ConfigError
    from sim_render import PlacementSampler, SceneConfig

    kw = dict(base_only=True, episodes=2, base_episodes=2, max_steps=40, workers=1)
    report = rob.robustness(
        map_path, appearances=["dim", "studio"], variants=["raw"], out=tmp_path, **kw
    )
    assert report["appearances"]["presets"] == ["dim"]  # studio is the base level itself
    cells = [json.loads(p.read_text()) for p in sorted((tmp_path / "cells").glob("*.json"))]
    (looked,) = [c for c in cells if c["cell"].get("appearance") == "dim"]
    (base,) = [c for c in cells if "appearance" not in c["cell"]]  # keys as before
    assert looked["cell"]["disturbances"] == base["cell"]["disturbances"]
    # Independent truth: the paper's robot (DEFAULT, written out) on dim, run directly.
    robot = {"sensor_delay": 1, "motor_lag": 0.1, "wheel_speed_noise": 0.05}
    robot |= {"command_drop_prob": 0.02}
    frames = {"body_rows": 0, "colour_shift": 0.0, "blur": 0.0, "pixel_noise": 2.0}
    hook = {**robot, "light_scale": 1.0, **frames, "frame_drop_prob": 0.0, "drop_mode": "black"}
    assert looked["cell"]["disturbances"] == hook
    places = PlacementSampler(SceneConfig(), "visible").sample(2, seed=report["seed"])
    for look, cell in (("dim", looked), ("studio", base)):
        spec = EpisodeSpec(
            SceneConfig(max_steps=40, **robot),
            json.loads(map_path.read_text()),
            None,
            frame_hook="lfe_tools.rollouts.disturbances:FrameDisturber.from_dict",
            frame_hook_config=hook,
            appearance=look,
        )
        run = run_episodes(spec, places, seed=report["seed"], workers=1)
        assert [e["steps"] for e in run["episodes_detail"]] == cell["summary"]["steps"]
        for k in ("state_share", "hold_share", "fallback_share"):
            assert cell["summary"][k] == pytest.approx(run[k]), (look, k)
    summary = report["appearances"]["results"]["proposed/raw"][0]
    assert summary["episodes"] == 2
    # The look reached the frames: dim's noisy dark frames lose a state match (measured: 1 of
    # the 80 periods held), studio's none.
    assert summary["hold_share"] > 0
    assert report["base_level"]["proposed/raw"]["hold_share"] == 0
    md = (tmp_path / "robustness.md").read_text()
    assert "| studio (base) |" in md and "| dim |" in md
    with pytest.raises(ConfigError, match="unknown appearance"):
        rob.robustness(map_path, appearances=["foggy"], out=tmp_path / "x", **kw)
