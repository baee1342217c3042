"""Tabular Q-learning on the hand-made 319-state space: the previous work (paper Section 2).

A fair baseline (a naive version, discounting per action and without hysteresis,
learned nothing in 30M steps in a feasibility study):

- **Reward** 1 when the ball enters the goal, else 0.
- **Actions as in the previous work**: one action is the same command repeated until the
  discrete state changes (semi-Markov). Training also ends an action after
  ``max_action_steps`` periods in one state (a re-decision in the same state, so that a command
  that changes nothing, e.g. standing still, does not burn an episode; the greedy controller
  would pick the same command again, so it never needs this).
- **SMDP discount per control period**: an action taken in ``s`` that lasted ``k`` periods
  and led to ``s'`` updates

      Q(s, a) <- Q(s, a) + alpha [gamma^(k-1) r + gamma^k max_a' Q(s', a') - Q(s, a)]

  with ``r`` = 1 if the ball entered the goal in the k-th period (then the episode ends and
  there is no bootstrap term), 0 else; a failure (ball or robot out) ends with target 0; a
  time-out is a truncation (bootstrap from the state seen at the time-out).
- **Hysteresis** (``StateTracker``): a new discrete state is accepted only after it has been
  observed for ``persist`` consecutive periods; until then the robot stays in its current
  state (one-frame flickers at a bin edge neither end the action nor enter the table).
- **Exploration**: epsilon-greedy at each decision; greedy ties go to the lowest action id
  (FF), the same rule the controller uses, so an untried state is first driven straight on
  (random tie-breaking made early training a random walk that scored once in 96 easy
  episodes, too rare for the sparse reward to spread); epsilon falls
  linearly from ``epsilon`` to ``epsilon_end`` over the first ``epsilon_decay`` fraction of
  ``total_steps``, then stays.
- **LEM schedule**: ``lem_stages`` = (fraction of ``total_steps`` at which a stage starts,
  lowest, highest difficulty) of the ``visible`` placements new episodes start from (easy near
  the goal first); from the last stage on, a share ``anywhere_share`` of the episodes starts
  from ``anywhere`` placements (ball or goal often out of view: the lost states).
- **Batched**: ``batch_size`` worlds step together; an episode that ends is replaced at once by
  a fresh placement. Search steps are control periods summed over all worlds. Training
  episodes are cut (as time-outs, i.e. truncations) after ``max_episode_steps`` periods, fewer
  than the scene's 600-period limit: a start that has not scored by then mostly wanders.
- **Search time**: greedy evaluations every ``eval_interval`` steps give a learning curve; the
  plateau is the mean of the last ``plateau_window`` evaluations, and the search time is the
  steps at the first evaluation within ``plateau_tolerance`` of it. The validation episodes
  up to that evaluation decide when learning may stop, so their control periods count as
  search too (the same rule as the builder's coverage checks): search steps = training steps
  to the plateau point + the periods of the validation episodes run up to it. The curve's
  points are ``(training steps, success, validation periods so far)``.

The learner is written against the small ``QEnvironment`` protocol (batched worlds, exact or
perceived features), which ``lfe_tools.training.qlearning_env.BatchQEnv`` implements, so this module
never imports ``sim_render`` (docs/architecture.md, the rooms).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from lfe_vision.actions import N_ACTIONS
from lfe_vision.baselines import handmade
from lfe_vision.checkpoint import Checkpoint
from lfe_vision.errors import ConfigError, StateMapError, check_keys
from lfe_vision.progress import Progress

#: Stages of the default LEM schedule: (start fraction of total steps, difficulty lo, hi).
DEFAULT_LEM = ((0.0, 0.0, 0.25), (0.1, 0.0, 0.5), (0.25, 0.0, 0.75), (0.4, 0.0, 1.0))
CHECKPOINT_FORMAT = "lfe-q-checkpoint"
CHECKPOINT_VERSION = 1


@dataclass(frozen=True)
class QLearningConfig:
    """Settings of one Q-learning run (see the module docstring for what each one does)."""

    learning_rate: float = 0.1
    discount: float = 0.995  # per control period (33 ms)
    epsilon: float = 0.2
    epsilon_end: float = 0.02
    epsilon_decay: float = 0.5
    persist: int = 2
    max_action_steps: int = 90
    max_episode_steps: int = 400
    batch_size: int = 128
    total_steps: int = 2_000_000
    eval_interval: int = 200_000
    plateau_window: int = 3
    plateau_tolerance: float = 0.01
    lem_stages: tuple[tuple[float, float, float], ...] = DEFAULT_LEM
    anywhere_share: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        def check(name: str, ok: bool, what: str) -> None:
            if not ok:
                raise ConfigError(
                    f"QLearningConfig.{name} must be {what}, got {getattr(self, name)!r}"
                )

        check("learning_rate", 0 < self.learning_rate <= 1, "in (0, 1]")
        check("discount", 0 < self.discount <= 1, "in (0, 1]")
        check("epsilon", 0 <= self.epsilon <= 1, "in [0, 1]")
        check("epsilon_end", 0 <= self.epsilon_end <= self.epsilon, "in [0, epsilon]")
        check("epsilon_decay", 0 < self.epsilon_decay <= 1, "in (0, 1]")
        check("anywhere_share", 0 <= self.anywhere_share <= 1, "in [0, 1]")
        check("plateau_tolerance", self.plateau_tolerance >= 0, ">= 0")
        for name in (
            "persist",
            "max_action_steps",
            "max_episode_steps",
            "batch_size",
            "total_steps",
            "eval_interval",
            "plateau_window",
            "seed",
        ):
            v = getattr(self, name)
            lo = 0 if name == "seed" else 1
            check(
                name, isinstance(v, int) and not isinstance(v, bool) and v >= lo, f"an int >= {lo}"
            )
        stages = tuple(tuple(float(x) for x in s) for s in self.lem_stages)
        ok = len(stages) > 0 and all(len(s) == 3 for s in stages)
        ok = ok and stages[0][0] == 0.0
        ok = ok and all(0 <= lo <= hi <= 1 for _, lo, hi in stages)
        ok = ok and all(a[0] < b[0] for a, b in zip(stages, stages[1:], strict=False))
        check(
            "lem_stages",
            ok,
            "(start fraction, lo, hi) triples, the first starting at 0, fractions increasing, "
            "0 <= lo <= hi <= 1",
        )
        object.__setattr__(self, "lem_stages", stages)

    def to_dict(self) -> dict:
        """JSON-friendly dict."""
        d = asdict(self)
        d["lem_stages"] = [list(s) for s in self.lem_stages]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> QLearningConfig:
        """Inverse of ``to_dict`` (ConfigError on unknown fields)."""
        check_keys(d, (f.name for f in fields(cls)), what="QLearningConfig")
        return cls(**d)

    def epsilon_at(self, steps: int) -> float:
        """Exploration rate after ``steps`` search steps (linear decay, then constant)."""
        frac = min(1.0, steps / (self.epsilon_decay * self.total_steps))
        return self.epsilon + (self.epsilon_end - self.epsilon) * frac

    def stage_at(self, steps: int) -> int:
        """Index of the LEM stage in force after ``steps`` search steps."""
        frac = steps / self.total_steps
        return max(i for i, s in enumerate(self.lem_stages) if s[0] <= frac)


# -- the pieces: update rule and hysteresis ---------------------------------------------------
def smdp_update(
    q: np.ndarray,
    state: int,
    action: int,
    duration: int,
    reward: float,
    next_state: int | None,
    *,
    learning_rate: float,
    discount: float,
) -> float:
    """One SMDP Q-learning update in place; returns the target.

    ``target = gamma^(k-1) r + gamma^k max_a' Q(s', a')`` (no bootstrap term when
    ``next_state`` is None: the episode ended), ``Q(s, a) += alpha (target - Q(s, a))``.
    """
    k = int(duration)
    target = discount ** (k - 1) * reward
    if next_state is not None:
        target += discount**k * float(q[next_state].max())
    q[state, action] += learning_rate * (target - q[state, action])
    return target


class StateTracker:
    """Hysteresis on the discrete state, for many worlds at once.

    A world's accepted state changes to a newly observed one only after that one has been seen
    ``persist`` periods in a row (``persist = 1``: every change is accepted at once). The first
    observation after ``reset`` is accepted at once.
    """

    def __init__(self, n: int, persist: int) -> None:
        if persist < 1:
            raise ConfigError(f"persist must be >= 1, got {persist}")
        self.persist = persist
        self.current = np.full(n, -1, dtype=np.int64)
        self.candidate = np.full(n, -1, dtype=np.int64)
        self.count = np.zeros(n, dtype=np.int64)

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Forget the state of ``rows`` (default: all worlds)."""
        rows = slice(None) if rows is None else rows
        self.current[rows] = -1
        self.candidate[rows] = -1
        self.count[rows] = 0

    def update(self, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Feed this period's observed states; return (accepted states, changed mask)."""
        raw = np.asarray(raw, dtype=np.int64)
        fresh = self.current < 0
        same = raw == self.current
        again = ~same & (raw == self.candidate)
        self.count = np.where(same, 0, np.where(again, self.count + 1, 1))
        self.candidate = np.where(same, -1, raw)
        switch = fresh | (~same & (self.count >= self.persist))
        self.current = np.where(switch, raw, self.current)
        self.candidate[switch] = -1
        self.count[switch] = 0
        return self.current.copy(), switch

    def get_state(self) -> dict[str, np.ndarray]:
        """Arrays for a checkpoint."""
        return {"current": self.current, "candidate": self.candidate, "count": self.count}

    def set_state(self, d: dict[str, np.ndarray]) -> None:
        """Inverse of ``get_state``."""
        self.current, self.candidate, self.count = (
            np.asarray(d[k], dtype=np.int64).copy() for k in ("current", "candidate", "count")
        )


# -- the environment protocol -----------------------------------------------------------------
class QEnvironment(Protocol):
    """Batched worlds for Q-learning.

    Implemented by ``lfe_tools.training.qlearning_env.BatchQEnv``.
    """

    n: int

    def reset_worlds(
        self, rows: np.ndarray, difficulty: tuple[float, float], anywhere: np.ndarray
    ) -> None:
        """Start new episodes in ``rows`` (seeded from the environment's own stream).

        ``anywhere`` placements where the mask is set, else ``visible`` ones in the difficulty
        range.
        """

    def observe(self, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Feature vectors (n, 5) and last-seen ball and goal sides (n,) of ``rows``."""

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One control period for all worlds; masks (done, scored, truncated) per world."""

    def get_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """(arrays, JSON-friendly meta) that ``set_state`` restores exactly."""

    def set_state(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        """Restore a ``get_state`` snapshot."""


#: evaluate(q table, persist) -> greedy success rate on fixed placements, or ``(success rate,
#: control periods its episodes took)``, whose periods count as search.
Evaluator = Callable[[np.ndarray, int], "float | tuple[float, int]"]


# -- results ----------------------------------------------------------------------------------
def search_time(curve: list[tuple], *, window: int, tolerance: float) -> tuple[float, int]:
    """(plateau, search steps to plateau) of a learning curve.

    ``curve``: ``[(training steps, success rate[, validation periods so far]), ...]``.
    Plateau = mean success of the last ``window`` evaluations; the search time is the training
    steps of the first evaluation whose success is within ``tolerance`` of the plateau (or
    above it) plus the validation periods run up to and including it.
    """
    if not curve:
        return float("nan"), 0
    tail = [c[1] for c in curve[-window:]]
    plateau = float(np.mean(tail))
    for c in curve:
        if c[1] >= plateau - tolerance:
            return plateau, int(c[0]) + (int(c[2]) if len(c) > 2 else 0)
    last = curve[-1]  # pragma: no cover - the last window always qualifies
    return plateau, int(last[0]) + (int(last[2]) if len(last) > 2 else 0)


@dataclass(eq=False)  # holds arrays: compare by identity, not elementwise
class TrainingResult:
    """What ``QLearner.fit`` learned (``QLearner.result_``)."""

    q: np.ndarray  # (319, 9)
    visits: np.ndarray  # (319, 9) updates per state and action
    steps: int
    episodes: int
    scored: int
    curve: list[tuple[int, float, int]]
    plateau: float
    search_steps: int
    wall_seconds: float
    config: QLearningConfig
    extra: dict = field(default_factory=dict)

    @property
    def states_visited(self) -> int:
        """States in which at least one action was updated."""
        return int((self.visits.sum(axis=1) > 0).sum())

    def report(self) -> dict:
        """JSON-friendly summary (no table)."""
        return {
            "steps": self.steps,
            "episodes": self.episodes,
            "training_goals": self.scored,
            "states_visited": self.states_visited,
            "curve": [[int(c[0]), float(c[1]), int(c[2])] for c in self.curve],
            "plateau": self.plateau,
            "search_steps": self.search_steps,
            "wall_seconds": self.wall_seconds,
            "steps_per_second": self.steps / self.wall_seconds if self.wall_seconds else None,
            **self.extra,
        }


# -- the learner ------------------------------------------------------------------------------
class QLearner:
    """SMDP Q-learning over a batch of worlds (see the module docstring).

    Args:
        config: the run's settings.
        thresholds: the hand-made discretisation's bin edges.
        progress: called with one line of text per evaluation.
    """

    def __init__(
        self,
        config: QLearningConfig | None = None,
        *,
        thresholds: handmade.Thresholds | None = None,
        progress: Progress | None = None,
    ) -> None:
        self.config = config or QLearningConfig()
        self.thresholds = thresholds or handmade.Thresholds()
        self.progress = progress

    # The run's whole mutable state lives in these attributes, so a checkpoint is exact.
    def _init_state(self, n: int) -> None:
        cfg = self.config
        self.q = np.zeros((handmade.N_STATES, N_ACTIONS))
        self.visits = np.zeros((handmade.N_STATES, N_ACTIONS), dtype=np.int64)
        self.rng = np.random.default_rng(cfg.seed)
        self.tracker = StateTracker(n, cfg.persist)
        self.prev_state = np.full(n, -1, dtype=np.int64)
        self.prev_action = np.full(n, 4, dtype=np.int64)  # SS until the first decision
        self.duration = np.zeros(n, dtype=np.int64)
        self.episode_len = np.zeros(n, dtype=np.int64)
        self.steps = 0
        self.episodes = 0
        self.scored = 0
        self.next_eval = min(cfg.eval_interval, cfg.total_steps)
        self.curve: list[tuple[int, float, int]] = []
        self.eval_periods = 0
        self.wall = 0.0

    def _update(self, i: int, reward: float, next_state: int | None) -> None:
        s, a = int(self.prev_state[i]), int(self.prev_action[i])
        smdp_update(
            self.q,
            s,
            a,
            int(self.duration[i]),
            reward,
            next_state,
            learning_rate=self.config.learning_rate,
            discount=self.config.discount,
        )
        self.visits[s, a] += 1

    def _choose(self, states: np.ndarray) -> np.ndarray:
        """Epsilon-greedy actions for ``states`` (greedy ties to the lowest id, as in control)."""
        eps = self.config.epsilon_at(self.steps)
        greedy = np.argmax(self.q[states], axis=1)
        explore = self.rng.random(len(states)) < eps
        rand = self.rng.integers(0, N_ACTIONS, len(states))
        return np.where(explore, rand, greedy).astype(np.int64)

    def _restart(self, env: QEnvironment, rows: np.ndarray) -> None:
        cfg = self.config
        stage = cfg.stage_at(self.steps)
        _, lo, hi = cfg.lem_stages[stage]
        last = stage == len(cfg.lem_stages) - 1
        anywhere = (self.rng.random(len(rows)) < cfg.anywhere_share) & last
        env.reset_worlds(rows, (lo, hi), anywhere)
        self.tracker.reset(rows)
        self.prev_state[rows] = -1
        self.prev_action[rows] = 4
        self.duration[rows] = 0
        self.episode_len[rows] = 0

    def _period(self, env: QEnvironment) -> None:
        """One control period for every world: decide where the state changed, step, learn."""
        cfg = self.config
        vec, bside, gside = env.observe()
        raw = handmade.classify(vec, bside, gside, self.thresholds)
        cur, changed = self.tracker.update(raw)
        decide = changed | (self.duration >= cfg.max_action_steps)
        rows = np.flatnonzero(decide)
        for i in rows:
            if self.prev_state[i] >= 0:
                self._update(int(i), 0.0, int(cur[i]))
        if len(rows):
            self.prev_action[rows] = self._choose(cur[rows])
            self.prev_state[rows] = cur[rows]
            self.duration[rows] = 0
        done, scored, truncated = env.step(self.prev_action)
        self.duration += 1
        self.episode_len += 1
        cut = ~done & (self.episode_len >= cfg.max_episode_steps)
        done, truncated = done | cut, truncated | cut
        self.steps += env.n
        ended = np.flatnonzero(done)
        if len(ended):
            trunc = ended[truncated[ended]]
            final = {}
            if len(trunc):  # a time-out: bootstrap from the state seen at the end
                v, b, g = env.observe(trunc)
                final = dict(
                    zip(trunc.tolist(), handmade.classify(v, b, g, self.thresholds), strict=True)
                )
            for i in ended:
                i = int(i)
                if self.prev_state[i] < 0:
                    continue
                if scored[i]:
                    self._update(i, 1.0, None)
                elif i in final:
                    self._update(i, 0.0, int(final[i]))
                else:
                    self._update(i, 0.0, None)
            self.episodes += len(ended)
            self.scored += int(scored[ended].sum())
            self._restart(env, ended)

    def fit(
        self,
        env: QEnvironment,
        evaluate: Evaluator,
        *,
        checkpoint: str | Path | None = None,
        resume: bool = False,
    ) -> QLearner:
        """Train until ``total_steps``; evaluate and checkpoint every ``eval_interval`` steps.

        Returns the learner; what it learned is ``result_`` (a ``TrainingResult``).

        With ``resume`` and an existing ``checkpoint`` file the run continues where that file
        left it (the same settings are required; ``total_steps`` may grow), giving the same
        result as an uninterrupted run. An interrupted run resumes from its last evaluation.
        """
        cfg = self.config
        if env.n != cfg.batch_size:
            raise ConfigError(
                f"environment has {env.n} worlds, config.batch_size is {cfg.batch_size}"
            )
        if not (resume and checkpoint is not None and self._load_checkpoint(Path(checkpoint), env)):
            self._init_state(env.n)
            self._restart(env, np.arange(env.n))
        t0 = time.perf_counter() - self.wall
        while self.steps < cfg.total_steps:
            self._period(env)
            if self.steps >= self.next_eval:
                result = evaluate(self.q.copy(), cfg.persist)
                success, periods = result if isinstance(result, tuple) else (result, 0)
                success = float(success)
                self.eval_periods += int(periods)
                self.curve.append((self.steps, success, self.eval_periods))
                self.next_eval = min(self.next_eval + cfg.eval_interval, cfg.total_steps)
                self.wall = time.perf_counter() - t0
                if self.progress:
                    self.progress(
                        f"  {self.steps:>12,} steps  success {success:6.1%}  "
                        f"eps {cfg.epsilon_at(self.steps):.3f}  stage {cfg.stage_at(self.steps)}  "
                        f"episodes {self.episodes:,} (goals {self.scored:,})  "
                        f"states {int((self.visits.sum(1) > 0).sum())}  "
                        f"{self.steps / max(self.wall, 1e-9):,.0f} steps/s"
                    )
                if checkpoint is not None:
                    self._save_checkpoint(Path(checkpoint), env)
        self.wall = time.perf_counter() - t0
        plateau, search = search_time(
            self.curve, window=cfg.plateau_window, tolerance=cfg.plateau_tolerance
        )
        self.result_ = TrainingResult(
            q=self.q.copy(),
            visits=self.visits.copy(),
            steps=self.steps,
            episodes=self.episodes,
            scored=self.scored,
            curve=list(self.curve),
            plateau=plateau,
            search_steps=search,
            wall_seconds=self.wall,
            config=cfg,
        )
        return self

    # -- checkpoints ----------------------------------------------------------------------------
    def _checkpoint(self, path: Path) -> Checkpoint:
        """The one-file checkpoint ``path`` (``OUT.ckpt.npz``); ``total_steps`` may change."""
        return Checkpoint(
            path,
            format=CHECKPOINT_FORMAT,
            version=CHECKPOINT_VERSION,
            settings={
                "config": cfg_without_total(self.config),
                "thresholds": self.thresholds.to_dict(),
            },
            what="Q-learning checkpoint",
            error=StateMapError,
            unreadable_hint="remove it or train without --resume",
            mismatch_hint="resume with the same ones (only total_steps may change)",
        )

    def _save_checkpoint(self, path: Path, env: QEnvironment) -> None:
        env_arrays, env_meta = env.get_state()
        arrays = {
            "q": self.q,
            "visits": self.visits,
            "prev_state": self.prev_state,
            "prev_action": self.prev_action,
            "duration": self.duration,
            "episode_len": self.episode_len,
            **{f"tracker.{k}": v for k, v in self.tracker.get_state().items()},
            **{f"env.{k}": v for k, v in env_arrays.items()},
        }
        state = {
            "steps": self.steps,
            "episodes": self.episodes,
            "scored": self.scored,
            "next_eval": self.next_eval,
            "curve": [[int(c[0]), float(c[1]), int(c[2])] for c in self.curve],
            "eval_periods": self.eval_periods,
            "wall": self.wall,
            "rng": self.rng.bit_generator.state,
            "env": env_meta,
        }
        self._checkpoint(path).save(arrays, state)

    def _load_checkpoint(self, path: Path, env: QEnvironment) -> bool:
        """Restore the run saved at ``path``; False when there is no checkpoint."""
        loaded = self._checkpoint(path).load()
        if loaded is None:
            return False
        arrays, meta = loaded
        self._init_state(env.n)
        self.q, self.visits = arrays["q"].copy(), arrays["visits"].copy()
        self.prev_state = arrays["prev_state"].copy()
        self.prev_action = arrays["prev_action"].copy()
        self.duration = arrays["duration"].copy()
        self.episode_len = arrays["episode_len"].copy()
        self.tracker.set_state({k[8:]: v for k, v in arrays.items() if k.startswith("tracker.")})
        env.set_state({k[4:]: v for k, v in arrays.items() if k.startswith("env.")}, meta["env"])
        self.steps, self.episodes, self.scored = meta["steps"], meta["episodes"], meta["scored"]
        self.next_eval = min(meta["next_eval"], self.config.total_steps)
        self.curve = [
            (int(c[0]), float(c[1]), int(c[2]) if len(c) > 2 else 0) for c in meta["curve"]
        ]
        self.eval_periods = int(meta.get("eval_periods", 0))
        self.wall = float(meta["wall"])
        self.rng.bit_generator.state = meta["rng"]
        return True


def cfg_without_total(config: QLearningConfig) -> dict:
    """The settings a resumed run must share (all but ``total_steps``).

    A resumed run may be given a larger ``total_steps``; its epsilon and LEM schedules, which
    are fractions of ``total_steps``, then stretch from the resume point on. With the same
    ``total_steps`` a resumed run equals the uninterrupted one exactly.
    """
    d = config.to_dict()
    d.pop("total_steps")
    return d


# -- grid search ------------------------------------------------------------------------------
#: The default grid: learning rate x discount (per period) x initial exploration.
DEFAULT_GRID: dict[str, tuple[float, ...]] = {
    "learning_rate": (0.05, 0.2),
    "discount": (0.99, 0.995),
    "epsilon": (0.1, 0.3),
}


def grid_configs(
    base: QLearningConfig, grid: dict[str, tuple] | None = None
) -> list[QLearningConfig]:
    """Every combination of the grid's values on top of ``base`` (in a fixed order)."""
    grid = DEFAULT_GRID if grid is None else grid
    out = [base]
    for name, values in grid.items():
        out = [replace(c, **{name: v}) for c in out for v in values]
    return out


def best_of(results: list[TrainingResult]) -> int:
    """Index of the best run: highest plateau, then fewest search steps."""
    if not results:
        raise ConfigError("no runs to choose from")
    return min(
        range(len(results)),
        key=lambda i: (-round(results[i].plateau, 9), results[i].search_steps),
    )
