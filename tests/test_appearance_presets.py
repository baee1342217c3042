"""Appearance presets: exact ground truth under every look, seeded bytes, the camera model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lfe_vision.errors import ConfigError
from sim_render.frameset import render_frameset
from sim_render.presets import PRESET_NAMES, preset
from sim_render.render import SEG_BALL, SEG_DISTRACTOR
from sim_render.sensor import SensorModel

#: Frames per preset for the geometry check (``visible`` placements: ball and goal in view).
N_GEOMETRY = 10


def _mask_ball(seg: np.ndarray) -> tuple[float, float, float]:
    """Centre u, v (centred coords) and area-equivalent diameter of the ball's label pixels."""
    rows, cols = np.nonzero(seg == SEG_BALL)
    h, w = seg.shape
    u = cols.mean() + 0.5 - w / 2
    v = h / 2 - (rows.mean() + 0.5)
    return float(u), float(v), 2.0 * math.sqrt(len(rows) / math.pi)


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_ground_truth_equals_the_rendered_geometry(name: str) -> None:
    """The features (projected ball centre and diameter, from the possibly jittered camera)
    match the ball's pixels in the renderer's segmentation, frame by frame."""
    fs = render_frameset(N_GEOMETRY, seed=31, preset=name, mix={"visible": 1.0})
    checked = 0
    for i in range(len(fs)):
        g = fs.geometry[i].ball
        a = float(g.semi_major[0])
        u, v = float(g.u[0]), float(g.v[0])
        inside = abs(u) + a < 250 and abs(v) + a < 234  # wholly in view: the mask is the disc
        if not fs.ball_visible[i] or not inside or a < 6:
            continue
        mu, mv, md = _mask_ball(fs.segmentation[i])
        assert abs(mu - u) < 0.5, (name, i, mu, u)
        assert abs(mv - v) < 0.5, (name, i, mv, v)
        # Area-equivalent diameter 2 sqrt(ab) vs ball_size a + b (equal for a circle); the
        # tessellated sphere renders about 0.4 % small.
        assert abs(md - fs.truth[i, 0]) < 0.012 * fs.truth[i, 0] + 0.6, (
            name,
            i,
            md,
            fs.truth[i, 0],
        )
        checked += 1
    assert checked >= N_GEOMETRY // 2


@pytest.mark.parametrize("name", ["clutter", "randomized", "dim"])
def test_same_seed_same_bytes(name: str) -> None:
    a = render_frameset(3, seed=8, preset=name, segmentation=False)
    b = render_frameset(3, seed=8, preset=name, segmentation=False)
    c = render_frameset(3, seed=9, preset=name, segmentation=False)
    assert a.frames.tobytes() == b.frames.tobytes()
    assert [f for f in a.kinds] == [f for f in b.kinds]
    assert a.frames.tobytes() != c.frames.tobytes()


def test_presets_see_the_same_placements_and_studio_is_unchanged() -> None:
    """A preset's draws come from their own stream: placements and truth do not move, and the
    studio preset renders the frames of the scene without any preset."""
    plain = render_frameset(4, seed=3, segmentation=False)
    studio = render_frameset(4, seed=3, segmentation=False, preset="studio")
    field = render_frameset(4, seed=3, segmentation=False, preset="field")
    assert plain.frames.tobytes() == studio.frames.tobytes()
    assert plain.placements == field.placements
    np.testing.assert_array_equal(plain.truth, field.truth)
    assert plain.frames.tobytes() != field.frames.tobytes()


def test_distractors_have_their_own_label_and_appear_in_view() -> None:
    fs = render_frameset(30, seed=4, preset="clutter")
    with_distractor = [(s == SEG_DISTRACTOR).sum() for s in fs.segmentation]
    assert sum(n > 0 for n in with_distractor) >= 5
    studio = render_frameset(5, seed=4)
    assert not (studio.segmentation == SEG_DISTRACTOR).any()


def test_randomized_draws_every_factor_per_episode() -> None:
    fs = render_frameset(6, seed=2, preset="randomized", segmentation=False)
    looks = [f.look for f in fs]
    for key in ("floor", "light_dir", "sensor", "camera", "distractors"):
        assert len({str(look[key]) for look in looks}) > 1, key


def test_unknown_preset_is_a_clear_error() -> None:
    with pytest.raises(ConfigError, match="unknown appearance 'moon'"):
        preset("moon")


def test_sensor_identity_changes_nothing() -> None:
    frame = np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    rng = np.random.default_rng(1)
    state = rng.bit_generator.state
    assert SensorModel().apply(frame, rng) is frame
    assert rng.bit_generator.state == state


def test_sensor_noise_is_poisson_gaussian() -> None:
    """Variance of a flat grey patch = gain * signal + read_noise^2 (shot plus read noise)."""
    model = SensorModel(shot_noise_gain=2.0, read_noise=3.0)
    for level in (20, 120):
        frame = np.full((200, 200, 3), level, dtype=np.uint8)
        out = model.apply(frame, np.random.default_rng(5)).astype(np.float64)
        expected = 2.0 * level + 9.0 + 1.0 / 12  # plus rounding to integers
        assert out.mean() == pytest.approx(level, abs=0.3)
        assert out.var() == pytest.approx(expected, rel=0.05)


def test_sensor_exposure_white_balance_vignetting_jpeg() -> None:
    frame = np.full((60, 80, 3), 100, dtype=np.uint8)
    out = SensorModel(exposure=1.5, white_balance=(1.2, 1.0, 0.8)).apply(
        frame, np.random.default_rng(0)
    )
    assert tuple(out[30, 40]) == (180, 150, 120)
    vig = SensorModel(vignetting=0.3).apply(frame, np.random.default_rng(0))
    assert vig[30, 40, 0] >= 99 and vig[0, 0, 0] <= 72  # corners lose about 30 %
    jpg = SensorModel(jpeg_quality=50)
    busy = np.random.default_rng(3).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    a, b = jpg.apply(busy, np.random.default_rng(0)), jpg.apply(busy, np.random.default_rng(9))
    assert a.tobytes() == b.tobytes() and a.tobytes() != busy.tobytes()


def test_recipes_name_their_appearance_and_studio_keeps_the_stored_form(tmp_path) -> None:
    from lfe_tools.data.recipe import Recipe

    base = {"name": "r", "seed": 1, "episodes": 1, "frames": 2}
    assert "appearance" not in Recipe.from_dict(base).to_dict()
    assert Recipe.from_dict({**base, "appearance": "sun"}).to_dict()["appearance"] == "sun"
    with pytest.raises(ConfigError, match="appearance must be one of"):
        Recipe.from_dict({**base, "appearance": "moon"})


def test_a_randomized_episode_rerenders_byte_identical(tmp_path) -> None:
    from lfe_tools.data.dataset_writer import dataset_metadata
    from lfe_tools.data.episode_render import EpisodeRenderer
    from lfe_tools.data.recipe import Recipe

    recipe = Recipe.from_dict(
        {
            "name": "r",
            "seed": 3,
            "episodes": 2,
            "frames": 3,
            "segmentation": True,
            "appearance": "randomized",
        }
    )
    records = []
    for k in range(2):
        renderer = EpisodeRenderer(recipe)
        try:
            records.append(renderer.render(1, tmp_path / f"ep{k}"))
        finally:
            renderer.close()
    assert records[0] == records[1]
    assert records[0]["look"]["appearance"] == "randomized"
    for rel in records[0]["files"]:
        assert (tmp_path / "ep0" / rel).read_bytes() == (tmp_path / "ep1" / rel).read_bytes()
    labels = dataset_metadata(recipe, records[:1], complete=False)["segmentation_labels"]
    assert labels["5"] == "distractor"


def test_condition_report_scores_truth_perfectly_and_blindness_as_missing() -> None:
    from lfe_tools.experiments.perception_conditions import condition_report

    fs = render_frameset(20, seed=6, segmentation=False)
    exact = condition_report(fs.truth, fs)
    assert exact["ball_recall"]["rate"] == 1.0 and exact["ball_recall"]["n"] > 0
    assert exact["ball_false"]["rate"] == 0.0 and exact["goal_false"]["rate"] == 0.0
    assert exact["ball_centre_p95"] == 0.0 and exact["errors"]["goal_pos"]["p95"] == 0.0
    blind = condition_report(np.full_like(fs.truth, np.nan), fs)
    assert blind["ball_recall"]["rate"] == 0.0 and blind["goal_recall"]["rate"] == 0.0
    everything = condition_report(np.ones_like(fs.truth), fs)
    assert everything["ball_false"]["rate"] == 1.0 or everything["ball_false"]["n"] == 0


def test_motion_blur_follows_the_robot_turning_and_a_still_robot_is_sharp() -> None:
    """A turning robot's frame is smeared sideways over speed x shutter px; a still one is not."""
    from lfe_vision.actions import Action
    from sim_render.placement import PlacementSampler
    from sim_render.render import Renderer
    from sim_render.sim import SoccerSim

    sim = SoccerSim(None, "studio")
    cfg = sim.config
    place = PlacementSampler(cfg, "visible").sample(1, seed=3)[0]
    camera = SensorModel(shutter_ms=5.0)
    with Renderer(sim.model, cfg) as renderer:
        sim.reset(place)
        for _ in range(3):
            sim.step(Action.SS)  # come to rest
        still = renderer.render(sim.data)
        assert abs(sim.image_speed) < 1.0
        assert camera.apply(still, np.random.default_rng(0), sim.image_speed).tobytes() == (
            still.tobytes()
        )
        for _ in range(4):
            sim.step(Action.FB)  # left wheel forward, right back: turning right on the spot
        yaw = float(sim.robot[2])
        sim.step(Action.FB)
        turned = (float(sim.robot[2]) - yaw + math.pi) % (2 * math.pi) - math.pi
        turning = renderer.render(sim.data)
    speed = sim.image_speed
    # The image's speed is the focal length times the yaw turned per second (negative: right).
    rate = turned / cfg.control_period
    assert rate < 0 and speed == pytest.approx(sim.camera.intrinsics.focal_px * rate, rel=0.1)
    blurred = camera.apply(turning, np.random.default_rng(0), speed).astype(np.float64)
    sharp = turning.astype(np.float64)
    # Edge energy (squared differences; a smeared edge keeps its total variation, not this):
    dx = lambda im: np.square(np.diff(im, axis=1)).mean()  # noqa: E731
    dy = lambda im: np.square(np.diff(im, axis=0)).mean()  # noqa: E731
    assert dx(blurred) < 0.4 * dx(sharp)  # along the motion: vertical edges smeared (0.17)
    assert dy(blurred) > 0.7 * dy(sharp)  # horizontal edges kept, but at their ends (0.83)


def test_motion_blur_is_a_centred_segment_of_the_blur_length() -> None:
    """Ground truth is for the mid-exposure pose: the smear is centred and as long as asked."""
    from sim_render.sensor import blur_kernel

    frame = np.zeros((4, 101, 3), dtype=np.uint8)
    frame[:, 50] = 200
    for length in (2.0, 3.0, 7.5):
        k = blur_kernel(length)
        assert (k / k.max()).sum() == pytest.approx(length)
        out = SensorModel(shutter_ms=1.0).apply(frame, np.random.default_rng(0), 1000 * length)
        row = out[2, :, 0].astype(np.float64)
        assert (row * np.arange(101)).sum() / row.sum() == pytest.approx(50.0, abs=0.05)
        assert np.count_nonzero(row) == len(k)
    assert blur_kernel(0.8).tolist() == [1.0]
