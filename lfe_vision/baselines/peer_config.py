"""Settings of a Stable-Baselines3 peer run (``lfe peers``): learner, budget, starts, protocol.

The peers are today's learners (PPO, DQN, RecurrentPPO) measured beside the builder on the
protocol of the Q-learning baseline (``lfe_vision.baselines.qlearning``), so the settings that
make the comparison fair default to that baseline's values and are checked the same way:

- the LEM start schedule (``lem_stages``, ``anywhere_share``): by training steps, easy
  ``visible`` placements first, a share of ``anywhere`` starts from the last stage on;
- training episodes cut (as truncations) after ``max_episode_steps`` periods;
- the learning curve: greedy success on fixed validation placements every ``eval_interval``
  steps, and the plateau rule of ``qlearning.search_time`` (``plateau_window``,
  ``plateau_tolerance``);
- the discount per control period (``gamma``).

One setting is the peers' own: ``action_repeat``, the control periods each decision of the
network is held (the "frame skip" of Atari DQN and PPO), 4 by default. Step budgets, the
schedule, the learning curve and search steps still count control periods, as Q-learning's
do; SB3 counts decisions (``n_envs`` per vector step) and its discount is
``gamma ** action_repeat`` per decision, so the horizon in periods is Q-learning's. Why: held
actions explore further through the motor lag, and on the full protocol DQN needed them while
PPO did about as well either way; the measured numbers are in docs/notes.md (measurement logs).

What the network sees (``observation``): ``"features"`` (the 9 columns of
``lfe_vision.features``, memoryless), ``"memory"`` (those and the 11 memory columns of
``lfe_vision.memory``, what left the view), ``"stack"`` (the last ``frame_stack`` feature
observations of the robot's decisions, SB3's ``VecFrameStack``) or ``"pixels"`` (PPO's
``CnnPolicy``). ``recurrent_ppo`` is sb3-contrib's ``RecurrentPPO`` (``MlpLstmPolicy``, an
LSTM of ``lstm_hidden_size`` units) on the memoryless features. The answers to partial
observability.

The network's own settings (``learner_kwargs``) are Stable-Baselines3's constructor arguments;
they are plain data here, so this module needs neither torch nor Stable-Baselines3.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from lfe_vision.baselines.qlearning import DEFAULT_LEM, QLearningConfig
from lfe_vision.errors import ConfigError, check_keys

LEARNERS = ("ppo", "dqn", "recurrent_ppo")
OBSERVATIONS = ("features", "memory", "stack", "pixels")
_Q = QLearningConfig()


#: Fields added after peer checkpoints were written, with their defaults (``resumable_dict``).
LATER_FIELDS = {"gae_lambda": 0.95}

#: Named network settings per learner, ``PeerConfig`` fields over its defaults: the candidates
#: of ``lfe tune-peers`` (docs/peers.md, "Tuning"). ``default``: today's settings (SB3's defaults
#: adapted to 16 worlds); ``zoo_*``: rl-baselines3-zoo's entries for small discrete tasks
#: (hyperparams/ppo.yml and dqn.yml, LunarLander-v2 and MountainCar-v0), adapted the same way:
#: the budget, discount, worlds and action repeat stay the protocol's; DQN's zoo runs step one
#: world, so its ``train_freq`` of 16 transitions is one step of the 16 worlds here, with the
#: zoo's gradient steps per transition (LunarLander's ``-1``: one per transition, 16); the zoo's
#: observation normalisation is left out (the observation is already scaled, ``obs_scale``).
SETTINGS: dict[str, dict[str, dict[str, Any]]] = {
    "ppo": {
        "default": {},
        "zoo_lunarlander": {
            "n_steps": 1024,
            "batch_size": 64,
            "gae_lambda": 0.98,
            "n_epochs": 4,
            "ent_coef": 0.01,
        },
        "zoo_mountaincar": {
            "n_steps": 16,
            "batch_size": 64,
            "gae_lambda": 0.98,
            "n_epochs": 4,
            "ent_coef": 0.0,
        },
    },
    "dqn": {
        "default": {},
        "zoo_lunarlander": {
            "learning_rate": 8.8e-4,
            "batch_size": 32,
            "buffer_size": 1_000_000,
            "learning_starts": 0,
            "target_update_interval": 10_000,
            "train_freq": 1,
            "gradient_steps": 16,
            "exploration_fraction": 0.2,
            "exploration_final_eps": 0.1,
            "net_arch": (256, 256),
        },
        "zoo_mountaincar": {
            "learning_rate": 4e-3,
            "batch_size": 128,
            "buffer_size": 10_000,
            "learning_starts": 1_000,
            "target_update_interval": 5_000,
            "train_freq": 1,
            "gradient_steps": 8,
            "exploration_fraction": 0.2,
            "exploration_final_eps": 0.07,
            "net_arch": (256, 256),
        },
    },
}

#: Worlds stepped together when ``n_envs`` is 0: many cheap feature worlds, few rendering ones.
DEFAULT_ENVS = {"features": 16, "memory": 16, "stack": 16, "pixels": 4}


@dataclass(frozen=True)
class PeerConfig:
    """One peer run (see the module docstring); ``__post_init__`` raises ConfigError."""

    learner: str = "ppo"
    observation: str = "features"
    total_steps: int = 1_500_000  # the Q-learning baseline's measured budget
    n_envs: int = 0  # worlds stepped together; 0 = DEFAULT_ENVS of the observation
    seed: int = 0
    eval_interval: int = 0  # training steps between validations; 0 = total_steps // 12
    eval_episodes: int = 100
    plateau_window: int = _Q.plateau_window
    plateau_tolerance: float = _Q.plateau_tolerance
    lem_stages: tuple[tuple[float, float, float], ...] = DEFAULT_LEM
    anywhere_share: float = _Q.anywhere_share
    max_episode_steps: int = _Q.max_episode_steps
    action_repeat: int = 4  # control periods each decision is held (see the module docstring)
    gamma: float = _Q.discount
    learning_rate: float = 0.0  # 0 = 3e-4 (PPO), 1e-4 (DQN), Stable-Baselines3's defaults
    net_arch: tuple[int, ...] = (64, 64)
    pixel_shape: tuple[int, int] = (84, 84)
    frame_stack: int = 4  # decisions' observations stacked with observation "stack"
    lstm_hidden_size: int = 64  # recurrent_ppo's LSTM units (sb3-contrib's default is 256)
    # PPO
    n_steps: int = 128  # decisions per world and rollout
    batch_size: int = 0  # 0 = 256 (PPO), 64 (DQN)
    n_epochs: int = 4
    ent_coef: float = 0.01
    gae_lambda: float = 0.95  # Stable-Baselines3's default
    # DQN (buffer, learning_starts and target_update_interval count decisions, SB3's timesteps)
    buffer_size: int = 100_000
    learning_starts: int = 5_000
    exploration_fraction: float = 0.2
    exploration_final_eps: float = 0.02
    target_update_interval: int = 2_000
    train_freq: int = 1  # vector steps (of n_envs transitions each) between updates
    gradient_steps: int = 1

    def __post_init__(self) -> None:
        def bad(name: str, what: str) -> ConfigError:
            return ConfigError(f"PeerConfig.{name} must be {what}, got {getattr(self, name)!r}")

        if self.learner not in LEARNERS:
            raise ConfigError(f"unknown learner {self.learner!r}; expected one of {LEARNERS}")
        if self.observation not in OBSERVATIONS:
            raise ConfigError(
                f"unknown observation {self.observation!r}; expected one of {OBSERVATIONS}"
            )
        if self.observation == "pixels" and self.learner != "ppo":
            raise ConfigError(
                f"pixel observations train PPO (CnnPolicy) only, got learner {self.learner!r}"
            )
        if self.learner == "recurrent_ppo" and self.observation not in ("features", "memory"):
            raise ConfigError(
                "recurrent_ppo keeps its own memory (an LSTM) on the features or memory "
                f"observation, got observation {self.observation!r}"
            )
        ints = {
            "total_steps": 1,
            "n_envs": 0,
            "seed": 0,
            "eval_interval": 0,
            "eval_episodes": 1,
            "plateau_window": 1,
            "max_episode_steps": 1,
            "action_repeat": 1,
            "frame_stack": 2,
            "lstm_hidden_size": 1,
            "n_steps": 2,
            "batch_size": 0,
            "n_epochs": 1,
            "buffer_size": 1,
            "learning_starts": 0,
            "target_update_interval": 1,
            "train_freq": 1,
            "gradient_steps": 1,
        }
        for name, lo in ints.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise bad(name, f"an int >= {lo}")
            object.__setattr__(self, name, int(v))
        unit = (
            "gamma",
            "gae_lambda",
            "exploration_fraction",
            "exploration_final_eps",
            "anywhere_share",
        )
        for name in unit:
            if not 0.0 <= float(getattr(self, name)) <= 1.0:
                raise bad(name, "in [0, 1]")
        if not 0.0 < self.gamma <= 1.0:
            raise bad("gamma", "in (0, 1]")
        if not float(self.learning_rate) >= 0.0:
            raise bad("learning_rate", ">= 0 (0 = the learner's default)")
        if not float(self.ent_coef) >= 0.0:
            raise bad("ent_coef", ">= 0")
        if not float(self.plateau_tolerance) >= 0.0:
            raise bad("plateau_tolerance", ">= 0")
        arch = tuple(self.net_arch)
        if not arch or not all(isinstance(w, (int, np.integer)) and w > 0 for w in arch):
            raise bad("net_arch", "a non-empty sequence of positive ints")
        object.__setattr__(self, "net_arch", tuple(int(w) for w in arch))
        shape = tuple(self.pixel_shape)
        if len(shape) != 2 or not all(isinstance(v, (int, np.integer)) and v >= 36 for v in shape):
            raise bad("pixel_shape", "(height, width), ints >= 36 (NatureCNN's smallest input)")
        object.__setattr__(self, "pixel_shape", (int(shape[0]), int(shape[1])))
        # The schedule is checked (and normalised) by the baseline's own rule.
        try:
            stages = self.schedule.lem_stages
        except ConfigError as exc:
            raise ConfigError(str(exc).replace("QLearningConfig.", "PeerConfig.")) from None
        object.__setattr__(self, "lem_stages", stages)
        if self.n_envs == 0:
            object.__setattr__(self, "n_envs", DEFAULT_ENVS[self.observation])
        if self.eval_interval == 0:
            object.__setattr__(self, "eval_interval", max(1, self.total_steps // 12))

    # -- the protocol shared with Q-learning -----------------------------------------------------
    @property
    def schedule(self) -> QLearningConfig:
        """The baseline's config holding this run's LEM schedule and plateau rule.

        Its ``stage_at`` and validation are reused, so both learners read the schedule alike.
        """
        return QLearningConfig(
            total_steps=self.total_steps,
            eval_interval=max(1, self.eval_interval or self.total_steps // 12),
            plateau_window=self.plateau_window,
            plateau_tolerance=self.plateau_tolerance,
            lem_stages=self.lem_stages,
            anywhere_share=self.anywhere_share,
        )

    def starts(
        self, steps: int, n: int, rng: np.random.Generator
    ) -> tuple[tuple[float, float], np.ndarray]:
        """Starts of ``n`` new episodes after ``steps`` training steps.

        Returns the ``visible`` difficulty range of the stage in force and a mask of the
        episodes that start from ``anywhere`` placements instead (a share ``anywhere_share``,
        from the last stage on), drawn as ``QLearner._restart`` draws them.
        """
        sched = self.schedule
        stage = sched.stage_at(steps)
        _, lo, hi = self.lem_stages[stage]
        last = stage == len(self.lem_stages) - 1
        anywhere = (rng.random(n) < self.anywhere_share) & last
        return (lo, hi), anywhere

    # -- Stable-Baselines3 -----------------------------------------------------------------------
    def decisions(self, periods: int) -> int:
        """SB3 timesteps (decisions summed over worlds) that cover ``periods`` control periods."""
        return -(-int(periods) // self.action_repeat)

    @property
    def decision_gamma(self) -> float:
        """The discount per decision: ``gamma ** action_repeat`` (``gamma`` is per period)."""
        return float(self.gamma) ** self.action_repeat

    def learner_kwargs(self) -> dict[str, Any]:
        """Constructor arguments of the SB3 model (besides policy, env, seed and device)."""
        policy_kwargs: dict[str, Any] = {"net_arch": list(self.net_arch)}
        if self.learner == "recurrent_ppo":
            policy_kwargs["lstm_hidden_size"] = self.lstm_hidden_size
        if self.learner in ("ppo", "recurrent_ppo"):
            return {
                "learning_rate": self.learning_rate or 3e-4,
                "n_steps": self.n_steps,
                "batch_size": self.batch_size or 256,
                "n_epochs": self.n_epochs,
                "gamma": self.decision_gamma,
                "ent_coef": self.ent_coef,
                "gae_lambda": self.gae_lambda,
                "policy_kwargs": {} if self.observation == "pixels" else policy_kwargs,
            }
        return {
            "learning_rate": self.learning_rate or 1e-4,
            "buffer_size": self.buffer_size,
            "learning_starts": self.learning_starts,
            "batch_size": self.batch_size or 64,
            "gamma": self.decision_gamma,
            "train_freq": self.train_freq,
            "gradient_steps": self.gradient_steps,
            "target_update_interval": self.target_update_interval,
            "exploration_fraction": self.exploration_fraction,
            "exploration_final_eps": self.exploration_final_eps,
            "policy_kwargs": policy_kwargs,
        }

    @property
    def policy_name(self) -> str:
        """The SB3 policy class: ``MlpPolicy``, ``CnnPolicy`` (pixels), ``MlpLstmPolicy`` (LSTM)."""
        if self.learner == "recurrent_ppo":
            return "MlpLstmPolicy"
        return "CnnPolicy" if self.observation == "pixels" else "MlpPolicy"

    @property
    def stacked(self) -> int:
        """Observations the network sees at once: ``frame_stack`` with ``"stack"``, else 1."""
        return self.frame_stack if self.observation == "stack" else 1

    # -- files -----------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict."""
        d = asdict(self)
        d["lem_stages"] = [list(s) for s in self.lem_stages]
        d["net_arch"] = list(self.net_arch)
        d["pixel_shape"] = list(self.pixel_shape)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PeerConfig:
        """Inverse of ``to_dict`` (ConfigError on unknown fields)."""
        if not isinstance(d, dict):
            raise ConfigError(f"PeerConfig must be a JSON object, got {type(d).__name__}")
        check_keys(d, (f.name for f in fields(cls)), what="PeerConfig")
        d = dict(d)
        for key in ("lem_stages", "net_arch", "pixel_shape"):
            if key in d:
                d[key] = tuple(tuple(x) if isinstance(x, list) else x for x in d[key])
        return cls(**d)

    def resumable_dict(self) -> dict[str, Any]:
        """The settings a resumed run must share: all but ``total_steps`` and ``eval_interval``.

        A resumed run may be given more steps (the LEM schedule, a fraction of ``total_steps``,
        then stretches from the resume point on, as in Q-learning) and, with them, another
        validation interval (by default ``total_steps // 12``). Fields of ``LATER_FIELDS`` are
        left out while at their default, so checkpoints written before they existed resume.
        """
        d = self.to_dict()
        d.pop("total_steps")
        d.pop("eval_interval")
        for name, default in LATER_FIELDS.items():
            if d[name] == default:
                d.pop(name)
        return d


def peer_config(
    learner: str,
    *,
    steps: int,
    observation: str = "features",
    seed: int = 0,
    envs: int = 0,
    action_repeat: int | None = None,
    eval_interval: int = 0,
    eval_episodes: int = 100,
    anywhere_share: float | None = None,
    frame_stack: int | None = None,
    settings: str = "default",
):
    """The run's ``PeerConfig`` from the command's values (ConfigError naming a bad one).

    ``learner`` may be spelt with a hyphen (``recurrent-ppo``); ``None`` keeps a field's default;
    ``settings`` names the learner's network settings (``SETTINGS``).
    """
    learner = learner.replace("-", "_")
    if learner not in LEARNERS:
        raise ConfigError(f"unknown learner {learner!r}; expected one of {LEARNERS}")
    named = settings_of(learner, settings)
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ConfigError(f"--steps must be a positive number of training steps, got {steps!r}")
    given = {
        "action_repeat": action_repeat,
        "anywhere_share": anywhere_share,
        "frame_stack": frame_stack,
    }
    extra = {k: v for k, v in given.items() if v is not None}
    return PeerConfig(
        learner=learner,
        observation=observation,
        total_steps=steps,
        n_envs=envs,
        seed=seed,
        eval_interval=eval_interval,
        eval_episodes=eval_episodes,
        **named,
        **extra,
    )


def settings_of(learner: str, name: str) -> dict[str, Any]:
    """The ``PeerConfig`` fields of the named settings ``name`` of ``learner`` (``SETTINGS``)."""
    learner = learner.replace("-", "_")
    known = SETTINGS.get(learner, {"default": {}})
    if name not in known:
        raise ConfigError(
            f"unknown settings {name!r} for {learner}; expected one of {', '.join(known)}"
        )
    return dict(known[name])
