"""Disturbances: each one changes what it should, measured against an independent truth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lfe_tools.rollouts.disturbances import (
    BODY_RGB,
    DEFAULT,
    SWEEPS,
    Disturbances,
    FrameDisturber,
    chassis_rows,
)
from lfe_tools.rollouts.episodes import EpisodeSpec, episode_steps
from lfe_vision.actions import Action
from lfe_vision.errors import ConfigError
from lfe_vision.perception import Perception, PerceptionConfig
from lfe_vision.perception.config import SmoothingConfig
from sim_render import PlacementSampler, SceneConfig, SoccerSim
from sim_render.placement import Placement


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("sensor_delay", -1),
        ("sensor_delay", 1.5),
        ("motor_lag", -0.1),
        ("wheel_speed_noise", float("nan")),
        ("command_drop_prob", 1.0),
        ("light_scale", 0.0),
        ("body_rows", -3),
        ("colour_shift", 1.5),
        ("blur", -1.0),
        ("pixel_noise", -2.0),
        ("frame_drop_prob", 1.2),
        ("drop_mode", "grey"),
    ],
)
def test_bad_values_name_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        Disturbances(**{field: value})


def test_unknown_key_and_round_trip():
    assert Disturbances.from_dict(DEFAULT.to_dict()) == DEFAULT
    with pytest.raises(ConfigError, match="delay_ms"):
        Disturbances.from_dict({"delay_ms": 33})


def test_scene_level_fields_map_onto_scene_config():
    base = SceneConfig()
    d = Disturbances(
        sensor_delay=3,
        motor_lag=0.25,
        wheel_speed_noise=0.1,
        command_drop_prob=0.2,
        light_scale=0.5,
    )
    cfg = d.scene(base)
    assert (cfg.sensor_delay, cfg.motor_lag) == (3, 0.25)
    assert (cfg.wheel_speed_noise, cfg.command_drop_prob) == (0.1, 0.2)
    assert cfg.light_intensity == pytest.approx(0.5 * base.light_intensity)
    assert cfg.ambient == pytest.approx(0.5 * base.ambient)
    assert cfg.ball_radius == base.ball_radius  # nothing else changes


def test_default_level_is_the_papers_robot():
    cfg = DEFAULT.scene()
    assert cfg.sensor_delay * cfg.control_period == pytest.approx(0.033)
    assert cfg.motor_lag == pytest.approx(0.1)
    assert 0 < cfg.wheel_speed_noise <= 0.1 and 0 < DEFAULT.pixel_noise <= 3


def test_every_sweep_passes_through_the_default_level():
    for sweep in SWEEPS.values():
        cells = [sweep.at(DEFAULT, s) for s in sweep.strengths]
        assert DEFAULT in cells, sweep.name
        assert all(c.scene() is not None for c in cells)


# -- frame level -----------------------------------------------------------------------------
def _grey(value: int = 128) -> np.ndarray:
    return np.full((480, 512, 3), value, dtype=np.uint8)


@pytest.mark.parametrize("sigma", [2.0, 8.0])
def test_pixel_noise_has_the_configured_sigma(sigma):
    rng = np.random.default_rng(0)
    disturb = FrameDisturber(Disturbances(pixel_noise=sigma))
    frame = _grey()
    a = disturb.apply(frame, rng).astype(float) - 128
    b = disturb.apply(frame, rng).astype(float) - 128
    # Rounding adds variance 1/12.
    assert a.std() == pytest.approx(math.sqrt(sigma**2 + 1 / 12), rel=0.01)
    assert abs(a.mean()) < 0.05
    assert np.mean(a != b) > 0.5  # new noise every frame
    again = FrameDisturber(Disturbances(pixel_noise=sigma)).apply(frame, np.random.default_rng(0))
    assert np.array_equal(again, a.astype(np.int16) + 128)  # seeded
    assert np.array_equal(frame, _grey())  # input untouched


def test_blur_turns_a_step_edge_into_the_gaussian_cdf():
    frame = np.zeros((480, 512, 3), dtype=np.uint8)
    frame[:, 256:] = 200
    sigma = 2.0
    out = FrameDisturber(Disturbances(blur=sigma)).apply(frame, np.random.default_rng(0))
    cols = np.arange(240, 272)
    # Pixel c covers [c, c+1); the edge is at 256: the mean of Phi over the pixel, ~ Phi at centre.
    want = 200 * 0.5 * (1 + np.vectorize(math.erf)((cols + 0.5 - 256) / (sigma * math.sqrt(2))))
    np.testing.assert_allclose(out[240, cols, 1], want, atol=3)
    assert out[240, 250, 1] > 0 and out[240, 258, 1] < 190  # measurably blurred


def test_colour_shift_is_a_white_balance_gain():
    out = FrameDisturber(Disturbances(colour_shift=0.2)).apply(_grey(100), np.random.default_rng(0))
    assert tuple(out[0, 0]) == (120, 100, 80)


def test_frame_drops_black_and_repeat():
    rng = np.random.default_rng(1)
    frames = [_grey(v) for v in range(10, 210)]
    black = FrameDisturber(Disturbances(frame_drop_prob=0.3))
    out = [black.apply(f, rng) for f in frames]
    dropped = [not o.any() for o in out]
    assert all(np.array_equal(o, f) for o, f, d in zip(out, frames, dropped, strict=True) if not d)
    assert 0.3 - 3 * math.sqrt(0.21 / 200) < np.mean(dropped) < 0.3 + 3 * math.sqrt(0.21 / 200)
    repeat = FrameDisturber(Disturbances(frame_drop_prob=0.5, drop_mode="repeat"))
    out = [repeat.apply(f, rng) for f in frames]
    for k in range(1, len(out)):
        assert np.array_equal(out[k], frames[k]) or np.array_equal(out[k], out[k - 1])
    assert sum(np.array_equal(out[k], out[k - 1]) for k in range(1, len(out))) > 50


# -- with the simulator and the renderer ----------------------------------------------------
@pytest.fixture(scope="module")
def placement() -> Placement:
    return PlacementSampler(SceneConfig(), "visible").sample(1, seed=5)[0]


class _Scripted:
    """A controller that replays a fixed action list and keeps every frame it is given."""

    def __init__(self, actions):
        self.actions = actions
        self.frames = []

    def reset(self):
        self.frames = []

    def act(self, frame):
        self.frames.append(frame)
        return self.actions[len(self.frames) - 1], {"state": -1}


def _frames(config: SceneConfig, placement: Placement, actions) -> list[np.ndarray]:
    spec = EpisodeSpec(config, {})
    ctrl = _Scripted(actions)
    for rec in episode_steps(spec, placement, 0, controller=ctrl):
        if rec["step"] + 1 >= len(actions):
            break
    return ctrl.frames


def test_delayed_stream_is_the_undelayed_stream_shifted(placement):
    actions = [Action.FS] * 6 + [Action.FF] * 6 + [Action.BF] * 6
    now = _frames(Disturbances(sensor_delay=0).scene(), placement, actions)
    late = _frames(Disturbances(sensor_delay=3).scene(), placement, actions)
    assert len(now) == len(late) == len(actions)
    assert not np.array_equal(now[0], now[5])  # the view changes
    for k in range(len(actions)):
        assert np.array_equal(late[k], now[max(0, k - 3)]), k


def test_dropped_frame_gives_not_visible_or_a_prediction(placement):
    actions = [Action.SS] * 8
    frames = _frames(SceneConfig(), placement, actions)
    frames[5] = FrameDisturber(Disturbances(frame_drop_prob=1.0)).apply(
        frames[5], np.random.default_rng(0)
    )
    raw = [f for f in Perception().extract_batch(frames, sequence=True)]
    assert raw[4].ball_visible and not raw[5].ball_visible and not raw[5].goal_visible
    smooth = Perception(PerceptionConfig(smoothing=SmoothingConfig(enabled=True)))
    kal = smooth.extract_batch(frames, sequence=True)
    assert kal[5].ball_visible and kal[5].goal_visible  # predict-only step
    # The robot stands still, so the prediction stays at the estimate before the drop.
    np.testing.assert_allclose(kal[5].vector(), kal[4].vector(), atol=1.0)


def test_body_band_matches_the_rendered_chassis(sim, renderer, placement):
    import mujoco

    from sim_render.gl import make_renderer
    from sim_render.scene import CAMERA_NAME

    sim.reset(placement, seed=0)
    hidden = renderer.render(sim.data)
    full = make_renderer(sim.model, 480, 512)  # default options draw the robot's group too
    try:
        opt = mujoco.MjvOption()
        full.update_scene(sim.data, camera=CAMERA_NAME, scene_option=opt)
        shown = full.render().copy()
    finally:
        full.close()
    changed = np.flatnonzero((hidden != shown).any(axis=(1, 2)))
    rows = chassis_rows(sim.config)
    assert 80 < rows < 140
    assert changed.min() == pytest.approx(480 - rows, abs=2)
    band = FrameDisturber(Disturbances(body_rows=rows)).apply(hidden, np.random.default_rng(0))
    assert (band[480 - rows :] == BODY_RGB).all() and np.array_equal(
        band[: 480 - rows], hidden[: 480 - rows]
    )
    # The painted colour is the rendered chassis' (within its shading).
    assert np.abs(shown[-20:, 200:300].reshape(-1, 3).mean(axis=0) - BODY_RGB).max() < 20


def test_light_scale_darkens_the_frame(placement):
    from sim_render.render import Renderer

    means = []
    for scale in (0.5, 1.0, 1.5):
        cfg = Disturbances(light_scale=scale).scene()
        s = SoccerSim(cfg)
        s.reset(placement, seed=0)
        with Renderer(s.model, cfg) as r:
            means.append(r.render(s.data).mean())
    assert means[0] < means[1] - 10 and means[1] < means[2] - 10


def _spin_rates(d: Disturbances, actions, placement) -> np.ndarray:
    sim = SoccerSim(d.scene())
    sim.reset(placement, seed=3)
    rates = []
    for a in actions:
        sim.step(a, observe=False)
        rates.append(sim.data.qvel[8])  # yaw rate
    return np.array(rates)


@pytest.mark.parametrize("tau", [0.1, 0.3])
def test_motor_lag_is_a_first_order_response_with_the_configured_time_constant(tau, placement):
    cfg = SceneConfig()
    n = 14
    rates = _spin_rates(Disturbances(motor_lag=tau), [Action.FB] * n, placement)
    gap = 1 - rates / -cfg.max_yaw_rate  # first order: gap_k = c exp(-k T / tau)
    k = np.arange(2, n)
    slope = np.polyfit(k, np.log(gap[2:]), 1)[0]
    assert -cfg.control_period / slope == pytest.approx(tau, rel=0.05)
    instant = _spin_rates(Disturbances(motor_lag=0.0), [Action.FB] * 2, placement)
    np.testing.assert_allclose(instant / -cfg.max_yaw_rate, 1.0, atol=0.01)


def test_command_noise_and_drops_change_the_commands_as_configured(placement):
    cfg = SceneConfig()
    n = 300
    # Instant motors: the yaw rate of each period is the commanded one.
    rates = _spin_rates(
        Disturbances(motor_lag=0.0, wheel_speed_noise=0.2), [Action.FB] * n, placement
    )
    rel = rates / -cfg.max_yaw_rate
    # rel = 1 + sigma (n_l + n_r) / 2, i.e. N(1, s^2) with s = sigma / sqrt(2), and the actuator
    # saturates at full speed: min(1, 1 + s Z) has mean 1 - s / sqrt(2 pi), and the slowed
    # periods (half of them) are half-normal with RMS s.
    s = 0.2 / math.sqrt(2)
    assert rel.max() <= 1 + 1e-6
    assert rel.mean() == pytest.approx(1 - s / math.sqrt(2 * math.pi), abs=0.015)
    slow = rel[rel < 1 - 1e-3] - 1  # (the servo leaves ~1e-4 of the previous period)
    assert len(slow) == pytest.approx(n / 2, abs=3 * math.sqrt(n / 4))
    assert math.sqrt(np.mean(slow**2)) == pytest.approx(s, rel=0.15)
    alternating = [Action.FB, Action.BF] * (n // 2)
    rates = _spin_rates(Disturbances(motor_lag=0.0, command_drop_prob=0.25), alternating, placement)
    wanted = np.array([-1.0 if a is Action.FB else 1.0 for a in alternating])
    kept_old = np.mean(np.sign(rates) != wanted)
    assert kept_old == pytest.approx(0.25, abs=3 * math.sqrt(0.25 * 0.75 / n))


# -- the controller always acts ---------------------------------------------------------------
@pytest.fixture(scope="module")
def clip(placement) -> list[np.ndarray]:
    return _frames(SceneConfig(), placement, [Action.FS] * 6 + [Action.FF] * 6)


@pytest.fixture(scope="module")
def controllers():
    from lfe_vision.control import Controller
    from lfe_vision.states.statemap import State, StateMap

    # Two wide states in the transformed space: forward near, turn far.
    smap = StateMap(
        [
            State(np.array([5.0, 0, 4.5, 0, 0]), np.eye(5) * 0.3, int(Action.FF), 1, 7.0),
            State(np.array([3.5, 0, 3.5, 0, 0]), np.eye(5) * 0.3, int(Action.FS), 2, 7.0),
        ]
    )
    return [
        Controller(smap, Perception(PerceptionConfig(smoothing=SmoothingConfig(enabled=on))))
        for on in (False, True)
    ]


frame_disturbances = st.builds(
    Disturbances,
    body_rows=st.integers(0, 480),
    colour_shift=st.floats(-1.0, 1.0),
    blur=st.sampled_from([0.0, 0.5, 3.0, 10.0]),
    pixel_noise=st.sampled_from([0.0, 1.0, 40.0, 255.0]),
    frame_drop_prob=st.floats(0.0, 1.0),
    drop_mode=st.sampled_from(["black", "repeat"]),
)


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(d=frame_disturbances, seed=st.integers(0, 2**31))
def test_controller_always_returns_an_action_under_frame_disturbances(d, seed, clip, controllers):
    rng = np.random.default_rng(seed)
    for ctrl in controllers:
        disturb = FrameDisturber(d)
        ctrl.reset()
        for frame in clip:
            action, info = ctrl.act(disturb.apply(frame, rng))
            assert isinstance(action, Action) and isinstance(info["state"], int)


def test_controller_always_acts_at_the_strongest_simulator_disturbances(placement, controllers):
    extreme = Disturbances(
        sensor_delay=30,
        motor_lag=2.0,
        wheel_speed_noise=2.0,
        command_drop_prob=0.99,
        light_scale=3.0,
        pixel_noise=255.0,
        blur=10.0,
        frame_drop_prob=0.5,
        body_rows=480,
    )
    cfg = extreme.scene(SceneConfig(max_steps=25))
    for ctrl in controllers:
        spec = EpisodeSpec(
            cfg,
            {},
            frame_hook="lfe_tools.rollouts.disturbances:FrameDisturber.from_dict",
            frame_hook_config=extreme.to_dict(),
        )
        recs = list(episode_steps(spec, placement, 0, controller=ctrl))
        assert recs[-1]["outcome"].done
        assert all(isinstance(r["action"], Action) for r in recs)
