"""The action-based state-space builder (paper Section 3.2), level by level from the goal out.

Level ``L`` (the paper's ``S_L``):

1. Ask the runner for starts with ball and goal in view, at the LEM difficulty of the level
   (``difficulty_schedule``: easy starts near the goal first, harder later), outside every
   state found so far.
2. From every start, run one trial per action: the action repeated until the target zone
   (level 1: the goal scored; level >= 2: any state found so far, *verified* by following the
   map from there in closed loop until it scores), a failure, a stall, a full circle or the
   trial step limit.
3. For every start, keep the successful trial with the fewest steps (the documented rule when
   several actions succeed). Its vectors - both objects visible, not already in a state - are
   *positives* of its action. Vectors of failed trials are *negatives* of theirs.
4. Per action with at least ``min_points`` positives from ``min_trials`` trials, fit a
   concentration ellipsoid in the transformed space (``transform.py``); in ``split`` mode, a
   cluster that one ellipsoid covers badly is split by k-means into up to ``max_split``
   ellipsoids. Each ellipsoid is then *bounded*: its boundary is lowered from ``m + 2`` until
   the share of positives among the vectors inside (precision) reaches ``precision_target``.
5. Add the level's states to the map (the new target zone) and measure coverage on
   ``coverage_samples`` seeded feasible starts (visible placements over all difficulties,
   seeded apart from the trials). Stop when coverage reaches ``coverage_target``, a level adds
   nothing, or after ``max_levels``.

Coverage (``coverage`` setting), the paper's "the state space is almost covered":

- ``"closed_loop"`` (default): the share of the feasible starts from which the map shoots -
  the controller (``control.MapPolicy``: states, hold and fallback) follows the map from rest
  until it scores, fails or reaches the episode's step limit. This is what the map is for
  ("a map that shoots from everywhere") and what verification already asks of each trial.
- ``"states"``: the share of the starts' first views inside some state (geometric). Reported
  at every level whatever the setting (``state_coverage``). The feasibility study reached 99 %
  of it with 1.7 % success; precision-bounded builds reach 10-88 % of it, and those that reach
  most score lowest (README, "Why closed-loop coverage"), so it is not the default stop.

Search time is counted in control periods over all trials, verification included. The
closed-loop coverage check is a measuring instrument like the greedy evaluations of
Q-learning (``baselines/qlearning.py``): its periods are reported (``coverage_steps_``) but not
counted as search time.

Interrupt and resume: with ``fit(runner, checkpoint=PATH)`` the builder writes its progress
after every finished level (the map so far, the reports, the search steps and the kept
positives, atomically) and, when ``PATH`` exists, continues after its last level. Every
level's starts and trials are seeded by the level number alone, so a resumed build gives the
same map as an uninterrupted one.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.cluster.vq import kmeans2

from lfe_vision.actions import N_ACTIONS, Action
from lfe_vision.errors import ConfigError, StateMapError
from lfe_vision.features import N_FEATURES
from lfe_vision.states import runner as proto
from lfe_vision.states.boundary import BOUNDARIES, full_boundary
from lfe_vision.states.ellipsoid import ConcentrationEllipsoid
from lfe_vision.states.statemap import UNKNOWN, State, StateMap
from lfe_vision.states.transform import SCALE, transform

MODES = ("paper", "split")
COVERAGES = ("closed_loop", "states")


@dataclass(frozen=True)
class LevelReport:
    """What one level added."""

    level: int
    starts: int
    trials: int
    successes: int
    positives: int
    negatives: int
    states: list[dict[str, Any]] = field(default_factory=list)
    rejected: list[dict[str, Any]] = field(default_factory=list)
    coverage: float = 0.0
    search_steps: int = 0
    seconds: float = 0.0
    state_coverage: float = 0.0
    coverage_steps: int = 0


@dataclass(frozen=True)
class Positives:
    """The vectors the builder kept (step 3): raw features (n, 5), winning action, level."""

    vectors: np.ndarray
    actions: np.ndarray
    levels: np.ndarray

    @classmethod
    def concat(cls, parts: list[tuple[np.ndarray, np.ndarray, int]]) -> Positives:
        """Join per-level ``(vectors, actions, level)`` parts."""
        if not parts:
            return cls(np.empty((0, N_FEATURES)), np.empty(0, np.int64), np.empty(0, np.int64))
        return cls(
            np.concatenate([v for v, _, _ in parts]).reshape(-1, N_FEATURES),
            np.concatenate([a for _, a, _ in parts]).astype(np.int64),
            np.concatenate([np.full(len(a), lv) for _, a, lv in parts]).astype(np.int64),
        )


def bounded_boundary(
    d_pos: np.ndarray, d_neg: np.ndarray, full: float, precision_target: float, min_points: int
) -> tuple[float, float, int]:
    """Largest boundary ``b <= full`` whose inside has precision >= target.

    Returns ``(b, precision, positives inside)``; ``b = 0`` when no boundary qualifies.
    """
    cand = np.sort(d_pos[d_pos <= full])
    if len(cand) < min_points:
        return 0.0, 0.0, 0
    neg = np.sort(d_neg)
    n_pos = np.arange(1, len(cand) + 1)
    n_neg = np.searchsorted(neg, cand, side="right")
    prec = n_pos / (n_pos + n_neg)
    ok = (prec >= precision_target) & (n_pos >= min_points)
    if not ok.any():
        return 0.0, float(prec.max()), 0
    j = int(np.flatnonzero(ok)[-1])
    # Extend to just below the next negative (or the full boundary): same inside, larger margin.
    nxt_neg = neg[n_neg[j]] if n_neg[j] < len(neg) else np.inf
    nxt_pos = cand[j + 1] if j + 1 < len(cand) else np.inf
    b = (
        min(full, 0.5 * (cand[j] + min(nxt_neg, nxt_pos)))
        if np.isfinite(min(nxt_neg, nxt_pos))
        else full
    )
    b = max(b, cand[j])
    return float(b), float(prec[j]), int(n_pos[j])


class StateSpaceBuilder:
    """Builds a ``StateMap`` by the paper's algorithm; scikit-learn estimator shape.

    Hyperparameters are only stored by ``__init__``; ``fit(runner)`` sets ``state_map_``,
    ``report_`` (one ``LevelReport`` per level), ``search_steps_``, ``stopped_because_``,
    ``coverage_`` (the ``coverage`` measure of the final map), ``state_coverage_``,
    ``coverage_steps_`` (periods of the closed-loop coverage checks) and ``positives_`` (the
    kept vectors with their winning actions, for other discretisations).

    ``coverage`` (module docstring): ``"closed_loop"`` (default) or ``"states"``.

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
        starts_per_level: int = 300,
        max_levels: int = 8,
        max_trial_steps: int = 150,
        verify: bool = True,
        coverage: str = "closed_loop",
        coverage_target: float = 0.95,
        precision_target: float = 0.9,
        min_points: int = 40,
        min_trials: int = 5,
        max_split: int = 3,
        reg: float = 1.0,
        difficulty_schedule: tuple[tuple[float, float], ...] = ((0.0, 0.4), (0.0, 0.7), (0.0, 1.0)),
        coverage_samples: int = 500,
        seed: int = 0,
        progress: Callable[[str], None] | None = None,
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
        self.min_points = min_points
        self.min_trials = min_trials
        self.max_split = max_split
        self.reg = reg
        self.difficulty_schedule = difficulty_schedule
        self.coverage_samples = coverage_samples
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
        for name in ("coverage_target", "precision_target"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ConfigError(f"{name} must be in (0, 1], got {v!r}")
        if not self.difficulty_schedule:
            raise ConfigError("difficulty_schedule must name at least one (lo, hi) range")

    def params(self) -> dict[str, Any]:
        """The hyperparameters (stored in the map's metadata)."""
        names = (
            "mode boundary gaussian_quantile "
            "starts_per_level max_levels max_trial_steps verify coverage coverage_target "
            "precision_target "
            "min_points min_trials max_split reg difficulty_schedule coverage_samples seed"
        ).split()
        return json.loads(json.dumps({n: getattr(self, n) for n in names}))  # JSON types

    def _say(self, text: str) -> None:
        if self.progress is not None:
            self.progress(text)

    # -------------------------------------------------------------------------------------
    def fit(
        self, runner: proto.TrialRunner, *, checkpoint: str | Path | None = None
    ) -> StateSpaceBuilder:
        """Build the map by running trials through ``runner``.

        ``checkpoint``: a file to save progress to after every level and to resume from when
        it exists (see the module docstring); removed when the build is complete.
        """
        self._validate()
        smap = StateMap(metadata={"builder": self.params()})
        feasible_starts = runner.starts(
            self.coverage_samples, seed=self.seed + 99_991, difficulty=(0.0, 1.0)
        )
        feasible = runner.start_vectors(feasible_starts)
        feasible = feasible[np.isfinite(feasible).all(axis=1)]
        reports: list[LevelReport] = []
        self._kept: list[tuple[np.ndarray, np.ndarray, int]] = []
        total_steps = 0
        coverage = 0.0
        first, finished = 1, False
        if checkpoint is not None and Path(checkpoint).exists():
            smap, reports, total_steps, coverage, finished = self._resume(Path(checkpoint))
            first = len(reports) + 1
            self._say(f"resumed from {checkpoint} after level {len(reports)}")
        for level in range(first, 0 if finished else self.max_levels + 1):
            t0 = time.perf_counter()
            lo_hi = self.difficulty_schedule[min(level - 1, len(self.difficulty_schedule) - 1)]
            starts = self._starts(runner, smap, level, lo_hi)
            tiled = [s for s in starts for _ in range(N_ACTIONS)]
            actions = np.tile(np.arange(N_ACTIONS), len(starts))
            self._say(
                f"level {level}: {len(tiled)} trials from {len(starts)} starts (difficulty {lo_hi})"
            )
            res = runner.run(
                tiled,
                actions,
                target=None if level == 1 else smap,
                verify=self.verify and level > 1,
                max_steps=self.max_trial_steps,
                seed=self.seed * 104_729 + level,
            )
            total_steps += res.search_steps
            states, counts, rejected = self._fit_level(res, smap, level, len(starts))
            if states:
                smap.add(states)
            state_cov = (
                float((smap.classify(feasible) != UNKNOWN).mean())
                if len(feasible) and len(smap)
                else 0.0
            )
            coverage, cov_steps = state_cov, 0
            if self.coverage == "closed_loop" and states:
                self._say(f"level {level}: coverage check, {len(feasible_starts)} episodes")
                scored, periods = runner.closed_loop(
                    feasible_starts, smap, seed=self.seed * 104_729 + 50_000 + level
                )
                coverage, cov_steps = float(np.mean(scored)), int(np.sum(periods))
            elif self.coverage == "closed_loop":
                coverage = reports[-1].coverage if reports else 0.0  # same map as before
            rep = LevelReport(
                level=level,
                starts=len(starts),
                trials=len(res),
                successes=int(res.success.sum()),
                positives=counts[0],
                negatives=counts[1],
                states=[{"action": Action(s.action).name, **s.stats} for s in states],
                rejected=rejected,
                coverage=coverage,
                search_steps=res.search_steps,
                seconds=time.perf_counter() - t0,
                state_coverage=state_cov,
                coverage_steps=cov_steps,
            )
            reports.append(rep)
            self._say(
                f"level {level}: {rep.successes}/{rep.trials} trials succeeded, "
                f"{len(states)} states ({', '.join(s['action'] for s in rep.states) or 'none'}), "
                f"coverage {coverage:.1%} ({self.coverage}; states {state_cov:.1%}), "
                f"{rep.search_steps:,} steps, {rep.seconds:.1f} s"
            )
            for r in rejected:
                self._say(f"  not a state: {r}")
            done = not states or coverage >= self.coverage_target
            if checkpoint is not None:
                self._save_checkpoint(Path(checkpoint), smap, reports, total_steps, coverage, done)
            if done:
                break
        stopped = self._stop_reason(reports)
        self._say(f"stopped: {stopped}")
        smap.metadata.update(
            json.loads(
                json.dumps(
                    {
                        "search_steps": int(total_steps),
                        "stopped_because": stopped,
                        "coverage": coverage,
                        "coverage_measure": self.coverage,
                        "state_coverage": reports[-1].state_coverage if reports else 0.0,
                        "coverage_steps": sum(r.coverage_steps for r in reports),
                        "levels": [asdict(r) for r in reports],
                    }
                )
            )
        )
        self.state_map_ = smap
        self.report_ = reports
        self.search_steps_ = int(total_steps)
        self.coverage_ = coverage
        self.stopped_because_ = stopped
        self.state_coverage_ = reports[-1].state_coverage if reports else 0.0
        self.coverage_steps_ = sum(r.coverage_steps for r in reports)
        self.positives_ = Positives.concat(self._kept)
        if checkpoint is not None:
            for path in (Path(checkpoint), Path(checkpoint).with_suffix(".npz")):
                path.unlink(missing_ok=True)
        return self

    def _stop_reason(self, reports: list[LevelReport]) -> str:
        """Why the build ended: coverage reached, a level added nothing, or max_levels."""
        if reports and reports[-1].coverage >= self.coverage_target:
            return "coverage reached"
        if not reports or not reports[-1].states:
            return "a level added nothing"
        return "max_levels"

    # -- checkpoints ------------------------------------------------------------------------
    def _save_checkpoint(
        self,
        path: Path,
        smap: StateMap,
        reports: list[LevelReport],
        steps: int,
        cov: float,
        done: bool,
    ) -> None:
        """Progress after a level: JSON (map, reports, counters) + NPZ (kept positives)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        kept = Positives.concat(getattr(self, "_kept", []))
        npz = path.with_suffix(".npz")
        with open(npz.with_name(npz.name + ".tmp"), "wb") as fh:
            np.savez(fh, vectors=kept.vectors, actions=kept.actions, levels=kept.levels)
        npz.with_name(npz.name + ".tmp").replace(npz)
        doc = {
            "format": "lfe-build-checkpoint",
            "version": 1,
            "builder": self.params(),
            "state_map": smap.to_dict(),
            "levels": [asdict(r) for r in reports],
            "search_steps": int(steps),
            "coverage": cov,
            "finished": bool(done),
        }
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(json.loads(json.dumps(doc))))
        tmp.replace(path)

    def _resume(self, path: Path):
        """Read a checkpoint written with the same hyperparameters."""
        try:
            doc = json.loads(path.read_text())
            if doc.get("format") != "lfe-build-checkpoint" or doc.get("version") != 1:
                raise StateMapError(f"{path} is not a build checkpoint (version 1)")
            theirs = {k: v for k, v in doc["builder"].items() if k != "max_levels"}
            smap = StateMap.from_dict(doc["state_map"], source=str(path))
            reports = [LevelReport(**r) for r in doc["levels"]]
            with np.load(path.with_suffix(".npz")) as z:
                vec, act, lev = z["vectors"], z["actions"], z["levels"]
        except (OSError, KeyError, TypeError, ValueError) as exc:
            raise StateMapError(f"build checkpoint {path} is unreadable: {exc}") from exc
        ours = {k: v for k, v in self.params().items() if k != "max_levels"}
        if ours != theirs:
            diff = sorted(k for k in ours if ours[k] != theirs.get(k))
            raise ConfigError(
                f"checkpoint {path} was written with other builder settings ({diff}); "
                "remove it or build with the same settings"
            )
        self._kept = [(vec[lev == lv], act[lev == lv], int(lv)) for lv in np.unique(lev)]
        return smap, reports, int(doc["search_steps"]), float(doc["coverage"]), doc["finished"]

    def _starts(self, runner: proto.TrialRunner, smap: StateMap, level: int, lo_hi) -> list[Any]:
        """Starts whose first view is outside every state found so far (the paper's step 2)."""
        want = self.starts_per_level
        if not len(smap):
            return runner.starts(want, seed=self.seed * 7919 + level, difficulty=lo_hi)
        kept: list[Any] = []
        for attempt in range(8):
            cand = runner.starts(
                4 * want, seed=(self.seed * 7919 + level) * 16 + attempt, difficulty=lo_hi
            )
            outside = smap.classify(runner.start_vectors(cand)) == UNKNOWN
            kept.extend(c for c, o in zip(cand, outside, strict=True) if o)
            if len(kept) >= want:
                break
        return kept[:want]

    # -------------------------------------------------------------------------------------
    def _fit_level(self, res: proto.TrialResults, smap: StateMap, level: int, n_starts: int):
        trial = res.trial_index()
        vec = res.vectors
        z = transform(vec)
        usable = np.isfinite(vec).all(axis=1)
        if len(smap):
            usable &= smap.classify(vec) == UNKNOWN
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
        self._kept.append((vec[pos_row], res.actions[trial[pos_row]], level))
        states: list[State] = []
        rejected: list[dict[str, Any]] = []
        for a in range(N_ACTIONS):
            p_rows = pos_row & (res.actions[trial] == a)
            n_rows = neg_row & (res.actions[trial] == a)
            o_rows = ok_row & (res.actions[trial] == a)
            n_trials = len(np.unique(trial[p_rows]))
            info = {
                "action": Action(a).name,
                "positives": int(p_rows.sum()),
                "trials": n_trials,
                "negatives": int(n_rows.sum()),
            }
            if p_rows.sum() < self.min_points or n_trials < self.min_trials:
                if n_trials:
                    rejected.append({**info, "why": "too few positives or trials"})
                continue
            found = self._fit_action(z[p_rows], z[n_rows], z[o_rows], trial[p_rows], a, level)
            if not found:
                rejected.append(
                    {**info, "why": f"precision below {self.precision_target} at every boundary"}
                )
            states.extend(found)
        return states, (int(pos_row.sum()), int(neg_row.sum())), rejected

    def _fit_action(
        self,
        zp: np.ndarray,
        zn: np.ndarray,
        zo: np.ndarray,
        trials: np.ndarray,
        action: int,
        level: int,
    ) -> list[State]:
        """States for one action, fitted to positives ``zp``.

        They are bounded by the successes ``zo`` (all trials of the action that succeeded)
        against the negatives ``zn``.
        """
        single = self._bounded(zp, zn, zo, trials, action, level)
        if self.mode == "paper" or self.max_split < 2 or len(zp) < 2 * self.min_points:
            return [single] if single is not None else []
        best = [single] if single is not None else []
        best_recall = single.stats["recall"] if single is not None else 0.0
        rng = np.random.default_rng(self.seed + 31 * level + action)
        for k in range(2, self.max_split + 1):
            if len(zp) < k * self.min_points:
                break
            _, labels = kmeans2(zp / SCALE, k, minit="++", seed=rng)
            parts = []
            for c in range(k):
                sel = labels == c
                if sel.sum() >= self.min_points:
                    st = self._bounded(zp[sel], zn, zo, trials[sel], action, level)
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
    ) -> State | None:
        try:
            e = ConcentrationEllipsoid(reg=self.reg, scale=SCALE, min_points=self.min_points).fit(
                zp
            )
        except (ValueError, StateMapError):
            return None
        full = full_boundary(self.boundary, N_FEATURES, self.gaussian_quantile)
        d_pos = e.mahalanobis(zp)
        d_ok = e.mahalanobis(zo)
        d_neg = e.mahalanobis(zn) if len(zn) else np.empty(0)
        b, prec, _ = bounded_boundary(d_ok, d_neg, full, self.precision_target, self.min_points)
        inside = int((d_pos <= b).sum())
        if b <= 0 or inside < self.min_points:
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
        return State(e.mean_, e.covariance_, int(action), int(level), b, stats)
