"""The action-based state-space builder (paper Section 3.2), level by level from the goal out.

Level ``L`` (the paper's ``S_L``):

1. Ask the runner for starts of the level's kind and LEM difficulty (``difficulty_schedule``:
   first ``visible`` starts, ball and goal in view, easy near the goal then harder; then
   ``turned`` starts, a short turn away from such a view, so that ball, goal or both are out of
   view; then ``anywhere``), outside every state found so far.
2. From every start, run one trial per action: the action repeated until the target zone
   (level 1: the goal scored; level >= 2: any state found so far, *verified* by following the
   map in closed loop, with the no-rule controller, until it scores), a failure, a stall, a
   full circle or the trial step limit. Trials of ``visible`` levels also end when ball or goal
   stay out of view; those of partial-view levels go on.
3. For every start, keep the successful trial with the fewest steps (the documented rule when
   several actions succeed). Its vectors not already in a state are *positives* of its action,
   filed under their view key (``views.py``: both in view; only the ball, with the goal's
   last-seen side; only the goal, with the ball's; neither, with both sides). Vectors of
   failed trials are *negatives* of theirs.
4. Per (view key, action) with at least ``min_points`` positives from ``min_trials`` trials,
   fit a concentration ellipsoid in the view's visible components of the transformed space
   (``transform.py``; boundary ``m + 2`` for ``m`` components); in ``split`` mode, a cluster
   that one ellipsoid covers badly is split by k-means into up to ``max_split`` ellipsoids.
   Each ellipsoid is then *bounded*: its boundary is lowered from ``m + 2`` until the share of
   successes among the vectors inside (precision) reaches ``precision_target``. The view with
   nothing in sight has no components: its state per key is the action with the most
   positives, kept if its precision reaches the target.
5. Add the level's states to the map (the new target zone) and measure coverage. With
   ``coverage="closed_loop"`` a level is *kept* only if the map with its states shoots from at
   least as many of the coverage check's starts (``visible`` and ``anywhere``, the same seeded
   episodes every level) as the map without them; otherwise its states are dropped (verification
   in closed loop, level by level). Stop when coverage is reached, after ``max_levels``, or when
   a level of the schedule's last kind adds nothing (a level of an earlier kind that adds
   nothing moves the build on to the next kind).

Coverage, the paper's "the state space is almost covered", reported after every level:

- geometric, per view kind (``view_coverage``): the share of the first views of
  ``coverage_samples`` seeded ``visible`` and as many ``anywhere`` starts (seeded apart from
  the trials) that lie in some state, for each of both / ball / goal / none. No robot moves
  for it (the robot is placed and looks).
- closed loop (``coverage``, with ``coverage="closed_loop"``, the default): the share of the
  ``visible`` coverage starts from which the map's controller (``control.MapPolicy``, states
  and map-derived holds, no rule) scores from rest within the episode's step limit; the same
  from the ``anywhere`` coverage starts is ``coverage_anywhere``, and both together decide
  whether a level is kept.

With ``coverage="closed_loop"`` the build stops on coverage when the closed-loop coverage and
the geometric coverage of every view kind reach ``coverage_target``; with ``"states"`` (the
paper's stop) when the geometric coverage of every view kind does, and no closed-loop check is
run.

Search time is counted in control periods of every robot motion the build asks for: all trials,
verification included, *and* the closed-loop coverage checks that decide when it stops
(``search_steps_``; the checks' share is ``coverage_steps_``), and driving to starts the robot
reaches by driving (``drive_steps`` per level: every period driven to look at the candidates,
and again for every further trial from a start used, ``redrive_steps``).

Memory (``memory=True``, ``lfe_vision.memory``): in the levels of ``MEMORY_KINDS`` (starts the
robot drove to, ``spun`` and ``detour``, or where it remembers nothing, ``unseen`` and
``anywhere``) a partial-view state lives over the visible components *and* the memory of each
object out of view that was seen before (``views.dims_of_key(key, memory=True)``: the turn and
drive commands since it was in view); placed ``turned`` and ``orbit`` starts carry only the
last-seen sides, so their levels fit states without memory. ``MEMORY_SCHEDULE`` is the start
schedule of such a build. The construction is the paper's either way: the same trials, target
zones, verification, bounding by failed trials and kept-level rule.

The map's metadata records the ``PolicyConfig`` the runner verified with (``policy_config``),
so that it replays with the same controller.

Interrupt and resume: with ``fit(runner, checkpoint=PATH)`` the builder writes its progress
after every finished level (the map so far, the reports, the search steps and the kept
positives, atomically) and, when ``PATH`` exists, continues after its last level. Every
level's starts and trials are seeded by the level number alone, so a resumed build gives the
same map as an uninterrupted one (the checkpoint: ``build_checkpoint``; the records it holds:
``levels``).
"""

from __future__ import annotations

import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.cluster.vq import kmeans2

from lfe_vision.actions import N_ACTIONS, Action
from lfe_vision.checkpoint import Checkpoint
from lfe_vision.errors import ConfigError, StateMapError
from lfe_vision.features import N_FEATURES
from lfe_vision.jsonfile import as_json
from lfe_vision.progress import Progress, eta_text
from lfe_vision.states import runner as proto
from lfe_vision.states.boundary import BOUNDARIES, bounded_boundary, full_boundary
from lfe_vision.states.build_checkpoint import build_checkpoint, load_build, save_build
from lfe_vision.states.ellipsoid import ConcentrationEllipsoid
from lfe_vision.states.levels import (
    LevelReport,
    Pilot,
    Positives,
    next_schedule_index,
    schedule_entry,
    view_coverage,
)
from lfe_vision.states.statemap import UNKNOWN, State, StateMap
from lfe_vision.states.transform import Z_SCALE, transform_with_memory
from lfe_vision.states.views import (
    KEY_NAMES,
    N_KEYS,
    VIEW_BOTH,
    dims_of_key,
    keys_of,
    views_of,
)

#: Seeds the trials of a level's starts after its pilot (``StateSpaceBuilder.pilot_share``).
PILOT_SEED_OFFSET = 1_000_003
MODES = ("paper", "split")
COVERAGES = ("closed_loop", "states")
#: The default start schedule: (kind, lo, hi) per level; the last entry repeats.
DEFAULT_SCHEDULE: tuple[tuple[str, float, float], ...] = (
    ("visible", 0.0, 0.4),
    ("visible", 0.0, 0.7),
    ("visible", 0.0, 1.0),
    ("visible", 0.3, 1.0),
    ("turned", 0.0, 0.5),
    ("orbit", 0.0, 0.5),
    ("turned", 0.0, 1.0),
    ("orbit", 0.0, 1.0),
    ("anywhere", 0.0, 1.0),
)
#: Start kinds whose levels fit states over memory in a build with ``memory``: the robot's
#: memory there is what it really saw and did (``turned`` and ``orbit`` placements carry only
#: the last-seen sides, so their levels fit states without memory).
MEMORY_KINDS = ("spun", "detour", "return", "unseen", "anywhere")
#: The schedule of a build over memory: the default schedule's placed levels (whose states
#: need no memory), then levels whose starts carry real memory: ``spun`` (a spin away from a
#: view of both) and ``detour`` (round the ball, to face it from elsewhere), both reached by
#: driving, and ``unseen`` starts (placed turned away, remembering nothing), before ``anywhere``.
MEMORY_SCHEDULE: tuple[tuple[str, float, float], ...] = DEFAULT_SCHEDULE[:-1] + (
    ("spun", 0.0, 0.5),
    ("detour", 0.0, 0.5),
    ("spun", 0.0, 1.0),
    ("detour", 0.0, 1.0),
    ("unseen", 0.0, 0.5),
    ("unseen", 0.0, 1.0),
    ("anywhere", 0.0, 1.0),
)


def builder_defaults() -> dict[str, Any]:
    """``StateSpaceBuilder``'s hyperparameter defaults (tools take them from here)."""
    import inspect

    sig = inspect.signature(StateSpaceBuilder.__init__)
    return {k: p.default for k, p in sig.parameters.items() if k not in ("self", "progress")}


class StateSpaceBuilder:
    """Builds a ``StateMap`` by the paper's algorithm; scikit-learn estimator shape.

    Hyperparameters are only stored by ``__init__``; ``fit(runner)`` sets ``state_map_``,
    ``report_`` (one ``LevelReport`` per level), ``search_steps_``, ``stopped_because_``,
    ``coverage_`` (the ``coverage`` measure of the final map), ``state_coverage_``,
    ``coverage_steps_`` (periods of the closed-loop coverage checks) and ``positives_`` (the
    kept vectors with their winning actions, for other discretisations).

    ``coverage`` (module docstring): ``"closed_loop"`` (default) or ``"states"``.

    ``reuse_trials``: a stored trial of a start where every action failed becomes a success
    once its vectors enter a state found later, and is fitted again without running it
    (``_stored_now_solved``; off by default, docs/states.md has the measurement).

    ``keep_states``: a level whose states together lower the closed-loop success keeps those
    of them that, added one at a time (most positives first), do not (``_salvage``; every
    check it runs is search; off by default, docs/states.md has the measurement).

    ``boundary`` (``states/boundary.py``): ``"concentration"`` bounds each state by the paper's
    ``m + 2``; ``"gaussian"`` by the ``gaussian_quantile`` of ``chi2(m)`` (the discussion's
    Gaussian variant); either is then lowered to the precision target.
    """

    def __init__(
        self,
        *,
        mode: str = "paper",
        boundary: str = "concentration",
        gaussian_quantile: float = 0.9,
        starts_per_level: int = 100,
        max_levels: int = 12,
        max_trial_steps: int = 150,
        verify: bool = True,
        coverage: str = "closed_loop",
        coverage_target: float = 0.95,
        precision_target: float = 0.7,
        partial_precision: float = 0.4,
        min_points: int = 20,
        min_trials: int = 5,
        max_split: int = 3,
        reg: float = 1.0,
        difficulty_schedule: tuple[tuple, ...] | None = None,
        coverage_samples: int = 100,
        memory: bool = False,
        reuse_checks: bool = True,
        pilot_share: float = 1.0,
        reuse_trials: bool = False,
        keep_states: bool = False,
        seed: int = 0,
        progress: Progress | None = None,
    ) -> None:
        self.mode = mode
        self.boundary = boundary
        self.gaussian_quantile = gaussian_quantile
        self.starts_per_level = starts_per_level
        self.max_levels = max_levels
        self.max_trial_steps = max_trial_steps
        self.verify = verify
        self.coverage = coverage
        self.coverage_target = coverage_target
        self.precision_target = precision_target
        self.partial_precision = partial_precision
        self.min_points = min_points
        self.min_trials = min_trials
        self.max_split = max_split
        self.reg = reg
        self.difficulty_schedule = difficulty_schedule
        self.coverage_samples = coverage_samples
        self.memory = memory
        self.reuse_checks = reuse_checks
        self.pilot_share = pilot_share
        self.reuse_trials = reuse_trials
        self.keep_states = keep_states
        self.seed = seed
        self.progress = progress

    def _validate(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.coverage not in COVERAGES:
            raise ConfigError(f"coverage must be one of {COVERAGES}, got {self.coverage!r}")
        if self.boundary not in BOUNDARIES:
            raise ConfigError(f"boundary must be one of {BOUNDARIES}, got {self.boundary!r}")
        full_boundary(self.boundary, N_FEATURES, self.gaussian_quantile)  # validates the quantile
        for name in (
            "starts_per_level",
            "max_levels",
            "max_trial_steps",
            "min_points",
            "min_trials",
            "max_split",
            "coverage_samples",
        ):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"{name} must be a positive int, got {v!r}")
        if not isinstance(self.memory, bool):
            raise ConfigError(f"memory must be true or false, got {self.memory!r}")
        for name in ("reuse_checks", "reuse_trials", "keep_states"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{name} must be true or false, got {getattr(self, name)!r}")
        for name in ("coverage_target", "precision_target", "partial_precision", "pilot_share"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ConfigError(f"{name} must be in (0, 1], got {v!r}")
        if self.difficulty_schedule is not None and not self.difficulty_schedule:
            raise ConfigError("difficulty_schedule must name at least one (lo, hi) range")
        for entry in self._schedule():
            schedule_entry(entry)

    def params(self) -> dict[str, Any]:
        """The hyperparameters (stored in the map's metadata)."""
        names = (
            "mode boundary gaussian_quantile "
            "starts_per_level max_levels max_trial_steps verify coverage coverage_target "
            "precision_target partial_precision "
            "min_points min_trials max_split reg difficulty_schedule coverage_samples "
            "reuse_checks pilot_share seed"
        ).split()
        d = {n: getattr(self, n) for n in names}
        if self.memory:  # recorded only when set, so maps without memory keep their metadata
            d["memory"] = True
        if self.reuse_trials:  # likewise
            d["reuse_trials"] = True
        if self.keep_states:  # likewise
            d["keep_states"] = True
        d["difficulty_schedule"] = [list(schedule_entry(e)) for e in self._schedule()]
        return as_json(d)

    def _schedule(self) -> tuple[tuple, ...]:
        """The start schedule: as given, else the default (``MEMORY_SCHEDULE`` with memory)."""
        if self.difficulty_schedule is not None:
            return tuple(self.difficulty_schedule)
        return MEMORY_SCHEDULE if self.memory else DEFAULT_SCHEDULE

    def _say(self, text: str) -> None:
        if self.progress is not None:
            self.progress(text)

    # -------------------------------------------------------------------------------------
    def fit(
        self,
        runner: proto.TrialRunner,
        *,
        checkpoint: str | Path | None = None,
        resume: bool = True,
    ) -> StateSpaceBuilder:
        """Build the map by running trials through ``runner``.

        ``checkpoint``: a file to save progress to after every level and, with ``resume``, to
        resume from when it exists (see the module docstring; without ``resume`` an existing
        one is discarded first); removed when the build is complete.
        """
        self._validate()
        self._memory_level = False  # whether the level being fitted makes states over memory
        schedule = [schedule_entry(e) for e in self._schedule()]
        policy_config = getattr(runner, "policy_config", None)
        meta: dict[str, Any] = {"builder": self.params()}
        if policy_config is not None:
            meta["policy_config"] = asdict(policy_config)
        smap = StateMap(metadata=meta)
        cov_seed = self.seed + 99_991
        feasible_starts = runner.starts(
            self.coverage_samples, seed=cov_seed, difficulty=(0.0, 1.0), kind="visible"
        )
        anywhere_starts = runner.starts(
            self.coverage_samples, seed=cov_seed + 1, difficulty=(0.0, 1.0), kind="anywhere"
        )
        check_starts = feasible_starts + anywhere_starts
        views = runner.start_vectors(check_starts)
        check_memory = runner.start_memory(check_starts) if self.memory else None
        reports: list[LevelReport] = []
        self._kept: list[tuple[np.ndarray, np.ndarray, int, np.ndarray]] = []
        self._check_log: proto.EpisodeLog | None = None  # the last kept map's coverage check
        self._stored: proto.TrialResults | None = None  # trials of unsolved starts (reuse_trials)
        total_steps = 0
        coverage = 0.0
        score = -1.0  # pooled closed-loop success of the map so far (visible + anywhere)
        index = 0  # position in the schedule
        first, finished = 1, False
        if checkpoint is not None and not resume:
            self._checkpoint(Path(checkpoint)).remove()
        resumed = None if checkpoint is None else self._resume(Path(checkpoint))
        if resumed is not None:
            smap, reports, total_steps, coverage, finished = resumed
            first = len(reports) + 1
            kept_reports = [r for r in reports if r.kept and r.closed_loop_score is not None]
            score = kept_reports[-1].closed_loop_score if kept_reports else -1.0
            index = next_schedule_index(reports[-1], schedule) if reports else 0
            self._say(f"resumed from {checkpoint} after level {len(reports)}")
        for level in range(first, 0 if finished else self.max_levels + 1):
            t0 = time.perf_counter()
            kind, lo, hi = schedule[index]
            partial = kind != "visible"
            driven = getattr(runner, "driven_steps", 0)
            starts = self._starts(runner, smap, level, kind, (lo, hi))
            self._memory_level = self.memory and kind in MEMORY_KINDS
            self._say(
                f"level {level}: {len(starts) * N_ACTIONS} trials from {len(starts)} {kind} "
                f"starts (difficulty {lo}-{hi})"
            )
            res, pilot = self._trials(runner, smap, level, starts, partial, check_starts, score)
            # Driving to a start counts: every period driven to look at the candidates, and
            # again for every further trial from a start that is used (each trial drives there
            # anew; the runner starts those trials from where the first drive ended).
            used = starts[: len(res) // N_ACTIONS]
            redrive_steps = (N_ACTIONS - 1) * sum(_preroll(p) for p in used)
            drive_steps = getattr(runner, "driven_steps", 0) - driven + redrive_steps
            total_steps += drive_steps + res.search_steps
            reused, solved = self._stored_now_solved(smap) if level > 1 else (None, None)
            fitted = res if reused is None else proto.TrialResults.concat(res, reused)
            n_reused = 0 if reused is None else len(reused) // N_ACTIONS
            states, counts, rejected = self._fit_level(fitted, smap, level, len(used) + n_reused)
            if pilot.abandoned:
                rejected = rejected + _rejections(states, pilot.why)
                states = []
            before = list(smap.states)
            if states:
                smap.add(states)
            cov_steps, kept = pilot.check_steps, not pilot.abandoned
            cov_anywhere = reports[-1].coverage_anywhere if reports else 0.0
            level_score = None
            if self.coverage == "closed_loop":
                if states or not reports:
                    scored, periods, run_steps, log = self._coverage_check(
                        runner, check_starts, smap, previous=pilot.log
                    )
                    cov_steps += run_steps
                    n_vis = len(feasible_starts)
                    level_score = float(np.mean(scored)) if len(scored) else 0.0
                    if states and level_score < score and self.keep_states and len(states) > 1:
                        salvaged, scored, run_steps, log = self._salvage(
                            runner, check_starts, before, states, score, smap.metadata
                        )
                        cov_steps += run_steps
                        if salvaged:
                            dropped = [st for st in states if all(st is not k for k in salvaged)]
                            rejected = rejected + _rejections(
                                dropped, "it lowered the closed-loop success"
                            )
                            states = salvaged
                            smap = StateMap(before, smap.metadata)
                            smap.add(states)
                            level_score = float(np.mean(scored))
                    if states and level_score < score:
                        # The level's states make the map shoot from fewer starts: not kept.
                        kept = False
                        smap = StateMap(before, smap.metadata)
                        self._say(
                            f"level {level}: its {len(states)} states lower the closed-loop "
                            f"success ({level_score:.1%} < {score:.1%}): not kept"
                        )
                    else:
                        coverage = float(np.mean(scored[:n_vis])) if n_vis else 0.0
                        cov_anywhere = (
                            float(np.mean(scored[n_vis:])) if len(scored) > n_vis else 0.0
                        )
                        score = level_score
                        self._check_log = log
            if kept and solved is not None:
                self._stored = self._stored.take(np.repeat(~solved, N_ACTIONS))
            if self.reuse_trials:
                self._store_unsolved(res)
            if not kept:
                why = "its level lowered the closed-loop success"
                rejected = rejected + _rejections(states, why)
                states = []
            view_cov = view_coverage(smap, views, check_memory)
            state_cov = view_cov["both"]
            geometric_ok = all(v >= self.coverage_target for v in view_cov.values())
            if self.coverage == "states":
                coverage = min(view_cov.values())
            total_steps += cov_steps  # the pilot's check included
            rep = LevelReport(
                level=level,
                starts=len(starts),
                trials=len(res),
                successes=int(res.success.sum()),
                positives=counts[0],
                negatives=counts[1],
                states=[
                    {"action": Action(s.action).name, "key": KEY_NAMES[s.key], **s.stats}
                    for s in states
                ],
                rejected=rejected,
                coverage=coverage,
                search_steps=res.search_steps + cov_steps + drive_steps,
                trial_steps=int(res.steps.sum()),
                verify_steps=int(res.verify_steps.sum()),
                drive_steps=drive_steps,
                redrive_steps=redrive_steps,
                seconds=time.perf_counter() - t0,
                state_coverage=state_cov,
                coverage_steps=cov_steps,
                kind=kind,
                schedule_index=index,
                view_coverage=view_cov,
                coverage_anywhere=cov_anywhere,
                closed_loop_score=level_score,
                kept=kept,
                pilot_trials=pilot.trials,
                abandoned=pilot.abandoned,
                reused_trials=0 if reused is None else len(reused),
                reused_successes=0 if reused is None else int(reused.success.sum()),
                cycled_trials=int((res.outcome == proto.VERIFY_CYCLED).sum()),
                lost_trials=int((res.outcome == proto.VERIFY_LOST).sum()),
                successes_by_action={
                    Action(a).name: int(res.success[res.actions == a].sum())
                    for a in range(N_ACTIONS)
                },
                trials_by_action={
                    Action(a).name: int((res.actions == a).sum()) for a in range(N_ACTIONS)
                },
            )
            reports.append(rep)
            self._say(
                f"level {level}: {rep.successes}/{rep.trials} trials succeeded, "
                f"{len(states)} states ({', '.join(_label(s) for s in states) or 'none'}), "
                f"coverage {coverage:.1%} ({self.coverage}; views "
                + ", ".join(f"{k} {v:.0%}" for k, v in view_cov.items())
                + f"), {rep.search_steps:,} steps, {rep.seconds:.1f} s, "
                f"{len(rejected)} candidates rejected (in the map's level reports), "
                + _eta_levels(reports, level, self.max_levels, first)
            )
            reached = geometric_ok and (
                self.coverage == "states" or coverage >= self.coverage_target
            )
            last_kind = kind == schedule[-1][0]
            done = reached or (not states and last_kind)
            index = next_schedule_index(rep, schedule)
            if checkpoint is not None:
                self._save_checkpoint(Path(checkpoint), smap, reports, total_steps, coverage, done)
            if done:
                break
        stopped = self._stop_reason(reports)
        self._say(f"stopped: {stopped}")
        smap.metadata.update(
            as_json(
                {
                    "search_steps": int(total_steps),
                    "stopped_because": stopped,
                    "coverage": coverage,
                    "coverage_measure": self.coverage,
                    "state_coverage": reports[-1].state_coverage if reports else 0.0,
                    "view_coverage": reports[-1].view_coverage if reports else {},
                    "coverage_steps": sum(r.coverage_steps for r in reports),
                    "levels": [asdict(r) for r in reports],
                }
            )
        )
        self.state_map_ = smap
        self.report_ = reports
        self.search_steps_ = int(total_steps)
        self.coverage_ = coverage
        self.stopped_because_ = stopped
        self.state_coverage_ = reports[-1].state_coverage if reports else 0.0
        self.view_coverage_ = dict(reports[-1].view_coverage) if reports else {}
        self.coverage_steps_ = sum(r.coverage_steps for r in reports)
        self.positives_ = Positives.concat(self._kept)
        if checkpoint is not None:
            self._checkpoint(Path(checkpoint)).remove()
        return self

    def _coverage_check(
        self,
        runner: proto.TrialRunner,
        starts: list[Any],
        smap: StateMap,
        *,
        previous: proto.EpisodeLog | None = None,
    ) -> tuple[np.ndarray, np.ndarray, int, proto.EpisodeLog | None]:
        """The closed-loop coverage check: ``(scored, periods, periods run, log)``.

        With ``reuse_checks`` and a runner that keeps logs (``closed_loop_log``), only the
        episodes the new states would change are run; the others are the episodes of an
        earlier check (``previous``, else the last kept map's) again, and cost nothing: nobody
        acts.
        """
        seed = self.seed * 104_729 + 50_000
        if self.reuse_checks and hasattr(runner, "closed_loop_log"):
            previous = getattr(self, "_check_log", None) if previous is None else previous
            log, ran = runner.closed_loop_log(starts, smap, seed=seed, previous=previous)
            return log.scored, log.steps, int(log.steps[ran].sum()), log
        scored, periods = runner.closed_loop(starts, smap, seed=seed)
        return np.asarray(scored), np.asarray(periods), int(np.sum(periods)), None

    def _salvage(
        self,
        runner: proto.TrialRunner,
        check_starts: list[Any],
        before: list[State],
        states: list[State],
        score: float,
        metadata: dict[str, Any],
    ) -> tuple[list[State], np.ndarray, int, proto.EpisodeLog | None]:
        """The states of a level that, added one at a time, do not lower the success.

        ``keep_states``: the level's states together lowered the pooled closed-loop success of
        the coverage starts below ``score``; each state (most positives first) joins the map
        if the coverage check of the map with it scores at least as well as the map without
        it. Returns ``(kept states, their map's scored episodes, periods run, its log)``.
        """
        kept: list[State] = []
        best, best_scored, log, steps = score, np.empty(0, bool), None, 0
        for st in sorted(states, key=lambda s: -s.stats.get("points", 0)):
            trial = StateMap(before, metadata)
            trial.add(kept + [st])
            scored, _, run, trial_log = self._coverage_check(
                runner, check_starts, trial, previous=log
            )
            steps += run
            if float(np.mean(scored)) >= best:
                kept.append(st)
                best, best_scored, log = float(np.mean(scored)), scored, trial_log
        return kept, best_scored, steps, log

    def _trials(
        self,
        runner: proto.TrialRunner,
        smap: StateMap,
        level: int,
        starts: list[Any],
        partial: bool,
        check_starts: list[Any],
        score: float,
    ) -> tuple[proto.TrialResults, Pilot]:
        """One trial per (start, action) of the level, a pilot share of the starts first.

        The pilot (``pilot_share`` of the starts, from level 2 on, with closed-loop coverage)
        abandons the level when none of its trials succeeded, or when the states fitted on
        it lower the closed-loop success of the map (the check the whole level would face);
        otherwise the other starts' trials follow, and the level goes on as without a pilot.
        """

        def run(part: list[Any], seed: int) -> proto.TrialResults:
            return runner.run(
                [s for s in part for _ in range(N_ACTIONS)],
                np.tile(np.arange(N_ACTIONS), len(part)),
                target=None if level == 1 else smap,
                verify=self.verify and level > 1,
                max_steps=self.max_trial_steps,
                seed=seed,
                partial=partial,
            )

        seed = self.seed * 104_729 + level
        k = int(np.ceil(self.pilot_share * len(starts)))
        if level == 1 or self.coverage != "closed_loop" or k >= len(starts):
            return run(starts, seed), Pilot()
        res = run(starts[:k], seed)
        pilot = Pilot(trials=len(res))
        if not res.success.any():
            why = f"its pilot ({len(res)} trials) had no success"
            self._say(f"level {level}: {why}: abandoned")
            return res, replace(pilot, abandoned=True, why=why)
        n_kept = len(self._kept)
        states, _, _ = self._fit_level(res, smap, level, k)
        del self._kept[n_kept:]  # a trial fit: its positives are not kept
        if states:
            scored, _, steps, log = self._coverage_check(
                runner, check_starts, StateMap([*smap.states, *states], smap.metadata)
            )
            pilot = replace(pilot, check_steps=steps, log=log)
            if float(np.mean(scored)) < score:
                why = (
                    f"its pilot's states ({len(res)} trials) lowered the closed-loop success "
                    f"({float(np.mean(scored)):.1%} < {score:.1%})"
                )
                self._say(f"level {level}: {why}: abandoned")
                return res, replace(pilot, abandoned=True, why=why)
        rest = run(starts[k:], seed + PILOT_SEED_OFFSET)
        return proto.TrialResults.concat(res, rest), pilot

    # -- stored trials (reuse_trials): the paper's step 2 applied to what is already stored ------
    def _stored_now_solved(
        self, smap: StateMap
    ) -> tuple[proto.TrialResults | None, np.ndarray | None]:
        """Stored trials of unsolved starts that now reach the grown target zone.

        A stored trial (an earlier level's, all of whose start's trials failed) whose vectors
        enter a state of ``smap`` would have ended there as a success: it becomes one, cut
        before that vector, without a robot moving (its verification is the level's
        closed-loop check). Returns the starts' whole trial groups (the others stay failures)
        and the mask of the stored starts they are, or ``(None, None)``.
        """
        st = self._stored
        if st is None or not len(st) or not len(smap):
            return None, None
        ball_side, goal_side = st.sides
        memory = st.memory if self.memory else None
        inside = (
            smap.classify(st.vectors, ball_side=ball_side, goal_side=goal_side, memory=memory)
            != UNKNOWN
        )
        rows = np.flatnonzero(inside)
        trial = st.trial_index()[rows]
        first = np.full(len(st), -1)
        hit, at = np.unique(trial, return_index=True)
        first[hit] = rows[at] - st.offsets[hit]
        now_ok = first >= 0
        solved = now_ok.reshape(-1, N_ACTIONS).any(axis=1)
        if not solved.any():
            return None, None
        take = np.repeat(solved, N_ACTIONS)
        cut = replace(
            st,
            outcome=np.where(now_ok, proto.OK, st.outcome),
            steps=np.where(now_ok, first, st.steps),
            verify_steps=np.zeros_like(st.verify_steps),
        )
        lengths = np.where(now_ok, first, np.diff(st.offsets))
        return cut.take(take, lengths), solved

    def _store_unsolved(self, res: proto.TrialResults) -> None:
        """Keep the trials of the level's starts where no action succeeded."""
        unsolved = ~res.success.reshape(-1, N_ACTIONS).any(axis=1)
        if unsolved.any():
            part = res.take(np.repeat(unsolved, N_ACTIONS))
            self._stored = part if self._stored is None else proto.TrialResults.concat(
                self._stored, part
            )

    def _stop_reason(self, reports: list[LevelReport]) -> str:
        """Why the build ended: coverage reached, a level added nothing, or max_levels."""
        last = reports[-1] if reports else None
        if (
            last is not None
            and all(v >= self.coverage_target for v in last.view_coverage.values())
            and (self.coverage == "states" or last.coverage >= self.coverage_target)
        ):
            return "coverage reached"
        if not reports or not reports[-1].states:
            return "a level added nothing"
        return "max_levels"

    # -- checkpoints (lfe_vision.states.build_checkpoint) ------------------------------------
    def _checkpoint(self, path: Path) -> Checkpoint:
        """This build's checkpoint at ``path`` (its settings: the hyperparameters)."""
        return build_checkpoint(path, self.params())

    def _save_checkpoint(
        self,
        path: Path,
        smap: StateMap,
        reports: list[LevelReport],
        steps: int,
        cov: float,
        done: bool,
    ) -> None:
        """Progress after a level (``build_checkpoint.save_build``)."""
        kept, log = getattr(self, "_kept", []), getattr(self, "_check_log", None)
        stored = getattr(self, "_stored", None)
        save_build(self._checkpoint(path), smap, reports, steps, cov, done, kept, log, stored)

    def _resume(self, path: Path):
        """Read a checkpoint written with the same hyperparameters (None when there is none)."""
        loaded = load_build(self._checkpoint(path))
        if loaded is None:
            return None
        smap, reports, steps, cov, finished, self._kept, self._check_log, self._stored = loaded
        return smap, reports, steps, cov, finished

    def _starts(
        self,
        runner: proto.TrialRunner,
        smap: StateMap,
        level: int,
        kind: str,
        lo_hi: tuple[float, float],
    ) -> list[Any]:
        """Starts whose first view is outside every state found so far (the paper's step 2).

        Starts of partial-view levels (kinds other than ``visible``) must also show a partial
        view: those are the views the level is for.
        """
        want = self.starts_per_level
        if not len(smap) and kind == "visible":
            return runner.starts(want, seed=self.seed * 7919 + level, difficulty=lo_hi, kind=kind)
        kept: list[Any] = []
        for attempt in range(8):
            cand = runner.starts(
                4 * want,
                seed=(self.seed * 7919 + level) * 16 + attempt,
                difficulty=lo_hi,
                kind=kind,
            )
            first = runner.start_vectors(cand)
            ball_side, goal_side = runner.start_sides(cand)
            memory = runner.start_memory(cand) if self.memory else None
            outside = (
                smap.classify(first, ball_side=ball_side, goal_side=goal_side, memory=memory)
                == UNKNOWN
                if len(smap)
                else np.ones(len(cand), bool)
            )
            if kind != "visible":
                outside &= views_of(first) != VIEW_BOTH
            kept.extend(c for c, o in zip(cand, outside, strict=True) if o)
            if len(kept) >= want:
                break
        return kept[:want]

    # -------------------------------------------------------------------------------------
    def _fit_level(self, res: proto.TrialResults, smap: StateMap, level: int, n_starts: int):
        trial = res.trial_index()
        vec = res.vectors
        ball_side, goal_side = res.sides
        memory = res.memory if self.memory else None
        z = transform_with_memory(vec, memory)
        keys = keys_of(vec, ball_side, goal_side)
        usable = np.ones(len(vec), dtype=bool)
        if len(smap):
            usable &= (
                smap.classify(vec, ball_side=ball_side, goal_side=goal_side, memory=memory)
                == UNKNOWN
            )
        # The winner per start: fewest steps among its successful trials.
        start = np.arange(len(res)) // N_ACTIONS
        cost = np.where(res.success, res.steps + res.verify_steps, np.iinfo(np.int64).max)
        best = np.full(n_starts, -1)
        order = np.lexsort((cost, start))
        for i in order:
            if res.success[i] and best[start[i]] < 0:
                best[start[i]] = i
        winner = np.zeros(len(res), dtype=bool)
        winner[best[best >= 0]] = True
        pos_row = usable & winner[trial]  # fitted: vectors where this action is the best one
        ok_row = usable & res.success[trial]  # counted in precision: the action works from here
        neg_row = usable & ~res.success[trial]
        row_action = res.actions[trial]
        self._kept.append((vec[pos_row], row_action[pos_row], level, keys[pos_row]))
        states: list[State] = []
        rejected: list[dict[str, Any]] = []
        for key in range(N_KEYS):
            in_key = keys == key
            if not (pos_row & in_key).any():
                continue
            dims = self._dims(key)
            found_key: list[State] = []
            for a in range(N_ACTIONS):
                # Rows whose memory lacks what the key's states need (an object out of view
                # since a placed start) cannot lie in a state over memory.
                has = np.isfinite(z[:, dims]).all(axis=1)
                p_rows = pos_row & in_key & (row_action == a) & has
                n_rows = neg_row & in_key & (row_action == a) & has
                o_rows = ok_row & in_key & (row_action == a) & has
                n_trials = len(np.unique(trial[p_rows]))
                info = {
                    "key": KEY_NAMES[key],
                    "action": Action(a).name,
                    "positives": int(p_rows.sum()),
                    "trials": n_trials,
                    "negatives": int(n_rows.sum()),
                }
                if p_rows.sum() < self._min_points(key) or n_trials < self.min_trials:
                    if n_trials:
                        rejected.append({**info, "why": "too few positives or trials"})
                    continue
                if dims:
                    found = self._fit_action(
                        z[p_rows][:, dims],
                        z[n_rows][:, dims],
                        z[o_rows][:, dims],
                        trial[p_rows],
                        a,
                        level,
                        key,
                    )
                else:
                    found = self._discrete(p_rows, n_rows, o_rows, trial, a, level, key)
                if not found:
                    rejected.append(
                        {
                            **info,
                            "why": f"precision below {self._precision_target(key)} everywhere",
                        }
                    )
                found_key.extend(found)
            if not dims and len(found_key) > 1:
                # One discrete state per key: the action that won from the most vectors.
                found_key = [max(found_key, key=lambda st: st.stats["points"])]
            states.extend(found_key)
        return states, (int(pos_row.sum()), int(neg_row.sum())), rejected

    def _min_points(self, key: int) -> int:
        """Fewest positives a state of ``key`` needs.

        ``min_points`` for the 5 components of a both-in-view state, in proportion for fewer
        (at least 10; 10 for the discrete ones).
        """
        m = len(self._dims(key))
        return max(10, round(self.min_points * m / N_FEATURES))

    def _dims(self, key: int) -> list[int]:
        """State dimensions of a state of ``key`` in this build (memory or not)."""
        return list(dims_of_key(key, self._memory_level))

    def _uses_memory(self, key: int) -> bool:
        """Whether a state of ``key`` in this build lives over memory dimensions."""
        return self._memory_level and dims_of_key(key, True) != dims_of_key(key, False)

    def _precision_target(self, key: int) -> float:
        """Precision a state of ``key`` must reach (``partial_precision`` for partial views)."""
        return self.precision_target if key == 0 else self.partial_precision

    def _discrete(
        self,
        p_rows: np.ndarray,
        n_rows: np.ndarray,
        o_rows: np.ndarray,
        trial: np.ndarray,
        action: int,
        level: int,
        key: int,
    ) -> list[State]:
        """The state of a view with nothing in sight: no components, bounded by precision."""
        n_ok, n_neg = int(o_rows.sum()), int(n_rows.sum())
        prec = n_ok / (n_ok + n_neg) if n_ok + n_neg else 0.0
        if prec < self._precision_target(key):
            return []
        stats = {
            "points": int(p_rows.sum()),
            "trials": int(len(np.unique(trial[p_rows]))),
            "inside": int(p_rows.sum()),
            "precision": round(prec, 4),
            "recall": 1.0,
            "negatives_inside": n_neg,
            "boundary_scale": 1.0,
        }
        empty = np.empty(0)
        return [State(empty, np.empty((0, 0)), int(action), int(level), 2.0, stats, key)]

    def _fit_action(
        self,
        zp: np.ndarray,
        zn: np.ndarray,
        zo: np.ndarray,
        trials: np.ndarray,
        action: int,
        level: int,
        key: int = 0,
    ) -> list[State]:
        """States for one action and view key, fitted to positives ``zp``.

        They are bounded by the successes ``zo`` (all trials of the action that succeeded)
        against the negatives ``zn``.
        """
        single = self._bounded(zp, zn, zo, trials, action, level, key)
        mp = self._min_points(key)
        if self.mode == "paper" or self.max_split < 2 or len(zp) < 2 * mp:
            return [single] if single is not None else []
        best = [single] if single is not None else []
        best_recall = single.stats["recall"] if single is not None else 0.0
        rng = np.random.default_rng(self.seed + 31 * level + action)
        for k in range(2, self.max_split + 1):
            if len(zp) < k * mp:
                break
            _, labels = kmeans2(zp / Z_SCALE[self._dims(key)], k, minit="++", seed=rng)
            parts = []
            for c in range(k):
                sel = labels == c
                if sel.sum() >= mp:
                    st = self._bounded(zp[sel], zn, zo, trials[sel], action, level, key)
                    if st is not None:
                        parts.append(st)
            if not parts:
                continue
            covered = np.zeros(len(zp), dtype=bool)
            for st in parts:
                covered |= st.ellipsoid.contains(zp)
            recall = float(covered.mean())
            if recall > best_recall + 0.1:  # a clearly better cover: the cluster is not convex
                best, best_recall = parts, recall
        for st in best:
            st.stats["recall_action"] = best_recall
        return best

    def _bounded(
        self,
        zp: np.ndarray,
        zn: np.ndarray,
        zo: np.ndarray,
        trials: np.ndarray,
        action: int,
        level: int,
        key: int = 0,
    ) -> State | None:
        dims = self._dims(key)
        try:
            e = ConcentrationEllipsoid(
                reg=self.reg, scale=Z_SCALE[dims], min_points=self._min_points(key)
            ).fit(zp)
        except (ValueError, StateMapError):
            return None
        full = full_boundary(self.boundary, len(dims), self.gaussian_quantile)
        d_pos = e.mahalanobis(zp)
        d_ok = e.mahalanobis(zo)
        d_neg = e.mahalanobis(zn) if len(zn) else np.empty(0)
        mp = self._min_points(key)
        b, prec, _ = bounded_boundary(d_ok, d_neg, full, self._precision_target(key), mp)
        inside = int((d_pos <= b).sum())
        if b <= 0 or inside < mp:
            return None
        n_trials = int(len(np.unique(trials[d_pos <= b])))
        if n_trials < self.min_trials:
            return None
        stats = {
            "points": int(len(zp)),
            "trials": int(len(np.unique(trials))),
            "inside": inside,
            "precision": round(prec, 4),
            "recall": round(inside / len(zp), 4),
            "negatives_inside": int((d_neg <= b).sum()),
            "boundary_scale": round(b / full, 4),
        }
        return State(
            e.mean_, e.covariance_, int(action), int(level), b, stats, key, self._uses_memory(key)
        )


def _preroll(start: Any) -> int:
    """Periods the robot drove to reach ``start`` (``Placement.preroll_steps``; 0 if placed)."""
    return int(getattr(start, "preroll_steps", 0))


def _eta_levels(reports: list[LevelReport], level: int, max_levels: int, first: int) -> str:
    """``ETA at most 40 s (8 levels left at most)``: this run's mean level time times the rest."""
    left = max_levels - level
    ran = reports[first - 1 :]
    mean = sum(r.seconds for r in ran) / len(ran) if ran else float("nan")
    return f"ETA at most {eta_text(left * mean)} ({left} levels left at most)"


def _label(state: State) -> str:
    """``FF`` for a both-in-view state, ``FB@ball/goal=left`` for others (progress lines)."""
    name = Action(state.action).name
    return name if state.key == 0 else f"{name}@{KEY_NAMES[state.key]}"


def _rejections(states: list[State], why: str) -> list[dict[str, str]]:
    """The map's records of fitted states that were not kept, and why."""
    return [
        {"key": KEY_NAMES[st.key], "action": Action(st.action).name, "why": why} for st in states
    ]
