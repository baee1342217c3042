"""The trial-runner protocol: how the state builder asks the world for experience.

A runner runs "repeat action ``a`` from start ``p`` until the target zone, a failure or a step
limit" for many trials at once, and reports the feature vectors seen. With a target map it
ends the repeated-action phase when the observed vector enters the map (any state) and, when
``verify`` is set, then follows the map in closed loop: the trial succeeds only if the map
scores from where it entered (the lesson of the feasibility study: mere entry into an
over-large zone is no success). Without a target, success means scoring.

``sim_render.harness.runners`` implements it (a fast batched runner on ground-truth features and a
rendered one with frames through perception); a real robot could implement it too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from lfe_vision.states.statemap import StateMap

#: Trial outcome codes (``TrialResults.outcome``).
OK, FAILED, TIMEOUT, STALLED, CIRCLED, VERIFY_FAILED, LOST = 0, 1, 2, 3, 4, 5, 6
OUTCOME_NAMES = ("ok", "failed", "timeout", "stalled", "circled", "verify_failed", "lost")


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

    def trial_index(self) -> np.ndarray:
        """Trial number of every row of ``vectors``."""
        return np.repeat(np.arange(len(self.actions)), np.diff(self.offsets))

    def __len__(self) -> int:
        return len(self.actions)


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
