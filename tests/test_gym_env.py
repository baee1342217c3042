"""The Gymnasium environment: API conformance, seeding, rewards, termination, observations."""

from dataclasses import replace

import cv2
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lfe_tools.training import PERCEIVED_ENV_ID
from lfe_tools.training.gym_perceived import ShootPerceivedEnv
from lfe_vision.actions import Action
from lfe_vision.errors import ActionError, ConfigError, EpisodeError
from sim_render import Outcome, Placement, SoccerSim
from sim_render.envs import ENV_IDS
from sim_render.gym_env import ShootEnv
from sim_render.gym_obs import OBS_COLUMNS, OBS_HIGH, OBS_LOW
from sim_render.gym_reward import SHAPING_SCALE, potential


@pytest.fixture(scope="module")
def env():
    e = ShootEnv()
    yield e
    e.close()


def scoring_placement(config) -> Placement:
    """Ball on the goal line in front of the goal, robot behind it facing the goal."""
    gx = config.goal_line_x
    return Placement(gx - 0.35, 0.0, 0.0, gx, 0.0)


def run(env, actions, **reset):
    obs, info = env.reset(**reset)
    out = [(obs, 0.0, False, False, info)]
    for a in actions:
        out.append(env.step(a))
        if out[-1][2] or out[-1][3]:
            break
    return out


@pytest.mark.parametrize(
    "env_id,cls,obs",
    [
        (ENV_IDS[0], ShootEnv, "features"),
        (ENV_IDS[1], ShootEnv, "pixels"),
        (ENV_IDS[2], ShootEnv, "memory"),
        (PERCEIVED_ENV_ID, ShootPerceivedEnv, "perceived"),
    ],
)
@pytest.mark.parametrize("kwargs", [{}, {"kind": "anywhere", "reward": "shaped"}])
def test_check_env_passes_for_every_observation(env_id, cls, obs, kwargs):
    env = gym.make(env_id, **kwargs)
    try:
        assert type(env.unwrapped) is cls and env.unwrapped.env_config.obs == obs
        check_env(env.unwrapped)
    finally:
        env.close()


def test_seeded_resets_repeat_the_observation_sequence(env):
    actions = [0, 3, 3, 0, 1, 4, 0, 6]
    a = run(env, actions, seed=7)
    b = run(env, actions, seed=7)
    c = run(env, actions, seed=8)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:4] == y[1:4]
    assert not np.array_equal(a[0][0], c[0][0])
    # An unseeded reset continues the seeded stream: the same after the same seed.
    env.reset(seed=3)
    first = env.reset()[0]
    env.reset(seed=3)
    np.testing.assert_array_equal(env.reset()[0], first)


def test_feature_observation_columns_match_the_ground_truth(env):
    obs, info = env.reset(seed=1)
    hidden = 0
    for a in [2] * 25:  # spin in place: ball and goal leave the view
        assert obs in env.observation_space and obs.dtype == np.float32
        robot, ball = env.sim.observed_state
        truth = env.sim.camera.compute(robot, ball).vectors[0]  # NaN where hidden
        vis = np.isfinite(truth)
        hidden += int((~vis).any())
        np.testing.assert_array_equal(info["features"][vis], truth[vis])
        np.testing.assert_allclose(obs[:5][vis], truth[vis].astype(np.float32))
        assert (obs[:5][~vis] == 0.0).all() and (info["features"][~vis] == 0.0).all()
        assert obs[5] == vis[0] == info["ball_visible"] and obs[6] == vis[2] == info["goal_visible"]
        assert (obs[7], obs[8]) == (info["ball_side"], info["goal_side"])
        obs, _, _, _, info = env.step(a)
    assert hidden >= 5
    assert len(OBS_COLUMNS) == env.observation_space.shape[0] == 9
    assert np.isfinite(OBS_LOW).all() and np.isfinite(OBS_HIGH).all()


def test_scoring_gives_reward_one_and_terminates_like_the_simulator(env, config):
    place = scoring_placement(config)
    sim = SoccerSim(config)
    sim.reset(place, seed=0)
    steps = run(env, [Action.FF] * 100, seed=0, options={"placement": place})
    for k, (_, reward, terminated, truncated, info) in enumerate(steps[1:], start=1):
        res = sim.step(Action.FF)
        assert info["outcome"] == res.outcome.name and info["steps"] == k
        assert reward == (1.0 if res.outcome is Outcome.SCORED else 0.0)
        assert (terminated, truncated) == (res.terminated, res.truncated)
    _, reward, terminated, truncated, info = steps[-1]
    assert (reward, terminated, truncated, info["outcome"]) == (1.0, True, False, "SCORED")
    with pytest.raises(EpisodeError, match="episode is over"):
        env.step(Action.FF)


@pytest.mark.parametrize(
    "name,place",
    [
        ("ROBOT_OUT", lambda c: Placement(-0.5 * c.field_length + 0.3, 0.0, np.pi, 0.0, 0.0)),
        (
            "BALL_OUT",
            lambda c: Placement(
                0.0, 0.5 * c.field_width - 0.45, np.pi / 2, 0.0, 0.5 * c.field_width - 0.15
            ),
        ),
    ],
)
def test_failures_terminate_without_reward(env, config, name, place):
    steps = run(env, [Action.FF] * 100, seed=0, options={"placement": place(config)})
    _, reward, terminated, truncated, info = steps[-1]
    assert (reward, terminated, truncated, info["outcome"]) == (0.0, True, False, name)
    assert all(s[1] == 0.0 for s in steps)


def test_truncation_at_the_scene_step_limit(config):
    env = ShootEnv(replace(config, max_steps=5))
    steps = run(env, [Action.SS] * 10, seed=0)
    assert len(steps) == 6
    assert [s[3] for s in steps] == [False] * 5 + [True]
    assert not any(s[2] for s in steps)
    assert steps[-1][4]["outcome"] == "TIMEOUT" and steps[-1][4]["steps"] == 5


def test_shaped_reward_telescopes_to_the_potential_change(config):
    env = ShootEnv(config, reward="shaped")
    place = scoring_placement(config)
    steps = run(env, [Action.FF] * 100, seed=0, options={"placement": place})
    total = sum(s[1] for s in steps)
    start = potential(config, place.robot, np.r_[place.ball, config.ball_radius])[0]
    end = potential(config, env.sim.robot, env.sim.ball)[0]
    assert total == pytest.approx(1.0 + SHAPING_SCALE * (end - start))
    assert all(s[1] > 0 for s in steps[1:])  # pushing the ball in pays every step


def test_options_kind_placement_and_difficulty(env):
    place = Placement(0.1, 0.2, 0.3, 1.0, -0.4)
    env.reset(seed=0, options={"placement": place})
    np.testing.assert_allclose(env.sim.robot, place.robot)
    env.reset(seed=0, options={"kind": "anywhere"})
    env.reset(seed=0, options={"difficulty": 0.0})
    assert env.sim.placement.ball_x > 1.2  # d = 0: ball close to the goal mouth


@pytest.mark.parametrize(
    "options,match",
    [
        ({"kind": "nowhere"}, "placement kind 'nowhere'"),
        ({"difficulty": (0.8, 0.2)}, r"difficulty must lie in \[0, 1\]"),
        ({"difficulty": "hard"}, "difficulty must be a number"),
        ({"placement": (0.0, 0.0, 0.0, 1.0, 0.0)}, "placement must be a sim_render.Placement"),
        ({"speed": 2.0}, r"unknown reset option key\(s\) \['speed'\]; known: "),
    ],
)
def test_bad_reset_options_raise_config_error(env, options, match):
    with pytest.raises(ConfigError, match=match):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"obs": "depth"}, "unknown obs 'depth'"),
        ({"obs": "perceived"}, "ShootPerceivedEnv"),
        ({"reward": "dense"}, "unknown reward 'dense'"),
        ({"render_mode": "human"}, "unknown render_mode 'human'"),
        ({"obs": "pixels", "pixel_shape": (84,)}, r"pixel_shape must be \(height, width\)"),
        ({"obs": "pixels", "pixel_shape": (84, 0)}, "pixel_shape must be two positive ints"),
        ({"pixel_shape": (84, 84)}, "pixel_shape applies to obs='pixels' only"),
        ({"kind": "nowhere"}, "placement kind 'nowhere'"),
    ],
)
def test_bad_constructor_arguments_raise_config_error(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        ShootEnv(**kwargs)


def test_bad_actions_and_order(config):
    env = ShootEnv(config)
    with pytest.raises(EpisodeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ActionError, match="unknown action 9"):
        env.step(9)
    env.step(np.array(3))  # 0-d integer arrays are actions too


def test_pixels_are_uint8_onboard_frames_resized_with_inter_area(config):
    full = ShootEnv(config, obs="pixels")
    small = ShootEnv(config, obs="pixels", pixel_shape=(84, 96))
    try:
        frame, _ = full.reset(seed=2)
        obs, _ = small.reset(seed=2)
        assert frame.shape == (config.image_height, config.image_width, 3)
        assert obs.shape == (84, 96, 3) and obs.dtype == np.uint8
        assert small.observation_space.shape == (84, 96, 3)
        np.testing.assert_array_equal(
            obs, cv2.resize(frame, (96, 84), interpolation=cv2.INTER_AREA)
        )
        frame2 = full.step(Action.FF)[0]
        assert frame2.shape == frame.shape and not np.array_equal(frame2, frame)
    finally:
        full.close()
        small.close()


def test_render_gives_the_overview_frame(config):
    env = ShootEnv(config, render_mode="rgb_array")
    try:
        env.reset(seed=0)
        frame = env.render()
        assert frame.shape == (config.image_height, config.image_width, 3)
        assert frame.dtype == np.uint8 and frame.std() > 5
    finally:
        env.close()
        env.close()  # closing twice is allowed
    assert ShootEnv(config).render() is None


def test_sensor_delay_shows_older_views(config):
    delayed = ShootEnv(replace(config, sensor_delay=2))
    now = ShootEnv(config)
    actions = [Action.SF] * 8
    a = run(delayed, actions, seed=4)
    b = run(now, actions, seed=4)
    for k in range(len(a)):
        np.testing.assert_array_equal(a[k][0], b[max(k - 2, 0)][0])


def test_perceived_observation_is_close_to_the_exact_one(config):
    perceived = ShootPerceivedEnv(config)
    exact = ShootEnv(config)
    try:
        for seed in (0, 1):
            p, info = perceived.reset(seed=seed, options={"difficulty": (0.0, 0.3)})
            e, _ = exact.reset(seed=seed, options={"difficulty": (0.0, 0.3)})
            for _ in range(3):
                assert p[5] == e[5] == 1 and p[6] == e[6] == 1
                np.testing.assert_array_equal(p[5:], e[5:])
                np.testing.assert_allclose(p[:4], e[:4], atol=3.0)
                assert abs(p[4] - e[4]) < 0.05
                p, *_, info = perceived.step(Action.SS)
                e, *_ = exact.step(Action.SS)
        np.testing.assert_allclose(info["features"][:4], e[:4], rtol=1e-5, atol=1e-4)
    finally:
        perceived.close()
