"""Fast batched trials with ``mujoco.rollout`` over threads, with exact ground-truth features.

Two tools:

- ``BatchSim``: many independent worlds stepped one control period at a time, actions chosen
  in numpy between periods (closed loop: the yardstick controller, Q-learning).
- ``run_repeated_trials``: the state builder's experiment, "repeat action ``a`` from placement
  ``p`` until the goal, a failure, a stall or the step limit", run for many trials at once in
  chunks of several control periods (open loop within a chunk, since the command is fixed).

Both give exactly the trajectories of ``SoccerSim.step`` for the same placement, action and
seed: the scene disables solver warm start, so the physics state alone determines each step,
and the execution noise comes from the same per-trial ``CommandNoise`` stream.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from lfe_vision.actions import WHEEL_COMMANDS, validate_actions
from lfe_vision.errors import ActionError, ConfigError
from sim_render.camera import GroundTruthCamera
from sim_render.config import SceneConfig
from sim_render.gl import mujoco, rollout
from sim_render.placement import Placement
from sim_render.scene import load_scene
from sim_render.sim import (
    BALL_QPOS,
    BALL_QVEL,
    ROBOT_QPOS,
    CommandNoise,
    Outcome,
    get_state,
    init_state,
    initial_wheels,
    outcome_of,
    wheel_ctrl,
    wrap_angle,
)

#: Environment variable naming the rollout threads (``default_threads``).
THREADS_ENV = "LFE_THREADS"


def default_threads() -> int:
    """Threads for rollouts: ``LFE_THREADS`` when set, else every core this process may use.

    The execution backend sets ``LFE_THREADS`` in a Ray task to the CPUs the task reserved
    (``execution.run_jobs``'s ``cpus``), so tasks side by side do not oversubscribe a node.
    """
    threads = os.environ.get(THREADS_ENV, "")
    if threads.isdigit() and int(threads) > 0:
        return int(threads)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


class _StateLayout:
    """Where qpos and qvel sit in a mjSTATE_FULLPHYSICS vector."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.nstate = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        qpos0 = 1  # time comes first
        qvel0 = qpos0 + model.nq
        self.ball = slice(qpos0 + BALL_QPOS.start, qpos0 + BALL_QPOS.stop)
        self.robot = slice(qpos0 + ROBOT_QPOS.start, qpos0 + ROBOT_QPOS.stop)
        self.ball_vel = slice(qvel0 + BALL_QVEL.start, qvel0 + BALL_QVEL.stop)

    def robot_pose(self, states: np.ndarray) -> np.ndarray:
        pose = states[..., self.robot].copy()
        pose[..., 2] = wrap_angle(pose[..., 2])
        return pose


class _Engine:
    """A model, per-thread MjData and a rollout pool shared by the batch tools."""

    def __init__(self, config: SceneConfig, threads: int | None) -> None:
        self.config = config
        self.model = load_scene(config)
        self.threads = threads or default_threads()
        self.datas = [mujoco.MjData(self.model) for _ in range(self.threads)]
        self.layout = _StateLayout(self.model)
        self.camera = GroundTruthCamera(config, self.model)
        self._pool = rollout.Rollout(nthread=self.threads)

    def initial_states(self, placements: list[Placement]) -> np.ndarray:
        data = mujoco.MjData(self.model)
        out = np.empty((len(placements), self.layout.nstate))
        for i, p in enumerate(placements):
            init_state(self.config, self.model, data, p)
            out[i] = get_state(self.model, data)
        return out

    def roll(self, states: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
        """Roll states (n, nstate) under per-physics-step controls (n, nstep, nu)."""
        return self._pool.rollout(self.model, self.datas, states, ctrl)[0]

    def close(self) -> None:
        self._pool.close()


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class BatchStep:
    """Result of one control period for every world in a BatchSim."""

    robot: np.ndarray  # (N, 3)
    ball: np.ndarray  # (N, 3)
    ball_velocity: np.ndarray  # (N, 3)
    outcome: np.ndarray  # (N,) Outcome values; worlds already done keep their outcome
    steps: np.ndarray  # (N,) control periods executed by each world


class BatchSim:
    """N independent worlds stepped together, one control period per ``step``."""

    def __init__(self, config: SceneConfig | None = None, *, threads: int | None = None) -> None:
        self.config = config or SceneConfig()
        self._engine = _Engine(self.config, threads)
        self.model = self._engine.model
        self.camera = self._engine.camera
        self.states = np.empty((0, self._engine.layout.nstate))
        self.outcome = np.empty(0, dtype=np.int64)
        self.steps = np.empty(0, dtype=np.int64)
        self._noise: list[CommandNoise] = []

    def reset(
        self, placements: list[Placement], seeds: list[int] | np.ndarray | None = None
    ) -> None:
        """Start one world per placement; ``seeds`` seed each world's execution noise."""
        n = len(placements)
        seeds = list(range(n)) if seeds is None else [int(s) for s in seeds]
        self.states = self._engine.initial_states(placements)
        self.outcome = np.full(n, int(Outcome.RUNNING), dtype=np.int64)
        self.steps = np.zeros(n, dtype=np.int64)
        self._noise = []
        for p, s in zip(placements, seeds, strict=True):
            noise = CommandNoise(self.config, s)
            noise.reset(initial_wheels(self.config, p))
            self._noise.append(noise)

    def reset_worlds(
        self, rows: np.ndarray | list[int], placements: list[Placement], seeds: list[int]
    ) -> None:
        """Restart only the worlds ``rows`` at ``placements`` (the others keep running).

        World ``rows[i]`` ends up exactly as ``reset`` would leave a world started at
        ``placements[i]`` with seed ``seeds[i]``, so a batch can stay full while episodes end.
        """
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        if not (len(rows) == len(placements) == len(seeds)):
            raise ConfigError(
                f"rows, placements and seeds must have one entry each per world, got "
                f"{len(rows)}, {len(placements)} and {len(seeds)}"
            )
        if len(rows) == 0:
            return
        if rows.min() < 0 or rows.max() >= self.n:
            raise ConfigError(f"rows must lie in 0..{self.n - 1}, got {rows.tolist()}")
        self.states[rows] = self._engine.initial_states(placements)
        self.outcome[rows] = int(Outcome.RUNNING)
        self.steps[rows] = 0
        for r, p, s in zip(rows, placements, seeds, strict=True):
            noise = CommandNoise(self.config, int(s))
            noise.reset(initial_wheels(self.config, p))
            self._noise[r] = noise

    def get_state(self) -> dict:
        """Everything that determines the next steps (physics, counters, noise streams).

        JSON-friendly apart from numpy arrays; ``set_state`` restores it exactly (checkpoints).
        """
        return {
            "states": self.states.copy(),
            "outcome": self.outcome.copy(),
            "steps": self.steps.copy(),
            "noise_rng": [nz.rng.bit_generator.state for nz in self._noise],
            "noise_previous": np.array([nz.previous for nz in self._noise]).reshape(-1, 2),
        }

    def set_state(self, state: dict) -> None:
        """Restore a ``get_state`` snapshot taken from a BatchSim of the same scene."""
        states = np.asarray(state["states"], dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != self._engine.layout.nstate:
            raise ConfigError(
                f"snapshot states must have shape (n, {self._engine.layout.nstate}), "
                f"got {states.shape}"
            )
        self.states = states.copy()
        self.outcome = np.asarray(state["outcome"], dtype=np.int64).copy()
        self.steps = np.asarray(state["steps"], dtype=np.int64).copy()
        self._noise = []
        for rng_state, prev in zip(state["noise_rng"], state["noise_previous"], strict=True):
            noise = CommandNoise(self.config, 0)
            noise.rng.bit_generator.state = rng_state
            noise.previous = np.asarray(prev, dtype=np.float64).copy()
            self._noise.append(noise)

    @property
    def n(self) -> int:
        """Number of worlds."""
        return len(self.states)

    @property
    def active(self) -> np.ndarray:
        """Mask of worlds still running."""
        return self.outcome == int(Outcome.RUNNING)

    @property
    def robot(self) -> np.ndarray:
        """Robot poses (N, 3) = (x, y, yaw)."""
        return self._engine.layout.robot_pose(self.states)

    @property
    def ball(self) -> np.ndarray:
        """Ball centres (N, 3)."""
        return self.states[:, self._engine.layout.ball]

    @property
    def ball_velocity(self) -> np.ndarray:
        """Ball velocities (N, 3)."""
        return self.states[:, self._engine.layout.ball_vel]

    def ground_truth(self, rows: np.ndarray | None = None):
        """Exact features of the worlds ``rows`` (default all), current state, no delay."""
        if rows is None:
            return self.camera.compute(self.robot, self.ball)
        return self.camera.compute(self.robot[rows], self.ball[rows])

    def step(self, actions: np.ndarray) -> BatchStep:
        """Apply ``actions`` (N,) for one control period to the running worlds."""
        actions = validate_actions(actions)
        if actions.shape != (self.n,):
            raise ActionError(f"expected {self.n} actions, got shape {actions.shape}")
        idx = np.flatnonzero(self.active)
        if len(idx):
            cfg = self.config
            wheels = np.array([self._noise[i].wheels(int(actions[i])) for i in idx])
            ctrl = np.repeat(wheel_ctrl(cfg, wheels)[:, None, :], cfg.physics_substeps, axis=1)
            out = self._engine.roll(self.states[idx], ctrl)
            self.states[idx] = out[:, -1]
            self.steps[idx] += 1
            lay = self._engine.layout
            res = outcome_of(cfg, self.states[idx, lay.ball], self.states[idx, lay.robot])
            res[(res == int(Outcome.RUNNING)) & (self.steps[idx] >= cfg.max_steps)] = int(
                Outcome.TIMEOUT
            )
            self.outcome[idx] = res
        return BatchStep(
            self.robot,
            self.ball.copy(),
            self.ball_velocity.copy(),
            self.outcome.copy(),
            self.steps.copy(),
        )

    def close(self) -> None:
        """Release the thread pool."""
        self._engine.close()

    def __enter__(self) -> BatchSim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class TrialBatch:
    """Results of repeated-action trials, ragged over trials (CSR layout).

    Trial ``i`` observed ``vectors[offsets[i]:offsets[i+1]]``: the initial observation and one
    after each control period it ran (``length[i] + 1`` rows), as are ``robot`` and ``ball``.
    """

    actions: np.ndarray  # (N,)
    outcome: np.ndarray  # (N,) Outcome values
    length: np.ndarray  # (N,) control periods run
    offsets: np.ndarray  # (N + 1,)
    vectors: np.ndarray  # (total, 5) ground-truth features as observed (NaN = not visible)
    robot: np.ndarray  # (total, 3)
    ball: np.ndarray  # (total, 3)

    def __len__(self) -> int:
        return len(self.actions)

    def trial(self, i: int) -> dict[str, np.ndarray]:
        """The rows of trial ``i``."""
        sl = slice(self.offsets[i], self.offsets[i + 1])
        return {"vectors": self.vectors[sl], "robot": self.robot[sl], "ball": self.ball[sl]}

    @property
    def steps_total(self) -> int:
        """Control periods run by all trials together (the paper's search time)."""
        return int(self.length.sum())

    @property
    def success(self) -> np.ndarray:
        """Mask of trials that scored."""
        return self.outcome == int(Outcome.SCORED)


def _delayed(rows: np.ndarray, delay: int) -> np.ndarray:
    """Observation k of a trial is its state max(k - delay, 0)."""
    if delay == 0:
        return rows
    idx = np.maximum(np.arange(len(rows)) - delay, 0)
    return rows[idx]


def run_repeated_trials(
    placements: list[Placement],
    actions: np.ndarray | list[int],
    *,
    config: SceneConfig | None = None,
    seeds: list[int] | np.ndarray | None = None,
    max_steps: int | None = None,
    stall_steps: int = 0,
    stall_tol: float = 1e-3,
    chunk: int = 16,
    threads: int | None = None,
    engine: _Engine | None = None,
) -> TrialBatch:
    """Repeat ``actions[i]`` from ``placements[i]`` until scored, failed, stalled or the limit.

    ``stall_steps > 0`` ends a trial as STALLED when neither robot nor ball moved more than
    ``stall_tol`` (m, rad) over that many periods (a repeated action that changes nothing).
    Ground-truth features are observed with the config's ``sensor_delay``.
    """
    cfg = config or SceneConfig()
    actions = validate_actions(actions)
    n = len(placements)
    if actions.shape != (n,):
        raise ActionError(f"expected {n} actions, got shape {actions.shape}")
    limit = cfg.max_steps if max_steps is None else int(max_steps)
    seeds = list(range(n)) if seeds is None else [int(s) for s in seeds]
    own = engine is None
    eng = engine or _Engine(cfg, threads)
    try:
        lay = eng.layout
        states = eng.initial_states(placements)
        noises = []
        for p, s in zip(placements, seeds, strict=True):
            noise = CommandNoise(cfg, s)
            noise.reset(initial_wheels(cfg, p))
            noises.append(noise)
        # Per trial: a list of (rows, 6) chunks of (robot pose, ball centre) after each period.
        first = np.concatenate([lay.robot_pose(states), states[:, lay.ball]], axis=1)
        chunks: list[list[np.ndarray]] = [[first[i : i + 1]] for i in range(n)]
        # The last ``stall_steps`` rows of every trial, for the stall test.
        tail = np.repeat(first[:, None, :], max(stall_steps, 1), axis=1)
        outcome = np.full(n, int(Outcome.RUNNING), dtype=np.int64)
        length = np.zeros(n, dtype=np.int64)
        active = np.arange(n)
        sub = cfg.physics_substeps
        noisy = cfg.wheel_speed_noise > 0 or cfg.command_drop_prob > 0
        running, timeout, stalled = int(Outcome.RUNNING), int(Outcome.TIMEOUT), int(Outcome.STALLED)
        while len(active):
            k = int(min(chunk, limit - length[active].min()))
            if noisy:
                wheels = np.array(
                    [[noises[i].wheels(int(actions[i])) for _ in range(k)] for i in active]
                )
            else:  # no execution noise: the command is the action's, every period
                wheels = np.repeat(
                    WHEEL_COMMANDS[actions[active]][:, None, :] * cfg.wheel_speed, k, axis=1
                )
            ctrl = np.repeat(wheel_ctrl(cfg, wheels), sub, axis=1)  # (n_active, k*sub, 3)
            out = eng.roll(states[active], ctrl)
            ends = out[:, sub - 1 :: sub]  # state after each control period, (n_active, k, nstate)
            rows = np.concatenate([lay.robot_pose(ends), ends[..., lay.ball]], axis=2)
            res = outcome_of(cfg, rows[..., 3:].reshape(-1, 3), rows[..., :3].reshape(-1, 3))
            res = res.reshape(len(active), k)
            steps = length[active, None] + np.arange(1, k + 1)[None, :]
            res[(res == running) & (steps >= limit)] = timeout
            if stall_steps:
                hist = np.concatenate([tail[active], rows], axis=1)  # (n_active, S + k, 6)
                past = hist[:, :k]  # row t - S for each chunk row t
                diff = np.abs(rows - past)
                diff[..., 2] = np.abs(wrap_angle(rows[..., 2] - past[..., 2]))
                quiet = (diff.max(axis=2) < stall_tol) & (steps >= stall_steps)
                res[(res == running) & quiet] = stalled
                tail[active] = hist[:, -stall_steps:]
            done = res != running
            has_end = done.any(axis=1)
            end = np.where(has_end, done.argmax(axis=1), k - 1)  # last row index kept
            for j, i in enumerate(active):
                chunks[i].append(rows[j, : end[j] + 1])
            length[active] += end + 1
            outcome[active[has_end]] = res[has_end, end[has_end]]
            keep = ~has_end
            states[active[keep]] = ends[keep, -1]
            active = active[keep]
        offsets = np.zeros(n + 1, dtype=np.int64)
        offsets[1:] = np.cumsum(length + 1)
        per_trial = [np.concatenate(c) for c in chunks]
        seen = np.concatenate([_delayed(t, cfg.sensor_delay) for t in per_trial])
        vectors = eng.camera.compute(seen[:, :3], seen[:, 3:]).vectors
        true_rows = np.concatenate(per_trial)
        return TrialBatch(
            actions, outcome, length, offsets, vectors, true_rows[:, :3], true_rows[:, 3:]
        )
    finally:
        if own:
            eng.close()
