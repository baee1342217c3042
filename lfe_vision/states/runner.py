"""The trial-runner protocol: how the state builder asks the world for experience.

A runner runs "repeat action ``a`` from start ``p`` until the target zone, a failure or a step
limit" for many trials at once, and reports the feature vectors seen. With a target map it
ends the repeated-action phase when the observed vector enters the map (any state) and, when
``verify`` is set, then follows the map in closed loop: the trial succeeds only if the map
scores from where it entered (the lesson of the feasibility study: mere entry into an
over-large zone is no success). Without a target, success means scoring.

``lfe_tools.rollouts.runners`` implements it (a fast batched runner on ground-truth features and a
rendered one with frames through perception); a real robot could implement it too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from lfe_vision.states.statemap import StateMap

#: Trial outcome codes (``TrialResults.outcome``).
#: ``VERIFY_CYCLED``: the verification came back to where it was, period after period (a loop
#: that would time out; runners that can tell end it there). ``VERIFY_LOST``: the ball has been
#: out of view for longer than any verification that scored ever had it (runners that watch).
OK, FAILED, TIMEOUT, STALLED, CIRCLED, VERIFY_FAILED, LOST, VERIFY_CYCLED, VERIFY_LOST = range(9)
OUTCOME_NAMES = (
    "ok",
    "failed",
    "timeout",
    "stalled",
    "circled",
    "verify_failed",
    "lost",
    "verify_cycled",
    "verify_lost",
)


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class TrialResults:
    """Results of a batch of trials; vectors are ragged (CSR: ``offsets``).

    ``vectors[offsets[i]:offsets[i+1]]`` are the observations of trial ``i``'s repeated-action
    phase, from the start up to (not including) the one that entered the target; NaN columns
    are objects out of view, whose last-seen sides ``ball_side``/``goal_side`` give.
    """

    actions: np.ndarray  # (N,)
    outcome: np.ndarray  # (N,) codes above
    steps: np.ndarray  # (N,) periods of the repeated-action phase
    verify_steps: np.ndarray  # (N,) periods spent following the target map afterwards
    offsets: np.ndarray  # (N + 1,)
    vectors: np.ndarray  # (total, 5)
    ball_side: np.ndarray | None = None  # (total,) last-seen sides (Side values); None: unknown
    goal_side: np.ndarray | None = None  # (total,)
    memory: np.ndarray | None = None  # (total, 11) memory columns (lfe_vision.memory); None: none

    @property
    def sides(self) -> tuple[np.ndarray, np.ndarray]:
        """Last-seen sides of ball and goal per row of ``vectors`` (zeros = unknown if absent)."""
        zeros = np.zeros(len(self.vectors), dtype=np.int64)
        return (
            zeros if self.ball_side is None else np.asarray(self.ball_side, dtype=np.int64),
            zeros if self.goal_side is None else np.asarray(self.goal_side, dtype=np.int64),
        )

    @property
    def success(self) -> np.ndarray:
        """Mask of trials that reached the target (and scored from there when verified)."""
        return self.outcome == OK

    @property
    def search_steps(self) -> int:
        """Control periods spent by all trials (the paper's search time)."""
        return int(self.steps.sum() + self.verify_steps.sum())

    @classmethod
    def concat(cls, first: TrialResults, second: TrialResults) -> TrialResults:
        """The trials of ``first`` then those of ``second`` as one batch."""

        def join(a: np.ndarray | None, b: np.ndarray | None, rows_a: int, rows_b: int, fill):
            if a is None and b is None:
                return None
            a = np.full(rows_a, fill) if a is None else a
            b = np.full(rows_b, fill) if b is None else b
            return np.concatenate([a, b])

        na, nb = len(first.vectors), len(second.vectors)
        memory = None
        if first.memory is not None or second.memory is not None:
            width = (first.memory if first.memory is not None else second.memory).shape[1]
            memory = np.concatenate(
                [
                    np.full((na, width), np.nan) if first.memory is None else first.memory,
                    np.full((nb, width), np.nan) if second.memory is None else second.memory,
                ]
            )
        return cls(
            np.concatenate([first.actions, second.actions]),
            np.concatenate([first.outcome, second.outcome]),
            np.concatenate([first.steps, second.steps]),
            np.concatenate([first.verify_steps, second.verify_steps]),
            np.concatenate([first.offsets, second.offsets[1:] + first.offsets[-1]]),
            np.concatenate([first.vectors, second.vectors]).reshape(-1, first.vectors.shape[1]),
            join(first.ball_side, second.ball_side, na, nb, 0),
            join(first.goal_side, second.goal_side, na, nb, 0),
            memory,
        )

    def trial_index(self) -> np.ndarray:
        """Trial number of every row of ``vectors``."""
        return np.repeat(np.arange(len(self.actions)), np.diff(self.offsets))

    def take(self, mask: np.ndarray, lengths: np.ndarray | None = None) -> TrialResults:
        """The trials where ``mask``, in order, each cut to its first ``lengths`` rows."""
        mask = np.asarray(mask, dtype=bool)
        full = np.diff(self.offsets)
        lengths = full if lengths is None else np.minimum(np.asarray(lengths), full)
        trial = self.trial_index()
        row_in_trial = np.arange(len(self.vectors)) - self.offsets[trial]
        rows = mask[trial] & (row_in_trial < lengths[trial])

        def pick(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[rows]

        return TrialResults(
            self.actions[mask],
            self.outcome[mask],
            self.steps[mask],
            self.verify_steps[mask],
            np.concatenate([[0], np.cumsum(lengths[mask])]).astype(self.offsets.dtype),
            self.vectors[rows],
            pick(self.ball_side),
            pick(self.goal_side),
            pick(self.memory),
        )

    def arrays(self, prefix: str) -> dict[str, np.ndarray]:
        """The batch as named arrays (a checkpoint's NPZ), every name starting ``prefix``."""
        names = ("actions", "outcome", "steps", "verify_steps", "offsets", "vectors")
        out = {prefix + n: getattr(self, n) for n in names}
        for n in ("ball_side", "goal_side", "memory"):
            if getattr(self, n) is not None:
                out[prefix + n] = getattr(self, n)
        return out

    @classmethod
    def from_arrays(cls, arrays: Any, prefix: str) -> TrialResults | None:
        """Inverse of ``arrays`` (None when ``arrays`` holds no batch under ``prefix``)."""
        if prefix + "actions" not in arrays:
            return None

        def get(n: str) -> np.ndarray | None:
            return np.asarray(arrays[prefix + n]) if prefix + n in arrays else None

        names = ("actions", "outcome", "steps", "verify_steps", "offsets", "vectors")
        return cls(*(get(n) for n in names), get("ball_side"), get("goal_side"), get("memory"))

    def __len__(self) -> int:
        return len(self.actions)


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class EpisodeLog:
    """What a batch of episodes saw and did, period by period (a runner's ``closed_loop_log``).

    ``seen`` (T, n, 5): the features the policy was given (after the sensor delay);
    ``actions`` (T, n): what it chose; ``active`` (T, n): which episodes were still running
    (their actions moved the robot); ``scored`` and ``steps`` (n,): whether each episode
    scored, and in how many periods it ended.
    Enough to tell, without running them again, which episodes another policy would have
    driven the same way (``lfe_tools.rollouts.policy_eval.same_course``).
    """

    seen: np.ndarray
    actions: np.ndarray
    active: np.ndarray
    scored: np.ndarray
    steps: np.ndarray

    def __len__(self) -> int:
        return len(self.scored)

    @classmethod
    def empty(cls, n: int) -> EpisodeLog:
        """A log of ``n`` episodes that never ran (none scored, no period)."""
        return cls(
            np.empty((0, n, 5)),
            np.empty((0, n), dtype=np.int64),
            np.empty((0, n), dtype=bool),
            np.zeros(n, dtype=bool),
            np.zeros(n, dtype=np.int64),
        )

    def arrays(self, prefix: str) -> dict[str, np.ndarray]:
        """The log as named arrays (for an NPZ checkpoint); ``from_arrays`` reads them back."""
        return {
            f"{prefix}{k}": getattr(self, k)
            for k in ("seen", "actions", "active", "scored", "steps")
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], prefix: str) -> EpisodeLog | None:
        """The log saved by ``arrays`` (None when the arrays hold none)."""
        if f"{prefix}scored" not in arrays:
            return None
        return cls(
            *(
                np.asarray(arrays[f"{prefix}{k}"])
                for k in ("seen", "actions", "active", "scored", "steps")
            )
        )

    @classmethod
    def merge(cls, base: EpisodeLog, rows: np.ndarray, part: EpisodeLog) -> EpisodeLog:
        """``base`` with the episodes ``rows`` replaced by those of ``part`` (in that order)."""
        t = max(len(base.seen), len(part.seen))

        def pad(a: np.ndarray, fill) -> np.ndarray:
            extra = np.full((t - len(a), *a.shape[1:]), fill, dtype=a.dtype)
            return np.concatenate([a, extra]) if len(extra) else a.copy()

        seen, actions, active = (
            pad(base.seen, np.nan),
            pad(base.actions, 0),
            pad(base.active, False),
        )
        p_seen, p_actions, p_active = (
            pad(part.seen, np.nan),
            pad(part.actions, 0),
            pad(part.active, False),
        )
        seen[:, rows], actions[:, rows], active[:, rows] = p_seen, p_actions, p_active
        scored, steps = base.scored.copy(), base.steps.copy()
        scored[rows], steps[rows] = part.scored, part.steps
        return cls(seen, actions, active, scored, steps)


class TrialRunner(Protocol):
    """What the builder needs from the world."""

    def starts(self, n: int, *, seed: int, difficulty: tuple[float, float], kind: str) -> list[Any]:
        """``n`` start situations (opaque to the builder) of ``kind``.

        ``visible``: ball and goal in view; ``turned``: a short turn away from such a view;
        ``anywhere``: any situation on the field. ``difficulty`` grows from easy to hard.
        """

    def run(
        self,
        starts: list[Any],
        actions: np.ndarray,
        *,
        target: StateMap | None,
        verify: bool,
        max_steps: int,
        seed: int,
        partial: bool,
    ) -> TrialResults:
        """Run one trial per (start, action) pair; see the module docstring.

        ``partial``: a partial-view level, whose trials go on when ball or goal leave the view.
        """

    def start_vectors(self, starts: list[Any]) -> np.ndarray:
        """The feature vector (n, 5) seen at each start, before any action (NaN: not in view)."""

    def start_sides(self, starts: list[Any]) -> tuple[np.ndarray, np.ndarray]:
        """Sides (``Side`` values) ball and goal were last seen on before each start, (n,) each.

        ``Side.UNKNOWN`` where nothing was seen; the keys of partial views need them.
        """

    def start_memory(self, starts: list[Any]) -> np.ndarray:
        """Memory columns (n, 11, ``lfe_vision.memory``) at each start, its first view included.

        States over memory need them.
        """

    def closed_loop(
        self, starts: list[Any], target: StateMap, *, seed: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Episodes of the map's controller from every start, from rest (coverage check).

        Each runs until it scores, fails or reaches the episode's step limit; returns
        ``(scored mask, periods)``, (n,) each. See ``builder.py`` (closed-loop coverage).
        """
