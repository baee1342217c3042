"""``ShootVectorEnv``: N shooting worlds as one native ``gymnasium.vector.VectorEnv``.

The worlds step together in ``sim_render.batch.BatchSim`` (one ``mujoco.rollout`` call per
control period over all cores) and observe the exact feature vector of ``sim_render.gym_obs``
(``obs="features"``), or that vector with the memory columns (``obs="memory"``, the vector
entry point of ``lfe_vision/ShootMemory-v0``: one ``lfe_vision.memory.Memory`` over the worlds,
updated with each observed view and acted with each world's action, reset with its episode).
It is equal, step for step, to ``gymnasium.vector.SyncVectorEnv`` over N ``ShootEnv`` with the
same seeds: observations, rewards, ``terminated``, ``truncated`` and infos. That holds by
construction: world ``i`` has its own generator, seeded as Sync seeds sub-environment ``i``
(``reset(seed=s)`` gives world ``i`` the seed ``s + i``), and every reset draws placement and
noise seeds from it exactly as ``ShootEnv.reset`` does (``sim_render.gym_starts``); BatchSim
reproduces ``SoccerSim.step`` bit for bit given the same placement and noise seed.

Autoreset: ``AutoresetMode.NEXT_STEP`` (``metadata["autoreset_mode"]``), Gymnasium's default.
The step after a world terminated or truncated resets it instead of stepping it: its action is
ignored, it returns the first observation of the new episode with reward 0 and
``terminated = truncated = False``. Automatic resets use the constructor's start options.
``reset(options=...)`` takes the options of ``sim_render.gym_starts`` (for every world) and
Gymnasium's ``"reset_mask"`` (a bool array, reset only those worlds).

Example::

    import gymnasium as gym
    import sim_render  # registers the ids

    envs = gym.make_vec("lfe_vision/Shoot-v0", num_envs=16)  # this class
    obs, info = envs.reset(seed=0)
    obs, rewards, terminated, truncated, info = envs.step(envs.action_space.sample())
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from lfe_vision.actions import N_ACTIONS, validate_actions
from lfe_vision.errors import ConfigError, EpisodeError
from sim_render import gym_obs, gym_reward
from sim_render.batch import BatchSim
from sim_render.config import SceneConfig
from sim_render.gym_env import EnvConfig
from sim_render.gym_starts import EpisodeStarts, StartOptions
from sim_render.sim import Outcome

_OUTCOME_NAMES = np.array([o.name for o in sorted(Outcome)], dtype=object)
Rows = np.ndarray | slice  # world indices, or slice(None) for all


class ShootVectorEnv(VectorEnv):
    """``num_envs`` worlds of the shooting task on exact features (see the module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 16,
        config: SceneConfig | None = None,
        *,
        obs: str = "features",
        reward: str = "sparse",
        kind: str = "visible",
        difficulty: float | tuple[float, float] = (0.0, 1.0),
        threads: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        if (
            isinstance(num_envs, bool)
            or not isinstance(num_envs, (int, np.integer))
            or num_envs < 1
        ):
            raise ConfigError(f"num_envs must be a positive int, got {num_envs!r}")
        if obs not in ("features", "memory"):
            raise ConfigError(
                f"ShootVectorEnv observes obs='features' or 'memory' only, got obs={obs!r}; use "
                "gymnasium.vector.SyncVectorEnv over ShootEnv for the other observations"
            )
        if render_mode is not None:
            raise ConfigError(f"ShootVectorEnv does not render, got render_mode={render_mode!r}")
        self.env_config = EnvConfig(
            obs=obs, reward=reward, start=StartOptions(kind=kind, difficulty=difficulty)
        )
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.sim = BatchSim(config, threads=threads)
        self.config = self.sim.config
        memory = obs == "memory"
        self.single_observation_space = (
            gym_obs.memory_space() if memory else gym_obs.feature_space()
        )
        self.single_action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        n, depth = self.num_envs, self.config.sensor_delay + 1
        self._starts = EpisodeStarts(self.config)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._history = np.zeros((n, depth, 6))  # (robot x, y, yaw, ball x, y, z), oldest first
        # The last-seen sides, and with obs="memory" the memory columns (Memory is a SideMemory).
        self._sides = gym_obs.Memory(n) if memory else gym_obs.SideMemory(n)
        self._memory = memory
        self._potential = np.zeros(n)
        self._autoreset = np.zeros(n, dtype=bool)
        self._obs = np.zeros(
            (n, gym_obs.N_OBS_MEMORY if memory else gym_obs.N_OBS), dtype=np.float32
        )
        self._vectors = np.zeros((n, 5))
        self._started = False

    # -- Gymnasium API -----------------------------------------------------------------------
    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every world (or those of ``options["reset_mask"]``); returns (obs, infos)."""
        seeds = self._seeds(seed)
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        start = self.env_config.start.merged(options)
        if mask is None:
            rows = np.arange(self.num_envs)
        else:
            mask = np.asarray(mask)
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_ or not mask.any():
                raise ConfigError(
                    f"reset_mask must be a bool array of shape ({self.num_envs},) with a True "
                    f"entry, got {mask.dtype} {mask.shape}"
                )
            if not self._started:
                raise EpisodeError("call reset() without reset_mask first")
            rows = np.flatnonzero(mask)
        for i in rows:
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        self._start(rows, start, full=mask is None)
        self._started = True
        self._autoreset[rows] = False
        self._observe(rows)
        return self._obs.copy(), self._infos(rows)

    def step(
        self, actions: object
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One control period for every world: (obs, rewards, terminated, truncated, infos)."""
        actions = validate_actions(actions)
        if actions.shape != (self.num_envs,):
            raise ConfigError(f"expected {self.num_envs} actions, got shape {actions.shape}")
        if not self._started:
            raise EpisodeError("call reset() before step()")
        again = np.flatnonzero(self._autoreset)
        # Worlds stepped this period (all of them unless some await their reset); a slice when
        # all, as fancy indexing costs more than the arithmetic here.
        moving = np.flatnonzero(~self._autoreset) if len(again) else slice(None)
        self.sim.step(actions)  # worlds awaiting their reset are done, so BatchSim skips them
        if self._memory:
            self._sides.acted(actions, moving)  # the commands sent (those awaiting reset: none)
        now = self._state()
        hist = self._history
        if hist.shape[1] > 1:
            hist[moving, :-1] = hist[moving, 1:]
        hist[moving, -1] = now[moving]
        outcome = self.sim.outcome
        rewards = gym_reward.sparse_reward(outcome)
        if self.env_config.reward == "shaped":
            after = gym_reward.potential(self.config, now[:, :3], now[:, 3:])
            rewards[moving] += gym_reward.shaping(self._potential[moving], after[moving])
            self._potential[moving] = after[moving]
        terminated = (outcome != int(Outcome.RUNNING)) & (outcome != int(Outcome.TIMEOUT))
        truncated = outcome == int(Outcome.TIMEOUT)
        if len(again):
            self._start(again, self.env_config.start, full=False)
            rewards[again] = 0.0
            terminated[again] = False
            truncated[again] = False
        everyone = slice(None)
        self._observe(everyone)
        self._autoreset = terminated | truncated
        return self._obs.copy(), rewards, terminated, truncated, self._infos(everyone)

    def render(self) -> None:
        """Nothing to render (``render_mode`` is None)."""
        return None

    def close_extras(self, **kwargs: Any) -> None:
        """Release BatchSim's thread pool."""
        self.sim.close()

    def __enter__(self) -> ShootVectorEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- helpers ------------------------------------------------------------------------------
    def _seeds(self, seed: int | list[int | None] | None) -> list[int | None]:
        """Per-world seeds, as ``SyncVectorEnv.reset`` derives them."""
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ConfigError(f"expected {self.num_envs} seeds, got {len(seeds)}: {seeds!r}")
        return seeds

    def _state(self) -> np.ndarray:
        """(robot pose, ball centre) of every world now, (N, 6)."""
        return np.concatenate([self.sim.robot, self.sim.ball], axis=1)

    def _start(self, rows: np.ndarray, start: StartOptions, *, full: bool) -> None:
        """New episodes in ``rows``: draw placements and noise seeds from each world's generator."""
        drawn = [self._starts.draw(self._rngs[i], start) for i in rows]
        places = [p for p, _ in drawn]
        seeds = [s for _, s in drawn]
        if full:
            self.sim.reset(places, seeds)
        else:
            self.sim.reset_worlds(rows, places, seeds)
        now = self._state()[rows]
        self._history[rows] = now[:, None, :]
        self._sides.reset(rows)
        self._potential[rows] = gym_reward.potential(self.config, now[:, :3], now[:, 3:])

    def _observe(self, rows: Rows) -> None:
        """Ground truth of the (delayed) views of ``rows`` into the stored observations."""
        seen = self._history[rows, 0]
        vectors = self.sim.camera.compute(seen[:, :3], seen[:, 3:]).vectors
        self._vectors[rows] = vectors
        sides = self._sides
        sides.update(vectors, rows)
        if self._memory:
            self._obs[rows] = gym_obs.encode_with_memory(
                vectors, sides.ball[rows], sides.goal[rows], sides.columns(rows)
            )
        else:
            self._obs[rows] = gym_obs.encode(vectors, sides.ball[rows], sides.goal[rows])

    def _infos(self, rows: Rows) -> dict[str, Any]:
        """Infos of ``rows`` batched as ``SyncVectorEnv`` batches ``ShootEnv`` infos."""
        n = self.num_envs
        mask = np.zeros(n, dtype=bool)
        mask[rows] = True
        outcome = np.full(n, None, dtype=object)
        outcome[rows] = _OUTCOME_NAMES[self.sim.outcome[rows]]
        vectors = self._vectors
        values = {
            "outcome": outcome,
            "steps": np.where(mask, self.sim.steps, 0).astype(int),
            "features": np.where(
                mask[:, None], np.nan_to_num(vectors, nan=gym_obs.FILL_VALUE), 0.0
            ),
            "ball_visible": mask & np.isfinite(vectors[:, 0]),
            "goal_visible": mask & np.isfinite(vectors[:, 2]),
            "ball_side": np.where(mask, self._sides.ball, 0).astype(int),
            "goal_side": np.where(mask, self._sides.goal, 0).astype(int),
        }
        infos: dict[str, Any] = {}
        for key, value in values.items():
            infos[key] = value
            infos[f"_{key}"] = mask.copy()
        return infos
