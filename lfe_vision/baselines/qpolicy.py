"""A learned Q table as a saved policy (format ``lfe-q-table``) and its closed-loop controller.

``QTablePolicy`` is the file: the 319 x 9 table, the discretisation's thresholds, the
hysteresis and the training config and report. ``QPolicy`` is the greedy decision rule for many
robots at once (fast evaluation on exact features); ``QController`` is one robot on frames,
with the interface of ``lfe_vision.control.Controller``. Both act as in training: the greedy
action of the accepted discrete state, held while that state stays the same, where a new state
is accepted only after ``persist`` periods in a row (``qlearning.StateTracker``). Greedy ties
(e.g. a state training never updated: all zeros) go to the lowest action id (FF).

File (JSON, floats written with ``repr`` precision, so a load gives back the same numbers)::

    {"format": "lfe-q-table", "version": 1, "n_states": 319, "n_actions": 9,
     "thresholds": {...}, "persist": 2, "q": [[...] x 9] x 319, "visits": [[...]] (optional),
     "config": {...}, "report": {...}}
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lfe_vision import fileformat
from lfe_vision.actions import N_ACTIONS, Action
from lfe_vision.baselines import handmade
from lfe_vision.baselines.qlearning import StateTracker
from lfe_vision.control import VectorController
from lfe_vision.errors import ConfigError, StateMapError
from lfe_vision.fileformat import check_header
from lfe_vision.jsonfile import JsonFile

FORMAT = "lfe-q-table"
FORMAT_VERSION = 1


class QTableError(StateMapError):
    """A saved Q-table policy is missing, corrupted, or of a foreign format or version."""


def _flat(value: Any) -> list:
    """The leaves of a nested list."""
    if isinstance(value, list):
        return [x for v in value for x in _flat(v)]
    return [value]


@dataclass(eq=False)  # holds arrays: compare by identity, not elementwise
class QTablePolicy(JsonFile):
    """A greedy policy over the hand-made states, as saved and loaded."""

    FILE_WHAT = "Q-table policy"
    FILE_ERROR = QTableError

    q: np.ndarray  # (319, 9)
    thresholds: handmade.Thresholds = field(default_factory=handmade.Thresholds)
    persist: int = 2
    visits: np.ndarray | None = None  # (319, 9) updates per state and action
    config: dict = field(default_factory=dict)
    report: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.q = np.asarray(self.q, dtype=np.float64)
        shape = (handmade.N_STATES, N_ACTIONS)
        if self.q.shape != shape:
            raise QTableError(f"Q table must have shape {shape}, got {self.q.shape}")
        if not np.isfinite(self.q).all():
            raise QTableError("Q table holds non-finite values")
        if self.visits is not None:
            self.visits = np.asarray(self.visits, dtype=np.int64)
            if self.visits.shape != shape:
                raise QTableError(f"visits must have shape {shape}, got {self.visits.shape}")
        if not isinstance(self.persist, int) or isinstance(self.persist, bool) or self.persist < 1:
            raise QTableError(f"persist must be an int >= 1, got {self.persist!r}")

    def __len__(self) -> int:
        return handmade.N_STATES

    @property
    def greedy(self) -> np.ndarray:
        """Greedy action per state (319,), ties to the lowest id."""
        return np.argmax(self.q, axis=1)

    # -- file --------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The JSON document (see the module docstring)."""
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "n_states": handmade.N_STATES,
            "n_actions": N_ACTIONS,
            "thresholds": self.thresholds.to_dict(),
            "persist": self.persist,
            "q": self.q.tolist(),
            "visits": None if self.visits is None else self.visits.tolist(),
            "config": self.config,
            "report": self.report,
        }

    @classmethod
    def from_dict(cls, d: Any) -> QTablePolicy:
        """Inverse of ``to_dict``; QTableError naming what is wrong otherwise."""
        check_header(d, FORMAT, FORMAT_VERSION, what="Q-table policy", error=QTableError)
        missing = [k for k in ("thresholds", "persist", "q") if k not in d]
        if missing:
            raise QTableError(f"Q-table policy lacks {missing}")
        if d.get("n_states", handmade.N_STATES) != handmade.N_STATES:
            raise QTableError(f"n_states is {d.get('n_states')!r}, expected {handmade.N_STATES}")
        if d.get("n_actions", N_ACTIONS) != N_ACTIONS:
            raise QTableError(f"n_actions is {d.get('n_actions')!r}, expected {N_ACTIONS}")
        fileformat.check_numbers(d["q"], "q", error=QTableError)
        if d.get("visits") is not None:
            fileformat.check_numbers(d["visits"], "visits", error=QTableError)
            if any(not isinstance(v, int) or v < 0 for v in _flat(d["visits"])):
                raise QTableError("visits must hold ints >= 0")
        for name in ("config", "report"):
            fileformat.check_object(d.get(name), name, error=QTableError)
        try:
            thresholds = handmade.Thresholds.from_dict(d["thresholds"])
        except (ConfigError, TypeError) as exc:
            raise QTableError(f"bad thresholds in Q-table policy: {exc}") from None
        try:
            q = np.array(d["q"], dtype=np.float64)
            visits = None if d.get("visits") is None else np.array(d["visits"], dtype=np.int64)
        except (TypeError, ValueError) as exc:
            raise QTableError(f"Q table is not a numeric 319 x 9 array: {exc}") from None
        return cls(
            q=q,
            thresholds=thresholds,
            persist=d["persist"],
            visits=visits,
            config=dict(d.get("config") or {}),
            report=dict(d.get("report") or {}),
        )



class QPolicy:
    """The greedy rule for ``n`` robots at once (see the module docstring)."""

    def __init__(self, policy: QTablePolicy) -> None:
        self.policy = policy
        self._greedy = policy.greedy
        self.reset(1)

    def reset(self, n: int) -> None:
        """New episodes for ``n`` robots."""
        self.tracker = StateTracker(n, self.policy.persist)
        self.action = np.full(n, int(Action.SS), dtype=np.int64)

    def act(
        self,
        vectors: np.ndarray,
        ball_side: np.ndarray,
        goal_side: np.ndarray,
        memory: np.ndarray | None = None,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Actions (n,) for vectors (n, 5) and last-seen sides; info: state, raw_state, new.

        The hand-made states have no memory dimensions: ``memory`` is not used.
        """
        raw = handmade.classify(
            np.atleast_2d(vectors), ball_side, goal_side, self.policy.thresholds
        )
        state, changed = self.tracker.update(raw)
        self.action = np.where(changed, self._greedy[state], self.action)
        # The hand-made states cover every view (lost ones included): a state always acts.
        reason = np.zeros(len(state), dtype=np.int64)  # control.REASON_STATE
        return self.action.copy(), {
            "state": state,
            "raw_state": raw,
            "new": changed,
            "reason": reason,
        }


class QController(VectorController):
    """One robot in closed loop on frames: ``act(frame) -> (Action, info)``.

    Args:
        policy: the saved Q-table policy.
        perception: turns frames into ``Features`` and remembers the last-seen sides
            (``lfe_vision.perception.Perception``).
    """

    def __init__(self, policy: QTablePolicy, perception: Any) -> None:
        self.policy = policy
        super().__init__(QPolicy(policy), perception)

    def describe(self, state: int, info: dict[str, np.ndarray]) -> dict[str, Any]:
        """The hand-made state's name, before hysteresis, and whether the action is new."""
        return {
            "raw_state": int(info["raw_state"][0]),
            "state_name": handmade.name(state),
            "level": None,
            # Every view lies in a hand-made state, which chose the action (held while the
            # state persists): always "state", as the vectorised rule reports it.
            "reason": "state",
            "new": bool(info["new"][0]),
        }


def controller_factory(d: dict, perception: Any, policy: dict | None = None) -> QController:
    """``lfe_vision.policies`` factory for ``lfe-q-table`` files (no decision-rule options)."""
    from lfe_vision.policies import no_policy_options

    no_policy_options("Q-table", policy)
    return QController(QTablePolicy.from_dict(d), perception)


def rule_factory(d: dict, policy: dict | None = None) -> QPolicy:
    """The vectorised greedy rule of a saved Q table (``lfe_vision.policies.FORMATS``)."""
    from lfe_vision.policies import no_policy_options

    no_policy_options("Q-table", policy)
    return QPolicy(QTablePolicy.from_dict(d))
