"""The memory observation (``lfe_vision/ShootMemory-v0``): columns recounted by hand, vector env.

The memory columns of a scripted episode are recounted here from the environment's own infos
(which object was in view, its exact features) and the actions sent, without
``lfe_vision.memory``: the periods since each object was last in view, the sums of the wheel
commands since then, the features it last showed.
"""

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import SyncVectorEnv

from lfe_vision.actions import Action
from sim_render import Placement
from sim_render.gym_env import ShootEnv
from sim_render.gym_obs import N_OBS, OBS_MEMORY_COLUMNS
from sim_render.gym_vector import ShootVectorEnv

#: Wheel command of each letter: forward, stop, back.
WHEEL = {"F": 1, "S": 0, "B": -1}


def recount(infos: list[dict], actions: list[int]) -> dict[str, float]:
    """The memory at ``infos[-1]`` from the infos and actions alone (``actions[k]`` follows
    ``infos[k]``)."""
    out: dict[str, float] = {}
    for obj, flag, cols in (("ball", "ball_visible", (0, 1)), ("goal", "goal_visible", (2, 3, 4))):
        seen = [k for k, info in enumerate(infos) if info[flag]]
        last = seen[-1] if seen else -1
        since = actions[last:] if seen else actions  # the commands sent after that view
        turn = sum(WHEEL[Action(a).name[1]] - WHEEL[Action(a).name[0]] for a in since)
        drive = sum(WHEEL[Action(a).name[1]] + WHEEL[Action(a).name[0]] for a in since)
        feats = infos[last]["features"] if seen else np.zeros(5)
        tags = ("size", "pos") if obj == "ball" else ("size", "pos", "orient")
        for tag, c in zip(tags, cols, strict=True):
            out[f"{obj}_last_{tag}"] = float(np.float32(feats[c]))
        out[f"{obj}_since"] = float(len(since))
        out[f"{obj}_turn"] = float(turn)
        out[f"{obj}_drive"] = float(drive)
    return out


def memory_of(obs: np.ndarray) -> dict[str, float]:
    return {name: float(v) for name, v in zip(OBS_MEMORY_COLUMNS[N_OBS:], obs[N_OBS:], strict=True)}


def test_memory_columns_of_a_scripted_episode_equal_a_recount(config):
    """Spin right until the ball and the goal leave the view, drive, spin back until found."""
    env = gym.make("lfe_vision/ShootMemory-v0")
    try:
        gx = config.goal_line_x
        obs, info = env.reset(
            seed=3, options={"placement": Placement(gx - 1.2, 0.0, 0.0, gx - 0.8, 0.0)}
        )
        assert obs.shape == (len(OBS_MEMORY_COLUMNS),) and env.observation_space.contains(obs)
        infos, actions = [info], []
        lost = found = False
        script = [int(Action.FB)] * 60 + [int(Action.FF)] * 10 + [int(Action.BF)] * 90
        for a in script:
            obs, _, term, trunc, info = env.step(a)
            actions.append(a)
            infos.append(info)
            assert memory_of(obs) == recount(infos, actions), len(actions)
            lost |= not info["ball_visible"] and not info["goal_visible"]
            found |= lost and info["ball_visible"]
            assert not (term or trunc)
        # The script covers an object lost for many periods, while driving, and found again.
        assert lost and found
        # A new episode forgets everything: the start view itself, counters 0.
        obs, info = env.reset(seed=4, options={"kind": "anywhere"})
        assert memory_of(obs) == recount([info], [])
    finally:
        env.close()


def test_never_seen_objects_count_from_the_episode_start(config):
    env = ShootEnv(config, obs="memory")
    try:
        # Ball and goal behind the robot: nothing in view at the start.
        gx = config.goal_line_x
        obs, info = env.reset(
            seed=0, options={"placement": Placement(gx - 1.0, 0.0, np.pi, gx - 0.6, 0.3)}
        )
        assert not info["ball_visible"] and not info["goal_visible"]
        infos, actions = [info], []
        for a in [int(Action.SS)] * 3 + [int(Action.BB)] * 4:
            obs, *_, info = env.step(a)
            infos.append(info)
            actions.append(a)
        m = memory_of(obs)
        assert m == recount(infos, actions)
        assert m["ball_since"] == 7 and m["ball_drive"] == -8 and m["ball_last_size"] == 0
    finally:
        env.close()


@pytest.fixture(scope="module")
def noisy(config):
    return replace(
        config, wheel_speed_noise=0.1, command_drop_prob=0.05, sensor_delay=1, max_steps=45
    )


def test_vector_memory_env_equals_single_envs_across_autoresets(noisy):
    n = 4
    vec = ShootVectorEnv(n, noisy, obs="memory", threads=1, difficulty=(0.0, 0.3))
    sync = SyncVectorEnv([lambda: ShootEnv(noisy, obs="memory", difficulty=(0.0, 0.3))] * n)
    try:
        a, b = vec.reset(seed=5), sync.reset(seed=5)
        np.testing.assert_array_equal(a[0], b[0])
        rng = np.random.default_rng(2)
        resets = 0
        for _ in range(120):
            actions = rng.integers(0, 9, n)
            a, b = vec.step(actions), sync.step(actions)
            for x, y in zip(a[:4], b[:4], strict=True):
                np.testing.assert_array_equal(x, y)
            resets += int((a[4]["steps"] == 0).sum())
        assert resets >= 4
    finally:
        vec.close()
        sync.close()


def test_make_vec_gives_the_native_memory_env():
    envs = gym.make_vec("lfe_vision/ShootMemory-v0", num_envs=2)
    try:
        assert isinstance(envs.unwrapped, ShootVectorEnv)
        obs, _ = envs.reset(seed=0)
        assert obs.shape == (2, len(OBS_MEMORY_COLUMNS))
    finally:
        envs.close()
