"""``ShootEnv``: the soccer task as a ``gymnasium.Env`` around ``SoccerSim``.

One step is one control period (33 ms): the action is one of the nine ``Action`` ids
(``Discrete(9)``). Observations, chosen at construction (``obs=``):

- ``"features"``: the exact ground-truth feature vector with visibility flags and last-seen
  sides, a float32 ``Box`` of 9 columns (``sim_render.gym_obs`` lists them and their fill values);
- ``"pixels"``: the uint8 RGB onboard frame (480x512x3, or ``pixel_shape`` = (height, width),
  resized with ``cv2.INTER_AREA``);
- ``"memory"`` (``lfe_vision/ShootMemory-v0``): the 9 feature columns followed by the 11 memory
  columns of ``lfe_vision.memory.Memory`` (what the robot last saw of each object, how many
  periods ago, its own commands since), a float32 ``Box`` of 20 columns. The memory is updated
  with each observed view and the action sent, in the order a policy on a robot runs
  (``lfe_tools.rollouts.policy_eval.run_policy_fast``), and forgotten at every reset.

The ``"perceived"`` observation (the same vector measured by ``lfe_vision.perception`` on the
rendered frame) is ``lfe_tools.training.gym_perceived.ShootPerceivedEnv``: the simulator's core
modules do not import the perception library. Observations honour the scene's ``sensor_delay``.

Reward: ``"sparse"`` (1 when the ball enters the goal, else 0) or ``"shaped"``
(``sim_render.gym_reward``). ``terminated`` on every outcome but the time-out (scored, ball out,
robot out); ``truncated`` when the scene's ``max_steps`` periods have run out.

``info``: ``outcome`` (``Outcome`` name), ``steps`` (periods run this episode), ``features``
(the (5,) float64 exact ground truth of the observed view, 0 where hidden), ``ball_visible``,
``goal_visible``, ``ball_side`` and ``goal_side`` (last-seen ``Side`` values). Hidden values are
filled rather than NaN so that equal steps give equal infos (``check_env`` compares them).

``reset`` takes the options of ``sim_render.gym_starts``. ``render()``
(``render_mode="rgb_array"``) returns a frame of the fixed overview camera behind the field,
which shows robot, ball and goal.

Example::

    import gymnasium as gym
    import sim_render  # registers the ids

    env = gym.make("lfe_vision/Shoot-v0")
    obs, info = env.reset(seed=0, options={"difficulty": (0.0, 0.3)})
    obs, reward, terminated, truncated, info = env.step(0)  # Action.FF
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lfe_vision.actions import N_ACTIONS, Action
from lfe_vision.errors import ConfigError, EpisodeError
from lfe_vision.features import Features
from sim_render import gym_obs, gym_reward
from sim_render.config import SceneConfig
from sim_render.gym_starts import EpisodeStarts, StartOptions
from sim_render.sim import Outcome, SoccerSim

OBS_KINDS = ("features", "pixels", "perceived", "memory")


@dataclass(frozen=True)
class EnvConfig:
    """The environment's choices besides the scene: observation, reward, default starts."""

    obs: str = "features"
    reward: str = "sparse"
    pixel_shape: tuple[int, int] | None = None  # (height, width) of "pixels"; None = full frame
    start: StartOptions = field(default_factory=StartOptions)

    def __post_init__(self) -> None:
        if self.obs not in OBS_KINDS:
            raise ConfigError(f"unknown obs {self.obs!r}; expected one of {OBS_KINDS}")
        gym_reward.check_reward_mode(self.reward)
        shape = gym_obs.check_pixel_shape(self.pixel_shape)
        if shape is not None and self.obs != "pixels":
            raise ConfigError(f"pixel_shape applies to obs='pixels' only, got obs={self.obs!r}")
        object.__setattr__(self, "pixel_shape", shape)


def action_id(action: object) -> Action:
    """An ``Action`` from an int, numpy integer (0-d array included), name or Action."""
    if isinstance(action, np.ndarray) and action.shape in ((), (1,)):
        action = action.reshape(()).item() if action.dtype.kind in "iu" else action
    return Action.parse(action)


def info_of(outcome: Outcome, steps: int, truth: Features) -> dict[str, Any]:
    """The ``info`` dict of a reset or step (NaN-free, so equal steps give equal infos)."""
    return {
        "outcome": outcome.name,
        "steps": int(steps),
        "features": np.nan_to_num(truth.vector(), nan=gym_obs.FILL_VALUE),
        "ball_visible": bool(truth.ball_visible),
        "goal_visible": bool(truth.goal_visible),
        "ball_side": int(truth.ball_side),
        "goal_side": int(truth.goal_side),
    }


class ShootEnv(gym.Env[np.ndarray, np.int64]):
    """Shoot the ball into the goal, one control period per step (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}
    #: Observation kinds this class produces (subclasses add theirs).
    OBS_MODES: tuple[str, ...] = ("features", "pixels", "memory")

    def __init__(
        self,
        config: SceneConfig | None = None,
        *,
        render_mode: str | None = None,
        obs: str = "features",
        reward: str = "sparse",
        pixel_shape: tuple[int, int] | None = None,
        kind: str = "visible",
        difficulty: float | tuple[float, float] = (0.0, 1.0),
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"unknown render_mode {render_mode!r}; expected None or one of "
                f"{self.metadata['render_modes']}"
            )
        self.env_config = EnvConfig(
            obs=obs,
            reward=reward,
            pixel_shape=pixel_shape,
            start=StartOptions(kind=kind, difficulty=difficulty),
        )
        if obs not in self.OBS_MODES:
            hint = (
                "; use lfe_tools.training.gym_perceived.ShootPerceivedEnv"
                " (lfe_vision/ShootPerceived-v0)"
                if obs == "perceived"
                else ""
            )
            raise ConfigError(
                f"{type(self).__name__} does not produce obs={obs!r}; "
                f"expected one of {self.OBS_MODES}{hint}"
            )
        self.render_mode = render_mode
        self.sim = SoccerSim(config)
        self.config = self.sim.config
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = self._observation_space()
        self._starts = EpisodeStarts(self.config)
        self._renderer = None
        self._frames: deque[np.ndarray] = deque(maxlen=self.config.sensor_delay + 1)
        self._potential = 0.0
        self._memory = gym_obs.Memory(1) if obs == "memory" else None
        self._started = False

    # -- Gymnasium API -----------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode (``options``: see ``sim_render.gym_starts``); returns (obs, info)."""
        start = self.env_config.start.merged(options)
        super().reset(seed=seed)
        placement, noise_seed = self._starts.draw(self.np_random, start)
        truth = self.sim.reset(placement, seed=noise_seed)
        self._started = True
        self._frames.clear()
        self._on_reset()
        self._potential = self._phi()
        if self._uses_frames():
            self._frames.append(self._onboard())
        return self._observe(truth), info_of(Outcome.RUNNING, 0, truth)

    def step(self, action: object) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One control period of ``action``; returns (obs, reward, terminated, truncated, info)."""
        act = action_id(action)
        if not self._started:
            raise EpisodeError("call reset() before step()")
        res = self.sim.step(act)
        if self._memory is not None:
            self._memory.acted(np.array([int(act)]))
        reward = float(gym_reward.sparse_reward(int(res.outcome)))
        if self.env_config.reward == "shaped":
            after = self._phi()
            reward += float(gym_reward.shaping(self._potential, after))
            self._potential = after
        if self._uses_frames():
            self._frames.append(self._onboard())
        obs = self._observe(res.features)
        info = info_of(res.outcome, res.step, res.features)
        return obs, reward, bool(res.terminated), bool(res.truncated), info

    def render(self) -> np.ndarray | None:
        """The overview camera's RGB frame (480x512x3 uint8) when ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array":
            return None
        return self._renderer_().overview(self.sim.data)

    def close(self) -> None:
        """Free the GL context (safe to call twice)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()

    # -- hooks for observation kinds ----------------------------------------------------------
    def _observation_space(self) -> spaces.Space:
        if self.env_config.obs == "memory":
            return gym_obs.memory_space()
        if self.env_config.obs == "pixels":
            shape = self.env_config.pixel_shape or (
                self.config.image_height,
                self.config.image_width,
            )
            return gym_obs.pixel_space(shape)
        return gym_obs.feature_space()

    def _uses_frames(self) -> bool:
        """Whether observations need the rendered onboard frame."""
        return self.env_config.obs not in ("features", "memory")

    def _on_reset(self) -> None:
        """Forget per-episode memory (subclasses with stateful observers extend it)."""
        if self._memory is not None:
            self._memory.reset()

    def _observe(self, truth: Features) -> np.ndarray:
        """The observation of the (delayed) view whose ground truth is ``truth``."""
        if self.env_config.obs == "features":
            return gym_obs.encode_features(truth)
        if self.env_config.obs == "memory":
            mem = self._memory
            mem.update(truth.vector()[None])
            vec = truth.vector()[None]
            return gym_obs.encode_with_memory(vec, mem.ball, mem.goal, mem.columns())[0]
        return gym_obs.resize_frame(self._frames[0], self.env_config.pixel_shape)

    # -- helpers ------------------------------------------------------------------------------
    def _renderer_(self):
        if self._renderer is None:
            from sim_render.render import Renderer

            self._renderer = Renderer(self.sim.model, self.config)
        return self._renderer

    def _onboard(self) -> np.ndarray:
        return self._renderer_().render(self.sim.data)

    def _phi(self) -> float:
        return float(gym_reward.potential(self.config, self.sim.robot, self.sim.ball)[0])
