"""Trial runners for the state builder (``lfe_vision.states.runner.TrialRunner``).

``FastTrialRunner`` steps many worlds together with ``BatchSim`` and observes exact
ground-truth features (optionally with Gaussian perception noise of a given sigma per feature,
e.g. the errors ``lfe tune`` measured). It implements the trial protocol:

- repeated-action phase: every world repeats its action; it ends on entering the target map
  (or scoring, without a target), a failure (ball or robot out), a stall (nothing moved for
  ``stall_steps`` periods), a full circle (the robot turned by more than 2 pi in total: a
  repeated turn that only comes back to where it was), ball or goal out of view for
  ``lost_steps`` periods in a row (only in both-in-view levels, ``partial=False``: there a
  trial that loses sight of an object is not reaching the target), or ``max_steps``;
- verification: worlds that entered the target follow ``MapPolicy(target)`` until they score,
  fail or run out of the episode's remaining periods; with ``cut_cycles`` (the default) a
  verification locked in a loop that repeats exactly (``lfe_tools.rollouts.cycles``), which
  would fail at the step limit, fails at once (``proto.VERIFY_CYCLED``). The closed-loop
  coverage checks end such episodes the same way. A verification that has had the ball out of
  view for ``verify_lost_steps`` periods in a row fails at once too (``proto.VERIFY_LOST``):
  none of the 4,924 verifications that scored in the default builds of builder seeds 0-2 had
  it out of view for more than 82 (``VERIFY_LOST_STEPS``, docs/notes.md).

Entry into the target is judged on the observed vector and the last-seen sides (the keys of
partial-view states). Starts are ``Placement`` objects from the ``visible``, ``turned`` or
``anywhere`` sampler; each trial's motors start in the steady state of a random action (seeded),
so a state is only credited with its action where that works whatever the robot did before
(the ~100 ms motor lag).
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace

import numpy as np

from lfe_tools.rollouts.cycles import CycleWatch, world_signature
from lfe_tools.rollouts.feature_noise import FeatureNoise
from lfe_vision.actions import N_ACTIONS, Action, validate_actions
from lfe_vision.control import MapPolicy, PolicyConfig
from lfe_vision.features import N_FEATURES
from lfe_vision.memory import N_MEMORY, Memory
from lfe_vision.states import runner as proto
from lfe_vision.states.statemap import UNKNOWN, StateMap
from sim_render.batch import BatchSim
from sim_render.config import SceneConfig
from sim_render.placement import TURN_MAX, Placement, PlacementSampler
from sim_render.sim import Outcome, wrap_angle

#: Start kinds the runner reaches by driving (``FastTrialRunner.driven_starts``).
DRIVEN_KINDS = ("spun", "detour", "return")
#: Spin of ``spun`` starts at difficulty 0 and 1, in periods (about 5 degrees each).
SPIN_PERIODS, SPIN_PERIODS_MAX = 8, 36
#: Longest drive to a ``detour`` start (periods), and how close counts as there.
DETOUR_MAX_PERIODS, HEADING_TOLERANCE, ARRIVAL_TOLERANCE = 200, np.radians(6.0), 0.03
#: Smallest angle of a ``detour`` round the ball (radians, before the [0.7, 1] draw); it
#: grows to ``TURN_MAX`` with difficulty, so that the goal has left the view.
DETOUR_MIN = np.radians(70.0)


def _spin_plan(d: float, rng: np.random.Generator) -> np.ndarray:
    """The actions, one per period, of a ``spun`` drive at difficulty ``d``."""
    spin = int(Action.FB) if rng.random() < 0.5 else int(Action.BF)
    k = round((SPIN_PERIODS + d * (SPIN_PERIODS_MAX - SPIN_PERIODS)) * rng.uniform(0.5, 1.0))
    return np.full(max(1, k), spin)


FACE_TARGET, DRIVE, FACE_BALL = 0, 1, 2


class _Driver:
    """Steers robots through a plan of steps: face the target point, drive to it, face the ball.

    The placement maker's own steering (it knows the true poses, as ``PlacementSampler``
    does), for starts reached by driving: ``DETOUR_PLAN`` round the ball to an orbit point,
    ``RETURN_PLAN`` from there back behind the ball. ``phase`` counts the steps done per robot;
    a robot is done at ``len(plan)``.
    """

    def __init__(self, target: np.ndarray, plan: tuple[int, ...]) -> None:
        self.target, self.plan = target, np.array(plan)
        self.phase = np.zeros(len(target), dtype=np.int64)

    @property
    def done(self) -> np.ndarray:
        """Robots that finished the plan."""
        return self.phase >= len(self.plan)

    def actions(self, robot: np.ndarray, ball: np.ndarray) -> np.ndarray:
        """This period's commands (m,) for robot poses (m, 3) and balls (m, 2); advances phases."""
        to_target = self.target - robot[:, :2]
        dist = np.hypot(to_target[:, 0], to_target[:, 1])
        step = self.plan[np.minimum(self.phase, len(self.plan) - 1)]
        arrived = ~self.done & (step == DRIVE) & (dist < ARRIVAL_TOLERANCE)
        self.phase[arrived] += 1
        step = self.plan[np.minimum(self.phase, len(self.plan) - 1)]
        aim = np.where((step == FACE_BALL)[:, None], ball - robot[:, :2], to_target)
        err = wrap_angle(np.arctan2(aim[:, 1], aim[:, 0]) - robot[:, 2])
        facing = np.abs(err) < HEADING_TOLERANCE
        self.phase[~self.done & (step != DRIVE) & facing] += 1
        step = self.plan[np.minimum(self.phase, len(self.plan) - 1)]
        spin = np.where(err > 0, int(Action.BF), int(Action.FB))  # BF turns left (yaw grows)
        out = np.where(step == DRIVE, int(Action.FF), spin)
        # Driving: steer back when the heading drifts off the target by more than the tolerance.
        drift = (step == DRIVE) & ~facing & (dist > ARRIVAL_TOLERANCE)
        out[drift] = np.where(err[drift] > 0, int(Action.SF), int(Action.FS))
        return out.astype(np.int64)


#: Round the ball to an orbit point, facing the ball there; and back behind the ball from it.
DETOUR_PLAN = (FACE_TARGET, DRIVE, FACE_BALL)
RETURN_PLAN = (FACE_BALL, FACE_TARGET, DRIVE, FACE_BALL)


#: Periods in a row with the ball out of view after which a verification fails (1.8 times the
#: longest such run of any verification that scored in the default builds of seeds 0-2).
VERIFY_LOST_STEPS = 150


class FastTrialRunner:
    """Batched trials on exact features; see the module docstring."""

    def __init__(
        self,
        config: SceneConfig | None = None,
        *,
        threads: int | None = None,
        noise: FeatureNoise | None = None,
        policy: PolicyConfig | None = None,
        stall_steps: int = 15,
        lost_steps: int = 10,
        random_motor_start: bool = True,
        cut_cycles: bool = True,
        verify_lost_steps: int = VERIFY_LOST_STEPS,
    ) -> None:
        self.config = config or SceneConfig()
        self.sim = BatchSim(self.config, threads=threads)
        self.noise = noise or FeatureNoise()
        self.policy_config = policy or PolicyConfig()
        self.stall_steps = stall_steps
        self.lost_steps = lost_steps
        self.random_motor_start = random_motor_start
        self.cut_cycles = cut_cycles
        self.verify_lost_steps = verify_lost_steps
        #: Control periods driven to reach ``spun`` and ``detour`` starts so far (search time).
        self.driven_steps = 0

    def close(self) -> None:
        """Release the thread pool."""
        self.sim.close()

    # -- protocol ---------------------------------------------------------------------------
    def starts(
        self,
        n: int,
        *,
        seed: int,
        difficulty: tuple[float, float] = (0.0, 1.0),
        kind: str = "visible",
    ) -> list[Placement]:
        """``n`` seeded placements of ``kind`` in the difficulty range.

        ``spun`` and ``detour`` starts are reached by driving (``driven_starts``); ``unseen``
        starts are ``turned`` placements where the robot remembers nothing (a new episode
        facing away from ball and goal); the others are placements of ``PlacementSampler``.
        """
        if kind in DRIVEN_KINDS:
            return self.driven_starts(n, seed=seed, difficulty=difficulty, kind=kind)
        if kind == "unseen":  # placed turned away, remembering nothing: the episode starts here
            turned = PlacementSampler(self.config, "turned", difficulty=difficulty)
            return [replace(p, seen_sides=None) for p in turned.sample(n, seed=seed)]
        return PlacementSampler(self.config, kind, difficulty=difficulty).sample(n, seed=seed)

    def driven_starts(
        self, n: int, *, seed: int, difficulty: tuple[float, float], kind: str
    ) -> list[Placement]:
        """Starts the robot reaches by driving from a ``visible`` placement, remembering.

        ``spun``: it spins on the spot (``FB`` or ``BF``, either way at random) for
        ``SPIN_PERIODS`` periods at difficulty 0 up to ``SPIN_PERIODS_MAX`` at 1, times a draw
        in [0.5, 1] (about 20-40 degrees up to 90-180). ``detour``: it drives round the ball
        to the pose of an ``orbit`` placement of the same draw (its position rotated about the
        ball by ``DETOUR_MIN`` at difficulty 0 up to ``TURN_MAX`` at 1, times a draw in
        [0.7, 1], either way), facing the ball (``_Driver``, ``DETOUR_PLAN``). ``return``: the
        reverse; the robot placed at such an orbit pose looking at the goal turns to the ball,
        then drives back to the pose behind the ball and turns to face it (``RETURN_PLAN``);
        the start is taken on that way back at a share of it drawn from the difficulty range,
        counted from the end (difficulty 0: the last period, facing the ball from behind; 1:
        where it first faced the ball), so that LEM levels learn the way back from its end.
        The start is where the robot is then, with the motors running the last command, the
        memory of what it saw on the way (``Placement.seen_memory``, ``seen_sides``) and the
        periods driven (``preroll_steps``). Drives that end the episode (ball or robot out) or
        do not arrive are dropped; every period driven to a start, dropped drives included,
        adds to ``driven_steps`` (for ``return`` starts, the periods up to the start taken).
        """
        rng = np.random.default_rng(seed)
        out: list[Placement] = []
        sampler = PlacementSampler(self.config, "visible", difficulty=difficulty)
        for _ in range(8):
            m = n - len(out)
            base = sampler.sample(m, seed=int(rng.integers(0, 2**31)))
            d = rng.uniform(*difficulty, m)
            if kind == "return":
                out.extend(self._drive_back(base, d, rng))
            else:
                out.extend(self._drive(base, kind, d, rng))
            if len(out) >= n:
                break
        return out[:n]

    def _drive(
        self, base: list[Placement], kind: str, d: np.ndarray, rng: np.random.Generator
    ) -> list[Placement]:
        """Drive every placement to its start; the starts reached."""
        sim, m = self.sim, len(base)
        sim.reset(base, seeds=rng.integers(0, 2**31, m))
        if kind == "spun":
            plans = [_spin_plan(float(di), rng) for di in d]
            length = np.array([len(p) for p in plans])
            padded = np.array([np.r_[p, np.full(length.max() - len(p), p[-1])] for p in plans])
            driver, limit = None, int(length.max())
        else:
            turn = (DETOUR_MIN + d * (TURN_MAX - DETOUR_MIN)) * rng.uniform(0.7, 1.0, m)
            turn *= np.where(rng.random(m) < 0.5, -1.0, 1.0)
            ball = sim.ball[:, :2].copy()
            rel = sim.robot[:, :2] - ball
            cos, sin = np.cos(turn), np.sin(turn)
            target = (
                ball + np.c_[cos * rel[:, 0] - sin * rel[:, 1], sin * rel[:, 0] + cos * rel[:, 1]]
            )
            driver, limit = _Driver(target, DETOUR_PLAN), DETOUR_MAX_PERIODS
        memory = Memory(m)
        memory.update(self.observe(rng, np.arange(m)))
        going = np.ones(m, dtype=bool)
        reached: list[Placement | None] = [None] * m
        for t in range(limit):
            act = padded[:, t] if driver is None else driver.actions(sim.robot, sim.ball[:, :2])
            going &= sim.active
            if driver is not None:
                going &= ~driver.done
            if not going.any():
                break
            # Only the robots still driving move (and count): the others have stopped.
            sim.outcome[~going & sim.active] = int(Outcome.TIMEOUT)
            self.driven_steps += int(going.sum())
            sim.step(np.where(going, act, int(Action.SS)))
            rows = np.flatnonzero(going)
            memory.acted(act[rows], rows)
            memory.update(self.observe(rng, rows)[rows], rows)
            if driver is None:
                arrived = length == t + 1
            else:
                driver.actions(sim.robot, sim.ball[:, :2])  # the phase after this move
                arrived = driver.done
            for i in np.flatnonzero(going & arrived & sim.active):
                x, y, yaw = (float(v) for v in sim.robot[i])
                bx, by = (float(v) for v in sim.ball[i, :2])
                reached[i] = Placement(
                    x,
                    y,
                    yaw,
                    bx,
                    by,
                    motor_action=int(act[i]),
                    seen_sides=(int(memory.ball[i]), int(memory.goal[i])),
                    seen_memory=tuple(float(v) for v in memory.columns(np.array([i]))[0]),
                    preroll_steps=t + 1,
                )
                going[i] = False
        return [p for p in reached if p is not None]

    def _drive_back(
        self, behind: list[Placement], d: np.ndarray, rng: np.random.Generator
    ) -> list[Placement]:
        """``return`` starts: placed round the ball, driving back behind it (``driven_starts``)."""
        c = self.config
        m = len(behind)
        turn = DETOUR_MIN + rng.uniform(0, 1, m) * (TURN_MAX - DETOUR_MIN)
        turn *= rng.uniform(0.7, 1, m)
        turn *= np.where(rng.random(m) < 0.5, -1.0, 1.0)
        ball = np.array([p.ball for p in behind])
        home = np.array([p.robot[:2] for p in behind])
        rel = home - ball
        cos, sin = np.cos(turn), np.sin(turn)
        away = ball + np.c_[cos * rel[:, 0] - sin * rel[:, 1], sin * rel[:, 0] + cos * rel[:, 1]]
        inside = (np.abs(away[:, 0]) < 0.5 * c.field_length - 0.2) & (
            np.abs(away[:, 1]) < 0.5 * c.field_width - 0.2
        )
        rows = np.flatnonzero(inside)
        if not len(rows):
            return []
        # Placed round the ball looking at the goal: it sees the goal, then turns to the ball.
        yaw = np.arctan2(-away[rows, 1], c.goal_line_x - away[rows, 0])
        starts = [
            Placement(float(away[i, 0]), float(away[i, 1]), float(y), *map(float, ball[i]))
            for i, y in zip(rows, yaw, strict=True)
        ]
        sim = self.sim
        k = len(starts)
        sim.reset(starts, seeds=rng.integers(0, 2**31, k))
        driver = _Driver(home[rows], RETURN_PLAN)
        memory = Memory(k)
        memory.update(self.observe(rng, np.arange(k)))
        # Record the drive from the moment the robot faces the ball; the start is taken at a
        # share ``d`` of the rest from its end (d = 0: at the end, the easiest).
        snaps: list[list[tuple]] = [[] for _ in range(k)]
        going = np.ones(k, dtype=bool)
        periods = np.zeros(k, dtype=np.int64)  # driven by each robot
        for t in range(DETOUR_MAX_PERIODS):
            act = driver.actions(sim.robot, sim.ball[:, :2])
            going &= sim.active & ~driver.done
            if not going.any():
                break
            sim.outcome[~going & sim.active] = int(Outcome.TIMEOUT)
            sim.step(np.where(going, act, int(Action.SS)))
            periods += going
            idx = np.flatnonzero(going)
            memory.acted(act[idx], idx)
            memory.update(self.observe(rng, idx)[idx], idx)
            cols = memory.columns()
            for i in idx:
                if driver.phase[i] >= 1 and sim.active[i]:
                    sides = (int(memory.ball[i]), int(memory.goal[i]))
                    pose, ball_xy = sim.robot[i].copy(), sim.ball[i, :2].copy()
                    snaps[i].append((t + 1, pose, ball_xy, int(act[i]), cols[i].copy(), sides))
        driver.actions(sim.robot, sim.ball[:, :2])
        out = []
        for i in range(k):
            if not driver.done[i] or not snaps[i]:
                self.driven_steps += int(periods[i])  # it drove, but never got back
                continue
            j = len(snaps[i]) - 1 - int(round(d[rows[i]] * (len(snaps[i]) - 1)))
            t, robot, ball_xy, act, cols, sides = snaps[i][j]
            self.driven_steps += t
            out.append(
                Placement(
                    *map(float, robot),
                    *map(float, ball_xy),
                    motor_action=act,
                    seen_sides=sides,
                    seen_memory=tuple(float(v) for v in cols),
                    preroll_steps=t,
                )
            )
        return out

    def start_vectors(self, starts: list[Placement]) -> np.ndarray:
        """Ground-truth vectors seen at each placement (their sides: ``start_sides``)."""
        if not starts:
            return np.empty((0, N_FEATURES))
        robot = np.array([p.robot for p in starts])
        ball = np.array([[p.ball_x, p.ball_y, self.config.ball_radius] for p in starts])
        return self.sim.camera.compute(robot, ball).vectors

    def start_sides(self, starts: list[Placement]) -> tuple[np.ndarray, np.ndarray]:
        """Last-seen sides of ball and goal at each start (``Placement.seen_sides``)."""
        mem = Memory(len(starts), starts)
        return mem.ball, mem.goal

    def start_memory(self, starts: list[Placement]) -> np.ndarray:
        """Memory columns (n, 11) at each start, before its first view is remembered.

        ``Placement.seen_memory`` where the start was reached by driving, else nothing seen.
        """
        mem = Memory(len(starts), starts)
        mem.update(self.start_vectors(starts))
        return mem.columns()

    def closed_loop(
        self, starts: list[Placement], target: StateMap, *, seed: int = 0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Episodes of ``MapPolicy(target)`` from every start, observed as in ``run``.

        The evaluation loop ``policy_eval.run_policy_fast`` with this runner's ``observe``.
        Returns ``(scored, steps)``: which episodes scored within the scene's ``max_steps``
        and how many periods each took.
        """
        log, _ = self.closed_loop_log(starts, target, seed=seed)
        return log.scored, log.steps

    def closed_loop_log(
        self,
        starts: list[Placement],
        target: StateMap,
        *,
        seed: int = 0,
        previous: proto.EpisodeLog | None = None,
    ) -> tuple[proto.EpisodeLog, np.ndarray]:
        """``closed_loop`` with a record, running only the episodes ``target`` would change.

        ``previous``: the log of another map's episodes from the same ``starts`` and ``seed``
        (the last check's). An episode along which ``target``'s controller would choose every
        logged action (``policy_eval.same_course``) is that episode again, so it is not run;
        the others are, from rest, in full. Returns the log of ``target``'s episodes and which
        of them were run (the robot acted: search). Without noise-free exact observations
        (feature noise, perception of frames) every episode is run.
        """
        from lfe_tools.rollouts.policy_eval import (  # it imports this module
            episode_seeds,
            run_policy_fast,
            same_course,
        )

        n = len(starts)
        replayable = type(self).observe is FastTrialRunner.observe and self.noise.is_zero
        if previous is not None and replayable and len(previous) == n:
            rerun = ~same_course(MapPolicy(target, self.policy_config), previous, starts)
        else:
            previous, rerun = None, np.ones(n, dtype=bool)
        rows = np.flatnonzero(rerun)
        if not len(rows):  # nothing changes course (or nothing to run)
            return previous if previous is not None else proto.EpisodeLog.empty(n), rerun
        res = run_policy_fast(
            MapPolicy(target, self.policy_config),
            [starts[i] for i in rows],
            config=self.config,
            seed=seed,
            sim=self.sim,
            observe=lambda rng: self.observe(rng, np.flatnonzero(self.sim.active)),
            world_seeds=episode_seeds(seed, n)[rows],
            record=True,
            cut_cycles=self._cuts_cycles(target),
        )
        log = res["log"] if previous is None else proto.EpisodeLog.merge(previous, rows, res["log"])
        return log, rerun

    def _cuts_cycles(self, target: StateMap) -> str | None:
        """``run_policy_fast``'s ``cut_cycles`` for ``target``'s episodes (None: no cut).

        Only where the world is deterministic: no execution noise, no feature noise.
        """
        c = self.config
        exact = self.noise.is_zero and c.wheel_speed_noise == 0 and c.command_drop_prob == 0
        if not (self.cut_cycles and exact):
            return None
        return "memory" if target.uses_memory else "features"

    def observe(self, rng: np.random.Generator, rows: np.ndarray) -> np.ndarray:
        """Current (noisy) features of the worlds ``rows``; NaN for the others."""
        out = np.full((self.sim.n, N_FEATURES), np.nan)
        if len(rows):
            out[rows] = self.noise.apply(self.sim.ground_truth(rows).vectors, rng)
        return out

    def run(
        self,
        starts: list[Placement],
        actions: np.ndarray,
        *,
        target: StateMap | None,
        verify: bool = True,
        max_steps: int = 150,
        seed: int = 0,
        partial: bool = False,
    ) -> proto.TrialResults:
        """Run one trial per (start, action); see the module docstring."""
        actions = validate_actions(actions)
        n = len(starts)
        rng = np.random.default_rng(seed)
        if self.random_motor_start:
            motors = rng.integers(0, N_ACTIONS, n)
            # A start reached by driving keeps the motor state its drive left.
            starts = [
                p if p.preroll_steps else p.with_motor(int(m))
                for p, m in zip(starts, motors, strict=True)
            ]
        sim = self.sim
        sim.reset(starts, seeds=rng.integers(0, 2**31, n))
        sides = Memory(n, starts)  # last-seen sides and the memory columns
        outcome = np.full(n, -1)
        steps = np.zeros(n, dtype=np.int64)
        vsteps = np.zeros(n, dtype=np.int64)
        rows: list[list[np.ndarray]] = [[] for _ in range(n)]  # vector + sides per period
        phase_a = np.ones(n, dtype=bool)  # repeated-action phase
        turned = np.zeros(n)
        unseen = np.zeros(n, dtype=np.int64)  # periods in a row without both objects in view
        no_ball = np.zeros(n, dtype=np.int64)  # periods in a row without the ball in view
        prev_yaw = sim.robot[:, 2].copy()
        # Poses of the last stall_steps + 1 periods (all the stall test looks at).
        hist = deque([np.c_[sim.robot, sim.ball]], maxlen=self.stall_steps + 1)
        vec = self.observe(rng, np.arange(n))
        sides.update(vec, np.arange(n))
        policy = MapPolicy(target, self.policy_config) if target is not None else None
        if policy is not None:
            policy.reset(n)
        entered = np.zeros(n, dtype=bool)
        cuts = None if target is None or not verify else self._cuts_cycles(target)
        cycles = CycleWatch(n) if cuts else None
        acted_from = np.full(n, UNKNOWN)  # the state the map acted from (the loop watch's)
        self._record(vec, sides, np.arange(n), rows, target, phase_a, entered)
        if verify:  # starts already inside the target go straight to verification
            phase_a[entered] = False
        else:
            outcome[entered] = proto.OK
        limit = self.config.max_steps
        while True:
            running = sim.active & (outcome < 0)
            if not running.any():
                break
            act = actions.copy()
            ver = running & ~phase_a
            if policy is not None and ver.any():
                pa, info = policy.act(vec, sides.ball, sides.goal, sides.columns())
                act[ver] = pa[ver]
                acted_from = np.asarray(info["state"])
            # Worlds that are finished are not stepped (BatchSim skips non-running ones).
            sim.outcome[~running & (sim.outcome == int(Outcome.RUNNING))] = int(Outcome.TIMEOUT)
            res = sim.step(act)
            sides.acted(act[running], np.flatnonzero(running))
            steps[running & phase_a] += 1
            vsteps[ver] += 1
            yaw = sim.robot[:, 2]
            turned += np.abs(wrap_angle(yaw - prev_yaw)) * (running & phase_a)
            prev_yaw = yaw.copy()
            hist.append(np.c_[sim.robot, sim.ball])
            vec = self.observe(rng, np.flatnonzero(running))
            idx = np.flatnonzero(running)
            sides.update(vec[idx], idx)
            done = res.outcome != int(Outcome.RUNNING)
            scored = res.outcome == int(Outcome.SCORED)
            # Repeated-action phase.
            a_run = running & phase_a
            if target is None:
                outcome[a_run & scored] = proto.OK
            else:
                outcome[a_run & scored] = proto.OK  # scored on its own before entering
                self._record(
                    vec, sides, np.flatnonzero(a_run & ~done), rows, target, phase_a, entered
                )
                newly = a_run & entered & ~done
                if verify:
                    phase_a[newly] = False
                    if policy is not None:
                        policy.state[newly] = UNKNOWN
                else:
                    outcome[newly] = proto.OK
            if target is None:
                self._record(
                    vec, sides, np.flatnonzero(a_run & ~done), rows, None, phase_a, entered
                )
            fail = a_run & done & ~scored
            outcome[fail & (res.outcome == int(Outcome.TIMEOUT))] = proto.TIMEOUT
            outcome[fail & (res.outcome != int(Outcome.TIMEOUT))] = proto.FAILED
            open_a = a_run & (outcome < 0) & phase_a
            outcome[open_a & (steps >= max_steps)] = proto.TIMEOUT
            outcome[open_a & (turned > 2 * np.pi)] = proto.CIRCLED
            unseen = np.where(np.isfinite(vec).all(axis=1), 0, unseen + 1)
            if self.lost_steps and not partial:
                outcome[open_a & (unseen >= self.lost_steps) & (outcome < 0)] = proto.LOST
            if self.stall_steps and len(hist) > self.stall_steps:
                past = hist[0]
                now = hist[-1]
                moved = np.abs(now - past)
                moved[:, 2] = np.abs(wrap_angle(now[:, 2] - past[:, 2]))
                quiet = moved.max(axis=1) < 1e-3
                outcome[open_a & quiet & (steps >= self.stall_steps) & (outcome < 0)] = (
                    proto.STALLED
                )
            # Verification phase.
            v_run = running & ~phase_a
            outcome[v_run & scored] = proto.OK
            outcome[v_run & done & ~scored] = proto.VERIFY_FAILED
            outcome[v_run & (outcome < 0) & (steps + vsteps >= limit)] = proto.VERIFY_FAILED
            # Counted in the verification only: a start may have the ball out of view.
            no_ball = np.where(np.isfinite(vec[:, 0]) | ~v_run, 0, no_ball + 1)
            if self.verify_lost_steps:
                lost = v_run & (outcome < 0) & (no_ball >= self.verify_lost_steps)
                outcome[lost] = proto.VERIFY_LOST
            if cycles is not None:
                signature = world_signature(
                    sim, vec, sides, act, acted_from, with_memory=cuts == "memory"
                )
                cycling = cycles.update(signature, v_run & (outcome < 0))
                outcome[v_run & (outcome < 0) & cycling] = proto.VERIFY_CYCLED
        outcome[outcome < 0] = proto.TIMEOUT
        lengths = np.array([len(r) for r in rows])
        offsets = np.zeros(n + 1, dtype=np.int64)
        offsets[1:] = np.cumsum(lengths)
        width = N_FEATURES + 2 + N_MEMORY
        table = (
            np.concatenate([np.array(r).reshape(-1, width) for r in rows])
            if n
            else np.empty((0, width))
        )
        return proto.TrialResults(
            actions,
            outcome,
            steps,
            vsteps,
            offsets,
            table[:, :N_FEATURES].copy(),
            table[:, N_FEATURES].astype(np.int64),
            table[:, N_FEATURES + 1].astype(np.int64),
            table[:, N_FEATURES + 2 :].copy(),
        )

    @staticmethod
    def _record(vec, sides, idx, rows, target, phase_a, entered) -> None:
        """Append observations of the repeated-action phase; mark entries into the target."""
        if not len(idx):
            return
        idx = idx[phase_a[idx]]
        if target is not None and len(target) and len(idx):
            inside = (
                target.classify(
                    vec[idx],
                    ball_side=sides.ball[idx],
                    goal_side=sides.goal[idx],
                    memory=sides.columns(idx),
                )
                != UNKNOWN
            )
            entered[idx[inside]] = True
            idx = idx[~inside]
        memory = sides.columns()
        for i in idx:
            rows[i].append(np.r_[vec[i], sides.ball[i], sides.goal[i], memory[i]])


class RenderedTrialRunner(FastTrialRunner):
    """The same trials, but the robot sees rendered frames through a perception pipeline.

    Only ``observe`` differs: every running world's state is rendered from the onboard camera
    and measured by ``perception.measure`` (frame by frame; the runner keeps the sides).
    About 5 ms per world and period, so use it for small builds and for checking the fast one.
    """

    def __init__(self, config: SceneConfig | None = None, *, perception=None, **kwargs) -> None:
        super().__init__(config, **kwargs)
        from lfe_vision.perception import Perception
        from sim_render.gl import mujoco
        from sim_render.render import Renderer

        self.perception = perception or Perception()
        self._data = mujoco.MjData(self.sim.model)
        self._renderer = Renderer(self.sim.model, self.config)
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._mujoco = mujoco

    def observe(self, rng: np.random.Generator, rows: np.ndarray) -> np.ndarray:
        """Perceived features of the ``rows`` worlds (NaN elsewhere)."""
        out = np.full((self.sim.n, N_FEATURES), np.nan)
        mj = self._mujoco
        for i in rows:
            mj.mj_setState(self.sim.model, self._data, self.sim.states[i], self._spec)
            mj.mj_kinematics(self.sim.model, self._data)
            mj.mj_camlight(self.sim.model, self._data)  # camera poses are not part of kinematics
            out[i] = self.perception.measure(self._renderer.render(self._data)).vector()
        return out

    def close(self) -> None:
        """Release the renderer and the thread pool."""
        self._renderer.close()
        super().close()
