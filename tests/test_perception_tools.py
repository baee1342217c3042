import argparse
import json

import numpy as np
import pytest

from lfe_tools.cli.lfe import main as lfe
from lfe_vision.perception.config import HsvRange, PerceptionConfig
from lfe_vision.perception.tuning import detection_loss, fit_hsv_range
from lfe_vision.perception.viz import ENTITIES


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    d = tmp_path_factory.mktemp("tune")
    bad = PerceptionConfig(ball_hsv=HsvRange(170, 10, 120, 255, 150, 255))  # drops the shade
    start = bad.save(d / "start.json")
    out, rrd = d / "tuned.json", d / "tune.rrd"
    code = lfe(
        [
            "tune",
            "--frames",
            "24",
            "--seed",
            "3",
            "--config",
            str(start),
            "--out",
            str(out),
            "--rrd",
            str(rrd),
            "--json",
        ]
    )
    assert code == 0
    return out, rrd


def test_tune_writes_a_config_that_fixes_a_bad_threshold(tuned, capsys):
    out, _ = tuned
    cfg = PerceptionConfig.load(out)
    assert cfg.ball_hsv.v_min < 100  # the shaded lower half is back in the box
    assert cfg.ball_hsv.wraps and 100 <= cfg.goal_hsv.h_lo <= cfg.goal_hsv.h_hi <= 130


def test_tune_prints_before_and_after(tmp_path, capsys):
    code = lfe(["tune", "--frames", "6", "--seed", "4", "--out", str(tmp_path / "p.json")])
    assert code == 0
    text = capsys.readouterr().out
    assert "before med/p95/max" in text and "after med/p95/max" in text
    for name in ("ball_size", "ball_pos", "goal_size", "goal_pos", "goal_orient"):
        assert name in text


def test_rrd_has_every_stage(tuned):
    from rerun.chunk import RrdReader

    _, rrd = tuned
    reader = RrdReader(str(rrd))
    assert any(r.application_id == "lfe_tune" for r in reader.recordings())
    entities = {c.entity_path for c in reader.stream().to_chunks()}
    for e in ENTITIES:
        assert f"/perception/{e}" in entities, e
    assert "/perception/truth/ball_size" in entities


def test_fit_hsv_range_covers_the_object_and_rejects_the_rest():
    rng = np.random.default_rng(0)
    red = np.stack(
        [
            rng.choice([178, 179, 0, 1, 2], 5000),
            rng.integers(210, 256, 5000),
            rng.integers(60, 256, 5000),
        ],
        axis=1,
    ).astype(np.uint8)
    green = np.stack(
        [rng.integers(50, 70, 5000), rng.integers(80, 150, 5000), rng.integers(60, 200, 5000)],
        axis=1,
    ).astype(np.uint8)
    pinkish = np.stack(
        [np.full(500, 1), rng.integers(0, 100, 500), rng.integers(100, 255, 500)], axis=1
    ).astype(np.uint8)  # same hue, low saturation: background
    box = fit_hsv_range(red, np.concatenate([green, pinkish]))
    assert box.wraps
    assert 100 <= box.s_min <= 210


def test_bench_perception_json():
    from lfe_tools.benchmarks.bench_perception import run

    result = run(argparse.Namespace(quick=True, repeats=1))
    json.dumps(result)
    assert result["frames"] == 60
    assert result["fps"] > 0 and result["baseline_fps"] > 0
    # The ratio of two speeds measured in this run; how fast is the benchmark's to say (its
    # JSON), not a test's on a shared machine.
    assert result["speed_ratio"] == pytest.approx(result["fps"] / result["baseline_fps"], rel=0.02)
    for name in ("ball_size", "goal_pos"):
        assert result["errors"][name]["median"] < result["baseline_errors"][name]["median"]


def test_bench_perception_measures_a_config_beside_the_default(tmp_path):
    from lfe_tools.benchmarks.bench_perception import run

    path = PerceptionConfig(focal_px=None).save(tmp_path / "circle.json")  # plain circle fits
    result = run(argparse.Namespace(quick=True, repeats=1, perception=path))
    json.dumps(result)
    config = result["config"]
    assert result["perception"] == str(path) and config["fps"] > 0
    assert result["config_vs_default"] > 0
    # Its own errors, on the same frames: a circle fit is off where the sphere fit is exact.
    assert config["errors"]["ball_pos"]["n"] == result["errors"]["ball_pos"]["n"] > 0
    assert config["errors"]["ball_pos"]["p95"] > result["errors"]["ball_pos"]["p95"]


def test_bench_perception_refuses_a_bad_config_before_it_renders(tmp_path, capsys):
    from lfe_tools.cli import lfe

    bad = tmp_path / "bad.json"
    bad.write_text('{"grid_step": 3}')
    code = lfe.main(["bench", "perception", "--perception", str(bad), "--quick"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert str(bad) in err and "grid_step" in err
    code = lfe.main(["bench", "sim", "--perception", str(bad)])
    assert code == 2 and "applies to the perception benchmark only" in capsys.readouterr().err


def test_interleaved_passes_run_round_after_round():
    from lfe_tools.benchmarks.benchmarks import interleaved

    calls: list[str] = []
    times = interleaved({"a": lambda: calls.append("a") or 3, "b": lambda: calls.append("b")}, 3)
    assert calls == ["a", "b"] * 3  # each round runs every pass once, in order
    assert set(times) == {"a", "b"} and all(t["cpu"] >= 0 and t["wall"] > 0 for t in times.values())
    # A pass's rate is its work (None: 1) over its time: the median of 3 rounds of 3 / wall.
    assert times["a"]["rate"] == pytest.approx(3 / times["a"]["wall"])
    assert times["b"]["rate"] == pytest.approx(1 / times["b"]["wall"])


def test_bench_perception_presets_ratios_are_of_cpu_time_in_one_run(tmp_path):
    from lfe_tools.benchmarks.bench_perception import run

    lines: list[str] = []
    checks = PerceptionConfig(min_pole_aspect=3.0, min_crossbar_aspect=3.0)
    path = checks.save(tmp_path / "checks.json")
    settings = argparse.Namespace(
        quick=True, repeats=2, appearance="dim", perception=path, progress=lines.append
    )
    result = run(settings)
    json.dumps(result)
    assert lines[0].startswith("presets rendered and scored: 1/2 presets, studio, ETA")
    assert lines[-1].startswith("timed rounds: 2/2 rounds, ETA")
    studio, dim = result["presets"]["studio"], result["presets"]["dim"]
    assert studio["fps_vs_studio"] == 1.0 and studio["render_vs_studio"] == 1.0
    cpu = dim["cpu_ms_per_frame"]
    assert dim["fps_vs_studio"] == pytest.approx(studio["cpu_ms_per_frame"] / cpu, rel=0.01)
    assert dim["fps_vs_baseline"] == pytest.approx(dim["baseline_cpu_ms_per_frame"] / cpu, rel=0.01)
    assert dim["render_vs_studio"] == pytest.approx(
        studio["render_cpu_ms_per_frame"] / dim["render_cpu_ms_per_frame"], rel=0.01
    )
    for rec in (studio, dim):  # the accuracy tables of the three perceptions, same frames
        assert rec["ours"]["ball_recall"]["n"] == rec["baseline"]["ball_recall"]["n"] > 0
        assert rec["config"]["ball_recall"]["n"] == rec["ours"]["ball_recall"]["n"]
        assert rec["fps"] > 0 and rec["baseline_fps"] > 0 and rec["render_fps"] > 0
        assert rec["config_vs_default"] == pytest.approx(
            rec["cpu_ms_per_frame"] / rec["config_cpu_ms_per_frame"], rel=0.01
        )
    assert result["perception"] == str(path)


@pytest.mark.slow
def test_the_tuned_config_beats_the_default_on_held_out_randomized_frames(tmp_path):
    """Tuned on randomized frames of one seed, scored on frames of another seed."""
    from lfe_tools.experiments.perception_conditions import condition_report
    from lfe_tools.experiments.tune import tune
    from lfe_vision.perception import Perception
    from lfe_vision.perception.tuning import detection_loss
    from sim_render.frameset import render_frameset

    result = tune(out=tmp_path / "tuned.json", frames=60, seed=1, appearance="randomized")
    tuned = PerceptionConfig.load(result["config"])
    held = render_frameset(60, seed=4242, preset="randomized", segmentation=False)
    scores = {}
    for who, cfg in (("default", PerceptionConfig()), ("tuned", tuned)):
        vectors = np.array([Perception(cfg).measure(f).vector() for f in held.frames])
        scores[who] = (detection_loss(vectors, held.truth), condition_report(vectors, held))
    (loss_d, rep_d), (loss_t, rep_t) = scores["default"], scores["tuned"]
    assert loss_t < loss_d
    assert rep_t["goal_false"]["rate"] < rep_d["goal_false"]["rate"]
    assert rep_t["goal_recall"]["rate"] >= rep_d["goal_recall"]["rate"]


def test_detection_loss_counts_false_and_missed_detections():
    nan = float("nan")
    truth = np.array([[10, 0, 5, 0, 0], [nan, nan, 5, 0, 0], [nan, nan, nan, nan, nan]])
    right = truth.copy()
    assert detection_loss(right, truth) == 0.0
    wrong = np.array([[nan, nan, 5, 0, 0], [12, 1, nan, nan, nan], [nan, nan, nan, nan, nan]])
    # ball: missed on 1 of 1 frame with it, false on 1 of 2 without; goal: missed 1 of 2
    assert detection_loss(wrong, truth) == pytest.approx(1.0 + 0.5 + 0.5)


def test_shape_checks_drop_a_squat_blue_blob_but_keep_the_goal():
    """A goal-coloured box on the floor is no pole or crossbar once the checks are on."""
    from lfe_vision.perception import Perception
    from sim_render.frameset import render_frameset

    fs = render_frameset(1, seed=2, mix={"visible": 1.0}, segmentation=False, appearance=False)
    frame = fs.frames[0].copy()
    blob = frame.copy()
    blob[:] = (90, 140, 60)  # grass-like, no goal
    blob[300:360, 200:290] = (12, 20, 110)  # a dark blue box, 90 x 60 px
    plain, checked = (
        Perception(),
        Perception(PerceptionConfig(min_pole_aspect=3, min_crossbar_aspect=3)),
    )
    assert plain.measure(blob).goal_visible  # today's default takes it for a goal
    assert not checked.measure(blob).goal_visible
    assert checked.measure(frame).goal_visible and fs.goal_visible[0]
    np.testing.assert_allclose(checked.measure(frame).vector(), plain.measure(frame).vector())


def test_tune_refuses_to_tune_on_the_held_out_seed(tmp_path, capsys):
    from lfe_tools.rollouts.protocol import PRESET_SEED

    code = lfe(
        [
            "tune",
            "--seed",
            str(PRESET_SEED),
            "--held-out",
            "studio",
            "--out",
            str(tmp_path / "p.json"),
        ]
    )
    assert code != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "held-out" in err[0]
    assert not (tmp_path / "p.json").exists()


def test_tune_floor_only_calibrates_the_priors_and_keeps_the_rest(tmp_path, capsys):
    start = PerceptionConfig(ball_hsv=HsvRange(172, 8, 110, 255, 40, 255)).save(tmp_path / "s.json")
    out = tmp_path / "floor.json"
    code = lfe(["tune", "--floor-only", "--frames", "80", "--seed", "6", "--config", str(start),
                "--out", str(out), "--json"])  # fmt: skip
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    tuned = PerceptionConfig.load(out)
    assert result["floor_only"] and result["candidates"] == []  # no colour or check was fitted
    untouched = tuned.replace(ball_floor=None, ball_floor_spread=0.001, pole_floor=None)
    assert untouched == PerceptionConfig.load(start)
    assert list(tuned.ball_floor) == result["ball_floor"] and tuned.ball_floor_spread < 0.01
    assert list(tuned.pole_floor) == result["pole_floor"]
    # Too few frames to hold 20 whole balls: one error line after the progress, no config.
    few = tmp_path / "few.json"
    code = lfe(["tune", "--floor-only", "--frames", "4", "--seed", "6", "--out", str(few)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and "at least 20 whole balls, got" in err[-1]
    assert err[:-1] == ["rendering 4 tuning frames (seed 6, studio)",
                        "learning the floor priors from the whole balls and poles in view"]  # fmt: skip
    assert not few.exists()


def test_tune_shows_its_progress_on_stderr(tmp_path, capsys):
    code = lfe(["tune", "--frames", "6", "--seed", "4", "--held-out", "studio",
                "--held-out-frames", "4", "--out", str(tmp_path / "p.json")])  # fmt: skip
    assert code == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "rendering 6 tuning frames (seed 4, studio)"
    assert any(ln.startswith("candidates: 50/50 configs, best loss ") for ln in err)
    assert err[-1].startswith("held-out presets: 1/1 presets, studio, ETA")
