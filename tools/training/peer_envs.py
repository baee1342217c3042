"""The peers' training environments: the shooting task as Stable-Baselines3 vector environments.

Both apply the Q-learning baseline's start protocol (``PeerConfig.starts``: the LEM schedule by
training steps, a share of ``anywhere`` starts from its last stage on) through the Gymnasium
environments' reset options, and cut training episodes after ``max_episode_steps`` periods as
truncations (``info["TimeLimit.truncated"]``, so SB3 bootstraps from them), as Q-learning does.
One SB3 step is one decision, held for ``action_repeat`` control periods (its reward is the sum
over them); training steps (``StepCounter.steps``) count control periods. The reward is the
environment's sparse one.

- ``FeatureVecEnv``: ``ShootVectorEnv`` (all worlds in one ``BatchSim``) behind SB3's ``VecEnv``
  interface, observations scaled by ``peers.observation_scale``: the memoryless features, or
  with ``observation="memory"`` the features and the memory columns (``ShootVectorEnv``'s
  ``obs="memory"``: the memory follows every period, held repeats included). The ``"stack"``
  observation is SB3's ``VecFrameStack`` over this environment (``peer_training``). SB3 wants
  the reset observation of a world that just ended and the last one in
  ``info["terminal_observation"]``, so this class ends and restarts worlds itself (reset with
  ``reset_mask``) and the native environment never needs its next-step autoreset.
- ``pixel_vec_env``: SB3's ``DummyVecEnv`` over ``ShootPixels-v0`` single environments (one
  render per period each), each wrapped in ``LemStarts``, which injects the schedule's options
  into every reset; the worlds share one ``StepCounter``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from lfe_vision.actions import N_ACTIONS
from lfe_vision.baselines.peer_config import PeerConfig
from lfe_vision.baselines.peers import network_space, observation_scale, scale_observations
from sim_render.config import SceneConfig
from sim_render.gym_vector import ShootVectorEnv


def derived_seed(*parts: int) -> int:
    """A 31-bit seed from integer parts (independent streams from one run seed)."""
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1)[0] >> 1)


@dataclass
class StepCounter:
    """Training steps (control periods summed over worlds), episodes and goals of a run so far.

    Shared by the worlds of a run; the schedule reads ``steps``.
    """

    steps: int = 0
    episodes: int = 0
    goals: int = 0


class FeatureVecEnv(VecEnv):
    """``n`` worlds of ``ShootVectorEnv`` as an SB3 ``VecEnv`` (see the module docstring).

    Args:
        config: the run (``n_envs``, schedule, episode cut).
        scene: the scene.
        seed: the worlds' seeds are ``seed + i``; the start draws come from a stream of it.
        steps: training steps already run (a resumed run continues its schedule there).
        threads: physics threads of ``BatchSim``.
    """

    def __init__(
        self,
        config: PeerConfig,
        scene: SceneConfig | None = None,
        *,
        seed: int = 0,
        steps: int = 0,
        threads: int | None = None,
    ) -> None:
        self.config = config
        memory = config.observation == "memory"
        self.env = ShootVectorEnv(
            config.n_envs, scene, obs="memory" if memory else "features", threads=threads
        )
        self.scene = self.env.config
        self.counter = StepCounter(int(steps))
        self.seed_value = int(seed)
        self.rng = np.random.default_rng(derived_seed(seed, 3))
        self.episode_len = np.zeros(config.n_envs, dtype=np.int64)
        self.episode_return = np.zeros(config.n_envs)
        self.render_mode = None
        self.scale = observation_scale("memory" if memory else "features")
        space = network_space("memory" if memory else "features", self.scale)
        self._obs = np.zeros((config.n_envs, len(self.scale)), dtype=np.float32)
        self._actions = np.zeros(config.n_envs, dtype=np.int64)
        super().__init__(config.n_envs, space, spaces.Discrete(N_ACTIONS))

    @property
    def steps(self) -> int:
        """Training steps so far."""
        return self.counter.steps

    # -- SB3 VecEnv ----------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Start every world from the schedule's starts (seeded by ``seed()`` or the run seed)."""
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        first = seeds[0] if seeds is not None else self.seed_value
        self.env.reset(seed=int(first))
        self._restart(np.arange(self.num_envs))
        self._reset_seeds()
        self._reset_options()
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        """Remember the actions of the next ``step_wait``."""
        self._actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """One decision of every world: (obs, rewards, dones, infos) in SB3's convention.

        The actions are held for ``action_repeat`` periods; a world whose episode ends within
        them stops there (its reward and terminal observation are those of that period). The
        native environment resets such a world by itself in the next period; those periods
        belong to no training episode (they are not counted) and the world is restarted from
        the schedule at the end of the decision.
        """
        n, cfg = self.num_envs, self.config
        live = np.ones(n, dtype=bool)
        rewards = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        cut_any = np.zeros(n, dtype=bool)
        last = np.zeros((n, len(self.scale)), dtype=np.float32)
        outcome = np.full(n, "RUNNING", dtype=object)
        for _ in range(cfg.action_repeat):
            obs, r, term, trunc, info = self.env.step(self._actions)
            self.counter.steps += int(live.sum())
            self.episode_len[live] += 1
            rewards[live] += r[live]
            cut = live & ~(term | trunc) & (self.episode_len >= cfg.max_episode_steps)
            ended = live & (term | trunc | cut)
            terminated[ended] = term[ended]
            truncated[ended] = (trunc | cut)[ended]
            cut_any |= cut
            last[live] = obs[live]
            outcome[ended] = np.where(cut[ended], "TIMEOUT", info["outcome"][ended])
            live &= ~ended
            if not live.any():
                break
        self.episode_return += rewards
        dones = terminated | truncated
        scaled = scale_observations(last, self.scale)
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        ended = np.flatnonzero(dones)
        for i in ended:
            infos[i] = {
                "terminal_observation": scaled[i],
                "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                "outcome": str(outcome[i]),
                "episode": {"r": float(self.episode_return[i]), "l": int(self.episode_len[i])},
            }
        self._obs = scaled
        if len(ended):
            self.counter.episodes += len(ended)
            self.counter.goals += int((rewards[ended] > 0).sum())
            self._restart(ended)
        return self._obs.copy(), rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        """Release the physics threads."""
        self.env.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """An attribute of this environment, once per (indexed) world."""
        if attr_name == "render_mode":
            return [None] * len(self._indices(indices))
        return [getattr(self, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set an attribute of this environment (the worlds share it)."""
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list:
        """Call a method of this environment once per (indexed) world."""
        return [getattr(self, method_name)(*args, **kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        """No world is wrapped in a Gymnasium wrapper."""
        return [False] * len(self._indices(indices))

    # -- helpers -------------------------------------------------------------------------------
    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)

    def _restart(self, rows: np.ndarray) -> None:
        """New episodes in ``rows``, from the starts the schedule gives at this step."""
        difficulty, anywhere = self.config.starts(self.steps, len(rows), self.rng)
        for kind, mask_rows in (("visible", rows[~anywhere]), ("anywhere", rows[anywhere])):
            if not len(mask_rows):
                continue
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[mask_rows] = True
            opts: dict[str, Any] = {"reset_mask": mask, "kind": kind}
            if kind == "visible":
                opts["difficulty"] = difficulty
            obs, _ = self.env.reset(options=opts)
            self._obs[mask_rows] = scale_observations(obs[mask_rows], self.scale)
        self.episode_len[rows] = 0
        self.episode_return[rows] = 0.0


class LemStarts(gym.Wrapper):
    """A single environment whose resets follow the schedule (``PeerConfig.starts``).

    Episodes are cut after ``max_episode_steps`` periods (``truncated``), as in training on
    features. ``counter`` is shared by all worlds of a run and counts their steps.
    """

    def __init__(
        self, env: gym.Env, config: PeerConfig, counter: StepCounter, rng: np.random.Generator
    ) -> None:
        super().__init__(env)
        self.config = config
        self.counter = counter
        self.rng = rng
        self.episode_len = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """A reset from the schedule's start at the current step (explicit options win)."""
        difficulty, anywhere = self.config.starts(self.counter.steps, 1, self.rng)
        start: dict[str, Any] = (
            {"kind": "anywhere"} if anywhere[0] else {"kind": "visible", "difficulty": difficulty}
        )
        start.update(options or {})
        self.episode_len = 0
        return self.env.reset(seed=seed, options=start)

    def step(self, action: Any):
        """One decision: ``action`` held ``action_repeat`` periods, or until the episode ends.

        Truncated once the episode reaches ``max_episode_steps`` periods.
        """
        total = 0.0
        for _ in range(self.config.action_repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            self.counter.steps += 1
            self.episode_len += 1
            if not terminated and self.episode_len >= self.config.max_episode_steps:
                truncated = True
            if terminated or truncated:
                self.counter.episodes += 1
                self.counter.goals += int(total > 0)
                break
        return obs, total, terminated, truncated, info


def pixel_vec_env(
    config: PeerConfig,
    scene: SceneConfig | None = None,
    *,
    seed: int = 0,
    steps: int = 0,
) -> tuple[DummyVecEnv, StepCounter]:
    """``n_envs`` pixel worlds (``lfe_vision/ShootPixels-v0`` at ``pixel_shape``) in a DummyVecEnv.

    Returns the vector environment (seeded ``seed + i`` at its first reset) and the step
    counter its worlds share.
    """
    import sim_render  # noqa: F401  (registers the environment ids)

    counter = StepCounter(int(steps))
    rng = np.random.default_rng(derived_seed(seed, 3))

    def make() -> gym.Env:
        env = gym.make(
            "lfe_vision/ShootPixels-v0",
            config=scene,
            pixel_shape=tuple(config.pixel_shape),
            disable_env_checker=True,
        )
        return LemStarts(env, config, counter, rng)

    venv = DummyVecEnv([make for _ in range(config.n_envs)])
    venv.seed(seed)
    return venv, counter
