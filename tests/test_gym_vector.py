"""The native vector environment must equal N single environments, step for step."""

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from lfe_vision.actions import Action
from lfe_vision.errors import ActionError, ConfigError, EpisodeError
from sim_render import Placement
from sim_render.gym_env import ShootEnv
from sim_render.gym_vector import ShootVectorEnv


@pytest.fixture(scope="module")
def noisy(config):
    """Execution noise, one frame of latency and short episodes: every code path, quickly."""
    return replace(
        config, wheel_speed_noise=0.1, command_drop_prob=0.05, sensor_delay=1, max_steps=45
    )


def singles(cfg, n, **kwargs):
    return SyncVectorEnv([lambda: ShootEnv(cfg, **kwargs) for _ in range(n)])


def assert_same(a, b):
    """Equal step results (obs, rewards, terminated, truncated, infos), NaN equal to NaN."""
    for x, y in zip(a[:-1], b[:-1], strict=True):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)
    assert set(a[-1]) == set(b[-1])
    for key in a[-1]:
        x, y = a[-1][key], b[-1][key]
        assert x.dtype == y.dtype and x.shape == y.shape, key
        if x.dtype == object:
            assert list(x) == list(y), key
        else:
            np.testing.assert_array_equal(x, y, err_msg=key)


@pytest.mark.parametrize("reward", ["sparse", "shaped"])
def test_vector_env_equals_single_envs_across_episodes(noisy, reward):
    n = 4
    kwargs = {"reward": reward, "difficulty": (0.0, 0.0)}
    vec, sync = ShootVectorEnv(n, noisy, threads=2, **kwargs), singles(noisy, n, **kwargs)
    try:
        assert_same(vec.reset(seed=11), sync.reset(seed=11))
        rng = np.random.default_rng(1)
        scored = terminated = truncated = resets = 0
        for _ in range(150):
            # Mostly straight ahead (episodes that score), some turns and stops.
            actions = np.where(rng.random(n) < 0.8, int(Action.FF), rng.integers(0, 9, n))
            a, b = vec.step(actions), sync.step(actions)
            assert_same(a, b)
            scored += int((a[1] >= 0.5).sum())
            terminated += int(a[2].sum())
            truncated += int(a[3].sum())
            resets += int((a[4]["steps"] == 0).sum())
        assert scored >= 2 and terminated >= scored and truncated >= 2 and resets >= 8
    finally:
        vec.close()
        sync.close()


def test_seed_lists_options_and_reset_mask_match_single_envs(noisy):
    n = 3
    vec, sync = ShootVectorEnv(n, noisy), singles(noisy, n)
    try:
        opts = {"kind": "anywhere"}
        assert_same(
            vec.reset(seed=[5, 9, 2], options=opts), sync.reset(seed=[5, 9, 2], options=opts)
        )
        for _ in range(4):
            assert_same(vec.step(np.array([0, 3, 6])), sync.step(np.array([0, 3, 6])))
        mask = np.array([False, True, False])
        assert_same(
            vec.reset(seed=21, options={"reset_mask": mask, "difficulty": 0.0}),
            sync.reset(seed=21, options={"reset_mask": mask, "difficulty": 0.0}),
        )
        for _ in range(4):
            assert_same(vec.step(np.array([1, 1, 1])), sync.step(np.array([1, 1, 1])))
    finally:
        vec.close()
        sync.close()


def test_next_step_autoreset(config):
    gx = config.goal_line_x
    place = Placement(gx - 0.35, 0.0, 0.0, gx, 0.0)
    with ShootVectorEnv(2, config) as vec:
        assert vec.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
        vec.reset(seed=0, options={"placement": place})
        for _ in range(100):
            obs, rewards, terminated, truncated, info = vec.step(np.zeros(2, dtype=int))
            if terminated.any():
                break
        assert (
            terminated.all() and (rewards == 1.0).all() and list(info["outcome"]) == ["SCORED"] * 2
        )
        # The next step resets instead of stepping: reward 0, not done, step count 0.
        obs2, rewards, terminated, truncated, info = vec.step(np.full(2, int(Action.BB)))
        assert (rewards == 0).all() and not terminated.any() and not truncated.any()
        assert (info["steps"] == 0).all() and list(info["outcome"]) == ["RUNNING"] * 2
        assert obs2 in vec.observation_space and not np.array_equal(obs2, obs)


def test_make_vec_uses_the_native_vector_env():
    envs = gym.make_vec("lfe_vision/Shoot-v0", num_envs=3)
    try:
        assert isinstance(envs.unwrapped, ShootVectorEnv)
        assert envs.observation_space.shape == (3, 9) and envs.action_space.shape == (3,)
        obs, info = envs.reset(seed=0)
        assert obs.shape == (3, 9) and obs.dtype == np.float32 and info["features"].shape == (3, 5)
    finally:
        envs.close()


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"num_envs": 0}, "num_envs must be a positive int"),
        ({"obs": "pixels"}, "observes obs='features' or 'memory' only"),
        ({"render_mode": "rgb_array"}, "does not render"),
        ({"reward": "dense"}, "unknown reward 'dense'"),
        ({"difficulty": (0.9, 0.1)}, "difficulty must lie"),
    ],
)
def test_bad_constructor_arguments_raise_config_error(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        ShootVectorEnv(**{"num_envs": 2, **kwargs})


def test_bad_step_and_reset_inputs(config):
    with ShootVectorEnv(2, config) as vec:
        with pytest.raises(EpisodeError, match="reset"):
            vec.step(np.zeros(2, dtype=int))
        with pytest.raises(ConfigError, match="expected 2 seeds"):
            vec.reset(seed=[1, 2, 3])
        with pytest.raises(
            ConfigError, match=r"unknown reset option key\(s\) \['speed'\]; known: "
        ):
            vec.reset(seed=0, options={"speed": 1})
        vec.reset(seed=0)
        with pytest.raises(ConfigError, match="expected 2 actions"):
            vec.step(np.zeros(3, dtype=int))
        with pytest.raises(ActionError, match="unknown action 9"):
            vec.step(np.array([0, 9]))
        with pytest.raises(ConfigError, match="reset_mask must be a bool array"):
            vec.reset(options={"reset_mask": np.array([1, 0])})
