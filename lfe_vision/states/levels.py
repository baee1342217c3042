"""The records of a build: schedule entries, what each level added, the positives kept.

``StateSpaceBuilder`` writes these; the build report, checkpoints and the ledger read them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lfe_vision.errors import ConfigError
from lfe_vision.features import N_FEATURES
from lfe_vision.states import runner as proto
from lfe_vision.states.statemap import UNKNOWN, StateMap
from lfe_vision.states.views import VIEW_NAMES, views_of
from lfe_vision.vocabulary import START_KINDS


def schedule_entry(entry: Any) -> tuple[str, float, float]:
    """A schedule entry as ``(kind, lo, hi)``; a bare ``(lo, hi)`` means ``visible``."""
    if isinstance(entry, (list, tuple)) and len(entry) == 2:
        entry = ("visible", *entry)
    if (
        not isinstance(entry, (list, tuple))
        or len(entry) != 3
        or entry[0] not in START_KINDS
        or not all(isinstance(v, (int, float)) for v in entry[1:])
        or not 0.0 <= entry[1] <= entry[2] <= 1.0
    ):
        raise ConfigError(
            f"difficulty_schedule entries must be (lo, hi) or (kind, lo, hi) with kind in "
            f"{START_KINDS} and 0 <= lo <= hi <= 1, got {entry!r}"
        )
    return str(entry[0]), float(entry[1]), float(entry[2])


@dataclass(frozen=True)
class LevelReport:
    """What one level added, and the steps it cost (``ledger``)."""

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
    kind: str = "visible"
    schedule_index: int = 0
    view_coverage: dict[str, float] = field(default_factory=dict)
    successes_by_action: dict[str, int] = field(default_factory=dict)
    trials_by_action: dict[str, int] = field(default_factory=dict)
    coverage_anywhere: float = 0.0
    closed_loop_score: float | None = None
    kept: bool = True
    drive_steps: int = 0
    redrive_steps: int = 0
    trial_steps: int = 0
    verify_steps: int = 0
    pilot_trials: int = 0
    abandoned: bool = False
    reused_trials: int = 0  # stored trials fitted again (reuse_trials): no robot moved for them
    reused_successes: int = 0  # of those, the ones that now reach the target zone
    cycled_trials: int = 0  # verifications ended in a loop that repeats (``VERIFY_CYCLED``)
    lost_trials: int = 0  # verifications ended with the ball long out of view (``VERIFY_LOST``)

    def ledger(self) -> dict[str, Any]:
        """Where the level's search steps went; the four parts sum to ``search_steps``."""
        return {
            "level": self.level,
            "kind": self.kind,
            "kept": self.kept,
            "abandoned": self.abandoned,
            "trials": self.trials,
            "trial_steps": self.trial_steps,
            "verify_steps": self.verify_steps,
            "coverage_steps": self.coverage_steps,
            "drive_steps": self.drive_steps,
            "search_steps": self.search_steps,
            "reused_trials": self.reused_trials,  # fitted again from storage: no steps
            "cycled_trials": self.cycled_trials,  # verifications ended early, in a loop
            "lost_trials": self.lost_trials,  # verifications ended early, the ball long unseen
            "coverage": self.coverage,
            "coverage_anywhere": self.coverage_anywhere,
        }


@dataclass(frozen=True)
class Pilot:
    """What a level's pilot did: its trials, its coverage check's cost, and whether it gave up."""

    trials: int = 0
    check_steps: int = 0
    abandoned: bool = False
    why: str = ""
    log: proto.EpisodeLog | None = None


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class Positives:
    """The vectors the builder kept (step 3): raw features (n, 5), winning action, level, key.

    ``keys`` are the view keys (``views.py``); partial views have NaN columns.
    """

    vectors: np.ndarray
    actions: np.ndarray
    levels: np.ndarray
    keys: np.ndarray

    @classmethod
    def concat(cls, parts: list[tuple[np.ndarray, np.ndarray, int, np.ndarray]]) -> Positives:
        """Join per-level ``(vectors, actions, level, keys)`` parts."""
        if not parts:
            e = np.empty(0, np.int64)
            return cls(np.empty((0, N_FEATURES)), e, e.copy(), e.copy())
        return cls(
            np.concatenate([p[0] for p in parts]).reshape(-1, N_FEATURES),
            np.concatenate([p[1] for p in parts]).astype(np.int64),
            np.concatenate([np.full(len(p[1]), p[2]) for p in parts]).astype(np.int64),
            np.concatenate([p[3] for p in parts]).astype(np.int64),
        )


def next_schedule_index(rep: LevelReport, schedule: list[tuple[str, float, float]]) -> int:
    """Schedule position after level ``rep``.

    The next entry; past an empty level, the first entry of the next kind; the last entry
    repeats.
    """
    i = rep.schedule_index
    if not rep.states:
        later = [j for j in range(i + 1, len(schedule)) if schedule[j][0] != rep.kind]
        return later[0] if later else i
    return min(i + 1, len(schedule) - 1)

def view_coverage(
    smap: StateMap, views: np.ndarray, memory: np.ndarray | None = None
) -> dict[str, float]:
    """Share of first views in some state, per view kind (sides unknown, as at a start)."""
    kind = views_of(views)
    inside = (
        smap.classify(views, memory=memory) != UNKNOWN
        if len(smap)
        else np.zeros(len(views), bool)
    )
    return {
        name: float(inside[kind == v].mean()) if (kind == v).any() else 1.0
        for v, name in enumerate(VIEW_NAMES)
    }
