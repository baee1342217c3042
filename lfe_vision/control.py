"""Closed-loop control from a state map: frame -> perception -> (Kalman) -> state -> action.

``MapPolicy`` is the decision rule, vectorised over many robots so that fast evaluation on
ground-truth features and the single-robot ``Controller`` on frames share one implementation:

1. Classify the vector into a state: the smallest ``Delta`` among the ellipsoids of its view
   key that contain it (``states/views.py``: both objects in view, only the ball, only the
   goal, or neither, with the last-seen sides of what is out of view).
2. Hysteresis: the robot stays in its current state while the vector is still inside that
   state's ellipsoid, unless the vector lies in any state of a *lower* level (closer to the
   goal; the target zone the state was built to reach): progress towards the goal is always
   taken, sideways switches (e.g. between turning left and turning right under the motor lag)
   are not. An action is the same command held while the state stays the same, as in the
   paper.
3. In no state (``PolicyConfig.fallback``):

   - ``"map"`` (the default, the learned method with no rule of ours): for up to
     ``hold_unknown`` periods the robot keeps the action it has (the paper's action: a command
     held until the state changes); after that, and in the first period of an episode, it
     takes the action of the *nearest* state of the same view key (smallest
     ``Delta / boundary``), or with no state of that key, of the nearest state of the same view
     kind whatever its sides; where the robot's memory lacks what the states over memory need
     (an object never seen), of the nearest by their feature dimensions alone
     (``StateMap.without_memory``). With no state of that view kind it keeps its action, or at the
     start of an episode takes the action of the map's first state. Everything it does comes
     from the map: these periods count as ``hold`` (map-derived), never as ``fallback``.
     With ``hold_nearest_unseen`` (off by default), where the view key has an object never
     seen in the episode (few trials start there, so the nearest is mostly a state of either
     side's key), the nearest state's action, once taken, is kept while the view key stays
     the same, as a state's action is kept while the state does. Without it the nearest is
     taken again every period, and with only the goal in view the nearest can flip between a
     state that spins one way and one that spins the other as the goal crosses the image: the
     robot rocks, keeping the goal in view, until the episode ends (docs/notes.md).
   - ``"line_up"`` and ``"arc_to_ball"``: *ablations*, hand-written rules about where ball and
     goal are. After the hold: ball not visible -> spin towards the side it was last seen on;
     ball visible but goal not -> spin towards the goal's last-seen side (a side never seen,
     ``Side.UNKNOWN``, counts as right, as everywhere: ``features.is_right``); both visible ->
     ``line_up`` arcs away from the goal's side of the ball (``FS`` when the goal appears left
     of the ball, ``SF`` when right), ``arc_to_ball`` arcs towards the side the ball is on. A
     rule's action is held for ``fallback_hold`` periods; these periods count as ``fallback``.

``info["reason"]`` says, per robot and period, which of ``REASONS`` chose the action.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np

from lfe_vision.actions import Action
from lfe_vision.errors import ConfigError, check_keys
from lfe_vision.features import Features, is_right
from lfe_vision.memory import MemoryTracker
from lfe_vision.states.statemap import UNKNOWN, StateMap
from lfe_vision.states.views import N_KEYS, keys_of, sides_known

#: What acts in no state (module docstring, rule 3): the map itself, or a named rule (ablation).
FALLBACKS = ("map", "line_up", "arc_to_ball")
#: The hand-written rules among ``FALLBACKS`` (ablations only).
RULES = ("line_up", "arc_to_ball")

#: View keys with an object out of view that was never seen in the episode (``Side.UNKNOWN``).
UNSEEN_KEYS = np.array([not all(sides_known(k)) for k in range(N_KEYS)])

#: Why an action was chosen (``info["reason"]``).
REASON_STATE, REASON_HOLD, REASON_FALLBACK = 0, 1, 2
REASONS = ("state", "hold", "fallback")


@dataclass(frozen=True)
class PolicyConfig:
    """Decision-rule settings (see the module docstring)."""

    hysteresis: bool = True
    hold_unknown: int = 4
    fallback_hold: int = 8
    fallback: str = "map"
    hold_nearest_unseen: bool = False

    def __post_init__(self) -> None:
        if self.fallback not in FALLBACKS:
            raise ConfigError(f"fallback must be one of {FALLBACKS}, got {self.fallback!r}")
        for name in ("hysteresis", "hold_nearest_unseen"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{name} must be true or false, got {getattr(self, name)!r}")
        for name in ("hold_unknown", "fallback_hold"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise ConfigError(f"{name} must be an int >= 0, got {v!r}")

    @property
    def uses_rule(self) -> bool:
        """True when a hand-written rule acts in no state (an ablation, not the method)."""
        return self.fallback in RULES

    def to_dict(self) -> dict[str, Any]:
        """The fields as a JSON-friendly dict (what a map file records)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Any, source: str = "policy config") -> PolicyConfig:
        """Fields from a dict, with a ConfigError naming unknown or bad ones."""
        if not isinstance(d, dict):
            raise ConfigError(f"{source} must be a JSON object of PolicyConfig fields, got {d!r}")
        check_keys(d, cls.__dataclass_fields__, what="PolicyConfig", source=source)
        return cls(**d)


def map_policy_config(
    metadata: dict[str, Any], override: dict[str, Any] | PolicyConfig | None = None
) -> tuple[PolicyConfig, str]:
    """The ``PolicyConfig`` a saved map drives with, and where it came from.

    ``override`` (the caller's fields) wins and says so (``"override"``); else the config the
    map was built and verified with (``metadata["policy_config"]``, ``"map"``); else the
    defaults (``"default"``, e.g. an empty map or one written before maps recorded it).
    """
    if isinstance(override, PolicyConfig):
        return override, "override"
    if override:
        return PolicyConfig.from_dict(override, "policy override"), "override"
    recorded = metadata.get("policy_config") if isinstance(metadata, dict) else None
    if recorded:
        return PolicyConfig.from_dict(recorded, "the map's policy_config"), "map"
    return PolicyConfig(), "default"


class StatePolicy(ABC):
    """What every state-based decision rule shares, for ``n`` robots at once.

    Per-robot memory, holding an action through short unknown spells, and what acts in no
    state (module docstring, rule 3).

    Subclasses say which state each vector is in (hysteresis included) and its action:
    ``_choose(vectors, ball_side, goal_side, memory) -> (state, state_action)``, both (n,),
    state -1 when unknown (``memory``: the robots' memory columns, ``lfe_vision.memory``, or
    None); and, for ``fallback="map"``, ``_nearest(rows) -> (state, action)`` of the
    nearest state for the rows of the last ``_choose`` (state -1 where there is none).
    """

    def __init__(self, config: PolicyConfig | None = None) -> None:
        self.config = config or PolicyConfig()
        self.reset(1)

    def reset(self, n: int) -> None:
        """Forget everything (new episodes for ``n`` robots)."""
        self.state = np.full(n, UNKNOWN, dtype=np.int64)
        self.action = np.full(n, int(Action.SS), dtype=np.int64)
        self.started = np.zeros(n, dtype=bool)  # has acted since the episode began
        self.unknown_for = np.zeros(n, dtype=np.int64)
        self.fallback_for = np.zeros(n, dtype=np.int64)
        self.borrowed_key = np.full(n, -1, dtype=np.int64)  # key of a held nearest (unseen)

    @abstractmethod
    def _choose(
        self,
        vectors: np.ndarray,
        ball_side: np.ndarray,
        goal_side: np.ndarray,
        memory: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(state, state_action) per vector, both (n,); state -1 where no state holds it."""

    def _nearest(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.full(len(rows), UNKNOWN), np.zeros(len(rows), dtype=np.int64)

    def _default_action(self) -> int:
        """The map's own action when nothing else applies (the first state's)."""
        return int(Action.SS)

    def act(
        self,
        vectors: np.ndarray,
        ball_side: np.ndarray,
        goal_side: np.ndarray,
        memory: np.ndarray | None = None,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Actions (n,) for feature vectors (n, 5), last-seen sides (n,) and memory (n, 11)."""
        cfg = self.config
        vectors = np.atleast_2d(vectors)
        ball_side, goal_side = np.asarray(ball_side), np.asarray(goal_side)
        state, state_action = self._choose(vectors, ball_side, goal_side, memory)
        known = state >= 0
        actions = np.where(known, state_action, self.action)
        reason = np.full(len(vectors), REASON_STATE)
        self.unknown_for = np.where(known, 0, self.unknown_for + 1)
        if cfg.fallback == "map":
            # Keep the action held for a short spell; then the nearest state of the same key.
            hold = ~known & self.started & (self.unknown_for <= cfg.hold_unknown)
            near = np.flatnonzero(~known & ~hold)
            borrowed = np.full(len(vectors), -1, dtype=np.int64)
            if len(near):
                nstate, naction = self._nearest(near)
                has = nstate >= 0
                if cfg.hold_nearest_unseen:
                    key = keys_of(vectors[near], ball_side[near], goal_side[near])
                    borrowed[near] = np.where(has & UNSEEN_KEYS[key], key, -1)
                    held = (borrowed[near] >= 0) & (self.borrowed_key[near] == borrowed[near])
                    naction = np.where(held, self.action[near], naction)
                actions[near[has]] = naction[has]
                fresh = near[~has & ~self.started[near]]
                actions[fresh] = self._default_action()
            reason[~known] = REASON_HOLD
            self.state = np.where(known, state, np.where(hold, self.state, UNKNOWN))
            self.borrowed_key = borrowed
        else:
            hold = ~known & (self.state >= 0) & (self.unknown_for <= cfg.hold_unknown)
            reason[hold] = REASON_HOLD
            fall = ~known & ~hold
            keep_fb = fall & (self.fallback_for > 0) & (self.fallback_for < cfg.fallback_hold)
            fresh = fall & ~keep_fb
            if fresh.any():
                actions[fresh] = fallback_actions(
                    vectors[fresh], ball_side[fresh], goal_side[fresh], cfg.fallback
                )
            actions[keep_fb] = self.action[keep_fb]
            reason[fall] = REASON_FALLBACK
            self.fallback_for = np.where(fall, self.fallback_for + 1, 0)
            self.fallback_for[fresh] = 1
            # Remember the state only while it is known or held.
            self.state = np.where(known, state, np.where(hold, self.state, UNKNOWN))
        self.started[:] = True
        self.action = actions.astype(np.int64)
        return self.action.copy(), {"state": np.where(known, state, UNKNOWN), "reason": reason}


class MapPolicy(StatePolicy):
    """The decision rule of a state map for ``n`` robots at once (module docstring, rules 1-2)."""

    def __init__(self, state_map: StateMap, config: PolicyConfig | None = None) -> None:
        """``config`` None: the config the map records (``map_policy_config``)."""
        self.state_map = state_map
        self._deltas = np.empty((0, len(state_map)))
        self._memory: np.ndarray | None = None
        self._marginal: StateMap | None = None  # state_map.without_memory(), made when needed
        if config is None:
            config, _ = map_policy_config(state_map.metadata)
        super().__init__(config)

    def _default_action(self) -> int:
        sm = self.state_map
        return int(sm.actions[np.argmin(sm.levels)]) if len(sm) else int(Action.SS)

    def _nearest(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sm = self.state_map
        if not len(sm):
            return super()._nearest(rows)
        state = sm.nearest_deltas(self._deltas[rows])
        none = np.flatnonzero(state < 0)
        if len(none):  # no state of that key: the same view kind, whatever its sides
            r = rows[none]
            mem = None if self._memory is None else self._memory[r]
            d = sm.deltas(self._vectors[r], memory=mem, match_sides=False)
            state[none] = sm.nearest_deltas(d)
        none = np.flatnonzero(state < 0)
        if len(none) and sm.uses_memory:  # what the memory lacks: the states' feature part
            if self._marginal is None:
                self._marginal = sm.without_memory()
            d = self._marginal.deltas(self._vectors[rows[none]], match_sides=False)
            state[none] = self._marginal.nearest_deltas(d)
        return state, sm.actions[np.maximum(state, 0)]

    def _choose(
        self,
        vectors: np.ndarray,
        ball_side: np.ndarray,
        goal_side: np.ndarray,
        memory: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        sm = self.state_map
        n = len(vectors)
        if not len(sm):
            return np.full(n, UNKNOWN, dtype=np.int64), np.zeros(n, dtype=np.int64)
        deltas = sm.deltas(vectors, ball_side, goal_side, memory=memory)
        self._deltas, self._vectors, self._memory = deltas, vectors, memory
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
    """A hand-written rule's actions for unknown views (module docstring, rule 3), vectorised.

    An ablation only: the learned method (``fallback="map"``) never calls it.
    """
    if rule not in RULES:
        raise ConfigError(f"rule must be one of {RULES}, got {rule!r}")
    ball_vis = np.isfinite(vectors[:, 1])
    goal_vis = np.isfinite(vectors[:, 3])
    left_spin, right_spin = int(Action.BF), int(Action.FB)
    out = np.where(is_right(ball_side), right_spin, left_spin)  # UNKNOWN counts as right
    goal_spin = np.where(is_right(goal_side), right_spin, left_spin)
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
    ``MapPolicy`` (``reset(n)``, ``act(vectors, ball_side, goal_side, memory) -> (actions,
    info)`` with ``info["state"]``); subclasses add what they know about a state in
    ``describe``. The controller keeps the robot's ``MemoryTracker`` (what it measured and the
    commands it sent since), fed from the perceived features exactly as the simulator's exact
    features feed ``Memory`` in the fast evaluation.
    """

    def __init__(self, rule: Any, perception: FeatureSource) -> None:
        self.rule = rule
        self.perception = perception
        self.memory = MemoryTracker()
        self.reset()

    def reset(self) -> None:
        """Start a new episode."""
        self.rule.reset(1)
        self.memory.reset()
        if hasattr(self.perception, "reset"):
            self.perception.reset()

    def describe(self, state: int, info: dict[str, np.ndarray]) -> dict[str, Any]:
        """Extra ``info`` entries for the chosen state (``info`` is the rule's, for one robot)."""
        return {"reason": REASONS[int(info["reason"][0])]}

    def act_features(self, features: Features) -> tuple[Action, dict[str, Any]]:
        """The action for already-extracted features (the memory is updated with both)."""
        memory = self.memory.update(features)
        actions, info = self.rule.act(
            features.vector()[None],
            np.array([int(features.ball_side)]),
            np.array([int(features.goal_side)]),
            memory[None],
        )
        self.memory.acted(int(actions[0]))
        state = int(info["state"][0])
        return Action(int(actions[0])), {
            "features": features,
            "memory": memory,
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
