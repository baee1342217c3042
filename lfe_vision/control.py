"""Closed-loop control from a state map: frame -> perception -> (Kalman) -> state -> action.

``MapPolicy`` is the decision rule, vectorised over many robots so that fast evaluation on
ground-truth features and the single-robot ``Controller`` on frames share one implementation:

1. Classify the vector into a state (smallest ``Delta`` among containing ellipsoids).
2. Hysteresis: the robot stays in its current state while the vector is still inside that
   state's ellipsoid, unless the vector lies in any state of a *lower* level (closer to the
   goal; the target zone the state was built to reach): progress towards the goal is always
   taken, sideways switches (e.g. between turning left and turning right under the motor lag)
   are not. An action is the same command held while the
   state stays the same, as in the paper.
3. Unknown (in no state, or ball or goal not visible): for up to ``hold_unknown`` frames the
   robot keeps the action of the state it was in (short spells, e.g. a dropped frame). After
   that the fallback: ball not visible -> spin towards the side it was last seen on; ball
   visible but goal not -> spin towards the goal's last-seen side; both visible but in no
   state -> ``PolicyConfig.fallback``:

   - ``"line_up"`` (default): arc away from the goal's side of the ball - forward-right
     (``FS``) when the goal appears left of the ball in the image, forward-left (``SF``) when
     right of it. It needs only the sign of ``goal_pos - ball_pos``. Best of eight rules on
     1,000 development placements (README), e.g. 92.2 % against 88.7 % for ``arc_to_ball``
     with the same map, and 88.0 % against 79.9 % with no states at all.
   - ``"arc_to_ball"``: arc towards the side the ball is on (the rule before; acting as the
     nearest state instead was measured worse still).

   A fallback action is held for ``fallback_hold`` frames (no chattering between looking for
   the ball and looking for the goal).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from lfe_vision.actions import Action
from lfe_vision.errors import ConfigError
from lfe_vision.features import Features, Side
from lfe_vision.states.statemap import UNKNOWN, StateMap

#: The rules for "both visible but in no state" (module docstring, rule 3).
FALLBACKS = ("line_up", "arc_to_ball")

#: Why an action was chosen (``info["reason"]``).
REASON_STATE, REASON_HOLD, REASON_FALLBACK = 0, 1, 2
REASONS = ("state", "hold", "fallback")


@dataclass(frozen=True)
class PolicyConfig:
    """Decision-rule settings (see the module docstring)."""

    hysteresis: bool = True
    hold_unknown: int = 4
    fallback_hold: int = 8
    fallback: str = "line_up"

    def __post_init__(self) -> None:
        if self.fallback not in FALLBACKS:
            raise ConfigError(f"fallback must be one of {FALLBACKS}, got {self.fallback!r}")
        for name in ("hold_unknown", "fallback_hold"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 0:
                raise ConfigError(f"{name} must be an int >= 0, got {v!r}")


class StatePolicy:
    """What every state-based decision rule shares, for ``n`` robots at once.

    Per-robot memory, holding an action through short unknown spells, and the fallback
    (module docstring, rule 3).

    Subclasses say which state each vector is in (hysteresis included) and its action:
    ``_choose(vectors) -> (state, state_action)``, both (n,), state -1 when unknown.
    """

    def __init__(self, config: PolicyConfig | None = None) -> None:
        self.config = config or PolicyConfig()
        self.reset(1)

    def reset(self, n: int) -> None:
        """Forget everything (new episodes for ``n`` robots)."""
        self.state = np.full(n, UNKNOWN, dtype=np.int64)
        self.action = np.full(n, int(Action.SS), dtype=np.int64)
        self.unknown_for = np.zeros(n, dtype=np.int64)
        self.fallback_for = np.zeros(n, dtype=np.int64)

    def _choose(self, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def act(
        self, vectors: np.ndarray, ball_side: np.ndarray, goal_side: np.ndarray
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Actions (n,) for feature vectors (n, 5) and last-seen sides (n,) of ball and goal."""
        cfg = self.config
        vectors = np.atleast_2d(vectors)
        state, state_action = self._choose(vectors)
        known = state >= 0
        actions = np.where(known, state_action, self.action)
        reason = np.full(len(vectors), REASON_STATE)
        # Unknown: hold the last state's action for a short spell, then fall back.
        self.unknown_for = np.where(known, 0, self.unknown_for + 1)
        hold = ~known & (self.state >= 0) & (self.unknown_for <= cfg.hold_unknown)
        reason[hold] = REASON_HOLD
        fall = ~known & ~hold
        keep_fb = fall & (self.fallback_for > 0) & (self.fallback_for < cfg.fallback_hold)
        fresh = fall & ~keep_fb
        if fresh.any():
            actions[fresh] = fallback_actions(
                vectors[fresh],
                np.asarray(ball_side)[fresh],
                np.asarray(goal_side)[fresh],
                cfg.fallback,
            )
        actions[keep_fb] = self.action[keep_fb]
        reason[fall] = REASON_FALLBACK
        self.fallback_for = np.where(fall, self.fallback_for + 1, 0)
        self.fallback_for[fresh] = 1
        # Remember the state only while it is known or held.
        self.state = np.where(known, state, np.where(hold, self.state, UNKNOWN))
        self.action = actions.astype(np.int64)
        return self.action.copy(), {"state": np.where(known, state, UNKNOWN), "reason": reason}


class MapPolicy(StatePolicy):
    """The decision rule of a state map for ``n`` robots at once (module docstring, rules 1-2)."""

    def __init__(self, state_map: StateMap, config: PolicyConfig | None = None) -> None:
        self.state_map = state_map
        super().__init__(config)

    def _choose(self, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sm = self.state_map
        n = len(vectors)
        if not len(sm):
            return np.full(n, UNKNOWN, dtype=np.int64), np.zeros(n, dtype=np.int64)
        deltas = sm.deltas(vectors)
        state = sm.classify_deltas(deltas).copy()
        if self.config.hysteresis:
            cur = self.state
            has = cur >= 0
            rows = np.flatnonzero(has)
            still_inside = np.zeros(n, dtype=bool)
            still_inside[rows] = deltas[rows, cur[rows]] <= sm.boundaries[cur[rows]]
            # Entering any state of a lower level ends the current action (its target zone).
            lower_state = np.full(n, UNKNOWN)
            if len(rows):
                inside = deltas[rows] <= sm.boundaries
                inside &= sm.levels[None, :] < sm.levels[cur[rows]][:, None]
                masked = np.where(inside, deltas[rows], np.inf)
                lower_state[rows] = np.where(inside.any(axis=1), masked.argmin(axis=1), UNKNOWN)
            lower = lower_state >= 0
            state[lower] = lower_state[lower]
            keep = has & still_inside & ~lower
            state[keep] = cur[keep]
        return state, sm.actions[np.maximum(state, 0)]


def fallback_actions(
    vectors: np.ndarray, ball_side: np.ndarray, goal_side: np.ndarray, rule: str = "line_up"
) -> np.ndarray:
    """The documented fallback for unknown views (module docstring, rule 3), vectorised."""
    if rule not in FALLBACKS:
        raise ConfigError(f"fallback must be one of {FALLBACKS}, got {rule!r}")
    ball_vis = np.isfinite(vectors[:, 1])
    goal_vis = np.isfinite(vectors[:, 3])
    left_spin, right_spin = int(Action.BF), int(Action.FB)
    out = np.where(np.asarray(ball_side) == int(Side.RIGHT), right_spin, left_spin)
    goal_spin = np.where(np.asarray(goal_side) == int(Side.RIGHT), right_spin, left_spin)
    out = np.where(ball_vis & ~goal_vis, goal_spin, out)
    ball_pos, goal_pos = np.nan_to_num(vectors[:, 1]), np.nan_to_num(vectors[:, 3])
    if rule == "line_up":
        arc = np.where(goal_pos >= ball_pos, int(Action.SF), int(Action.FS))
    else:
        arc = np.where(ball_pos >= 0, int(Action.FS), int(Action.SF))
    return np.where(ball_vis & goal_vis, arc, out)


class FeatureSource(Protocol):
    """Anything with ``extract(frame) -> Features`` (e.g. ``lfe_vision.perception.Perception``)."""

    def extract(self, frame: np.ndarray) -> Features:
        """Features of one frame."""


class VectorController:
    """One robot in closed loop around a vectorised decision rule: ``act(frame) -> (action, info)``.

    The frame -> features -> action plumbing every method shares (``Controller`` for state
    maps, the baselines' ``KdController`` and ``QController``): ``rule`` has the shape of
    ``MapPolicy`` (``reset(n)``, ``act(vectors, ball_side, goal_side) -> (actions, info)`` with
    ``info["state"]``); subclasses add what they know about a state in ``describe``.
    """

    def __init__(self, rule: Any, perception: FeatureSource) -> None:
        self.rule = rule
        self.perception = perception
        self.reset()

    def reset(self) -> None:
        """Start a new episode."""
        self.rule.reset(1)
        if hasattr(self.perception, "reset"):
            self.perception.reset()

    def describe(self, state: int, info: dict[str, np.ndarray]) -> dict[str, Any]:
        """Extra ``info`` entries for the chosen state (``info`` is the rule's, for one robot)."""
        return {"reason": REASONS[int(info["reason"][0])]}

    def act_features(self, features: Features) -> tuple[Action, dict[str, Any]]:
        """The action for already-extracted features."""
        actions, info = self.rule.act(
            features.vector()[None],
            np.array([int(features.ball_side)]),
            np.array([int(features.goal_side)]),
        )
        state = int(info["state"][0])
        return Action(int(actions[0])), {
            "features": features,
            "state": state,
            **self.describe(state, info),
        }

    def act(self, frame: np.ndarray) -> tuple[Action, dict[str, Any]]:
        """Perceive ``frame`` and return the action with what led to it."""
        return self.act_features(self.perception.extract(frame))


class Controller(VectorController):
    """One robot in closed loop on a state map: ``act(frame) -> (action, info)``.

    Args:
        state_map: the learned map.
        perception: turns frames into ``Features`` and keeps the per-episode memory (last-seen
            sides, optional Kalman smoothing: ``PerceptionConfig.smoothing``).
        config: the decision-rule settings.
    """

    def __init__(
        self, state_map: StateMap, perception: FeatureSource, *, config: PolicyConfig | None = None
    ) -> None:
        super().__init__(MapPolicy(state_map, config), perception)

    @property
    def policy(self) -> MapPolicy:
        """The decision rule (a ``MapPolicy``)."""
        return self.rule

    def describe(self, state: int, info: dict[str, np.ndarray]) -> dict[str, Any]:
        """Level of the state, and why the action was chosen."""
        level = None if state < 0 else int(self.rule.state_map.states[state].level)
        return {"level": level, **super().describe(state, info)}
