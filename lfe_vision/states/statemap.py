"""The state map: states (ellipsoid, action, level, view key) and vectorised classification.

A vector is classified into the state whose ellipsoid contains it with the smallest normalised
distance ``Delta_j = (z - mu_j)^T Sigma_j^-1 (z - mu_j)`` (paper, Section 3.2 step 4), among
the states filed under the vector's own view key (``views.py``: both objects in view, only the
ball with the goal's last-seen side, only the goal with the ball's, or neither with both
sides). A state of a partial view lives in the components that are visible; a state of the
view with nothing in sight is discrete (``Delta = 0`` for every vector of its key). A vector in
no state is "unknown" (-1). Distances are computed per view for all its states at once as one
matrix product: with ``P_j = Sigma_j^-1 = W_j W_j^T``,

    Delta_j(z) = sum_{a<=b} c_ab z_a z_b + sum_a l_a z_a + k,
    c_aa = P_aa, c_ab = 2 P_ab (a < b), l = -2 P_j mu_j, k = mu_j^T P_j mu_j,

so ``Delta = Phi(z) C`` with quadratic features ``Phi = [z_a z_b (a <= b), z, 1]``.

Saved as one JSON file (format ``lfe-state-map``, version ``FORMAT_VERSION``, or
``MEMORY_VERSION`` when some state lives over memory; version 1 files, whose states all see
both objects, still load); floats are written with ``repr`` precision, so
a load gives back exactly the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lfe_vision import fileformat
from lfe_vision.actions import Action
from lfe_vision.errors import ActionError, StateMapError
from lfe_vision.features import N_FEATURES, Features
from lfe_vision.jsonfile import read_json, write_json
from lfe_vision.states.ellipsoid import ConcentrationEllipsoid
from lfe_vision.states.transform import transform, transform_with_memory
from lfe_vision.states.views import (
    KEY_NAMES,
    VIEW_NAMES,
    dims_of_key,
    keys_of,
    parse_key,
    view_of_key,
    views_of,
)

FORMAT = "lfe-state-map"
FORMAT_VERSION = 2
#: The version of a map with states over memory (older readers must refuse it).
MEMORY_VERSION = 3
READ_VERSIONS = (1, 2, 3)
TRANSFORM = "log-size-relative-pos-v1"
UNKNOWN = -1
_CHUNK = 1 << 16


def check_header(
    d: Any, source: str, *, fmt: str, version: int | tuple[int, ...], what: str
) -> None:
    """Raise StateMapError unless ``d`` is a ``fmt`` dict of ``version`` in our transform.

    The shared head of every saved state partition (state maps, kd states):
    ``lfe_vision.fileformat.check_header`` plus the feature transform.
    """
    fileformat.check_header(d, fmt, version, what=what, error=StateMapError, source=source)
    if d.get("transform") != TRANSFORM:
        raise StateMapError(
            f"{source} uses feature transform {d.get('transform')!r}; expected {TRANSFORM!r}"
        )


@dataclass(frozen=True, eq=False)
class State:
    """One state: an ellipsoid in the transformed space, its action, level (S1, S2, ...) and key.

    ``key`` (``views.py``) says which view the state is for; ``mean`` and ``covariance`` live
    in that view's visible components (``dims``): 5, 2, 3 or 0 of them, and with ``memory`` also
    in the memory dimensions of the objects out of view that were seen before.
    """

    mean: np.ndarray
    covariance: np.ndarray
    action: int
    level: int
    boundary: float
    stats: dict[str, Any] = field(default_factory=dict)
    key: int = 0
    memory: bool = False

    def __post_init__(self) -> None:
        m = len(self.dims)
        if self.mean.shape != (m,) or self.covariance.shape != (m, m):
            raise StateMapError(
                f"state for view {KEY_NAMES[self.key]!r} needs a mean of shape ({m},) and a "
                f"covariance of shape ({m}, {m}), got {self.mean.shape} and {self.covariance.shape}"
            )

    @property
    def dims(self) -> tuple[int, ...]:
        """State dimensions the state lives in (``transform_with_memory``'s columns)."""
        return dims_of_key(self.key, self.memory)

    @property
    def view(self) -> int:
        """View kind of the state (``views.VIEW_*``)."""
        return view_of_key(self.key)

    @property
    def ellipsoid(self) -> ConcentrationEllipsoid:
        """The state's ellipsoid as an estimator object (not for the discrete no-view states)."""
        if not self.dims:
            raise StateMapError("a state of the view with nothing in sight has no ellipsoid")
        return ConcentrationEllipsoid.from_params(
            self.mean, self.covariance, boundary=self.boundary
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, State):
            return NotImplemented
        return (
            (self.action, self.level, self.boundary, self.key, self.memory)
            == (other.action, other.level, other.boundary, other.key, other.memory)
            and np.array_equal(self.mean, other.mean)
            and np.array_equal(self.covariance, other.covariance)
        )

    __hash__ = None  # mutable arrays inside

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (``memory`` only for a state over memory)."""
        d = {
            "key": KEY_NAMES[self.key],
            "mean": self.mean.tolist(),
            "covariance": self.covariance.tolist(),
            "action": Action(self.action).name,
            "level": self.level,
            "boundary": self.boundary,
            "stats": self.stats,
        }
        if self.memory:
            d["memory"] = True
        return d

    @classmethod
    def from_dict(cls, d: Any, where: str = "state") -> State:
        """Inverse of ``to_dict`` (version 1 states, without a key, see both objects).

        Every field is checked (StateMapError naming ``where``, the field and the value): a
        known key; mean and covariance finite numbers of the key's shape, the covariance
        symmetric positive definite; a known action; level an int >= 1; boundary a finite
        number > 0; stats an object.
        """
        if not isinstance(d, dict):
            raise StateMapError(f"{where} must be a JSON object, got {d!r}")
        missing = [k for k in ("mean", "covariance", "action", "level", "boundary") if k not in d]
        if missing:
            raise StateMapError(f"{where} lacks field(s) {missing}")
        key_name = d.get("key", "both")
        if not isinstance(key_name, str):
            raise StateMapError(f"{where} key must be a view key name, got {key_name!r}")
        try:
            key = parse_key(key_name)
        except StateMapError as exc:
            raise StateMapError(f"{where} key: {exc}") from None
        memory = d.get("memory", False)
        if not isinstance(memory, bool):
            raise StateMapError(f"{where} memory must be true or false, got {memory!r}")
        m = len(dims_of_key(key, memory))
        for name in ("mean", "covariance"):
            fileformat.check_numbers(d[name], f"{where} {name}", error=StateMapError)
        mean = np.asarray(d["mean"], dtype=np.float64)
        try:
            cov = np.asarray(d["covariance"], dtype=np.float64)
        except ValueError:  # ragged rows
            cov = np.empty(0)
        if m == 0 and cov.size == 0:
            cov = cov.reshape(0, 0)
        if mean.shape != (m,) or cov.shape != (m, m):
            raise StateMapError(
                f"{where} for view {KEY_NAMES[key]!r} has mean of shape {mean.shape} and "
                f"covariance {cov.shape}; expected ({m},) and ({m}, {m})"
            )
        if m and not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12):
            asym = float(np.abs(cov - cov.T).max())
            raise StateMapError(f"{where} covariance is not symmetric (max |C - C^T| = {asym:g})")
        if m and (np.linalg.eigvalsh(cov) <= 0).any():
            raise StateMapError(
                f"{where} covariance is not positive definite (eigenvalues "
                f"{np.linalg.eigvalsh(cov).tolist()})"
            )
        try:
            action = int(Action.parse(d["action"]))
        except (ActionError, TypeError) as exc:
            raise StateMapError(f"{where} action: {exc}") from None
        level = fileformat.check_int(d["level"], f"{where} level", error=StateMapError, minimum=1)
        boundary = d["boundary"]
        fileformat.check_numbers(boundary, f"{where} boundary", error=StateMapError)
        if isinstance(boundary, list) or boundary <= 0:
            raise StateMapError(f"{where} boundary must be a number > 0, got {boundary!r}")
        stats = fileformat.check_object(d.get("stats"), f"{where} stats", error=StateMapError)
        return cls(mean, cov, action, level, float(boundary), dict(stats), key, memory)


class StateMap:
    """An ordered list of states with vectorised classification."""

    def __init__(
        self, states: list[State] | None = None, metadata: dict[str, Any] | None = None
    ) -> None:
        self.states: list[State] = list(states or [])
        self.metadata: dict[str, Any] = dict(metadata or {})
        self._compile()

    def _compile(self) -> None:
        self._bound = np.array([s.boundary for s in self.states], dtype=np.float64)
        self._level = np.array([s.level for s in self.states], dtype=np.int64)
        self._action = np.array([s.action for s in self.states], dtype=np.int64)
        self._key = np.array([s.key for s in self.states], dtype=np.int64)
        self._uses_memory = any(s.memory for s in self.states)
        # Per group of states sharing view and dimensions: their columns of the (N, K) distance
        # matrix and their coefficients.
        groups: dict[tuple[int, tuple[int, ...]], list[int]] = {}
        for j, s in enumerate(self.states):
            groups.setdefault((s.view, s.dims), []).append(j)
        self._groups: list[tuple[int, tuple[int, ...], np.ndarray, np.ndarray, np.ndarray]] = []
        for (view, dims), members in groups.items():
            cols = np.array(members, dtype=np.int64)
            m = len(dims)
            pairs = np.array([(a, b) for a in range(m) for b in range(a, m)], dtype=np.int64)
            coef = np.zeros((len(pairs) + m + 1, len(cols)))
            for c, j in enumerate(cols):
                s = self.states[j]
                if not m:
                    continue  # the discrete no-view states: Delta = 0
                w = s.ellipsoid.whitener_
                prec = w @ w.T
                quad = (
                    np.where(pairs[:, 0] == pairs[:, 1], 1.0, 2.0) * prec[pairs[:, 0], pairs[:, 1]]
                )
                lin = -2.0 * prec @ s.mean
                coef[:, c] = np.concatenate([quad, lin, [s.mean @ prec @ s.mean]])
            self._groups.append((view, dims, cols, pairs.reshape(-1, 2), coef))

    # -------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.states)

    def add(self, states: list[State]) -> None:
        """Append states (a new level)."""
        self.states.extend(states)
        self._compile()

    @property
    def levels(self) -> np.ndarray:
        """Level of each state."""
        return self._level

    @property
    def actions(self) -> np.ndarray:
        """Action of each state."""
        return self._action

    @property
    def boundaries(self) -> np.ndarray:
        """Boundary of each state."""
        return self._bound

    @property
    def uses_memory(self) -> bool:
        """True when some state lives over memory (classify then needs ``memory``)."""
        return self._uses_memory

    @property
    def keys(self) -> np.ndarray:
        """View key of each state (``views.py``)."""
        return self._key

    def deltas(
        self,
        X: np.ndarray,
        ball_side: np.ndarray | None = None,
        goal_side: np.ndarray | None = None,
        *,
        memory: np.ndarray | None = None,
        match_sides: bool = True,
    ) -> np.ndarray:
        """Normalised distances (N, K) of feature vectors (N, 5) to every state.

        NaN where the vector's view key is not the state's (it can never lie inside). Sides
        are the last-seen sides of ball and goal (``Side`` values); they key the partial views
        and count as unknown when not given. ``memory`` (N, 11): the robots' memory columns
        (``lfe_vision.memory``), which states over memory need (without it they hold nothing).
        ``match_sides=False`` gives the distances to every state of the same view kind whatever
        its sides (for the nearest-state default).
        """
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        n, k = len(X), len(self.states)
        out = np.full((n, k), np.nan)
        if not k or not n:
            return out
        Z = transform_with_memory(X, memory) if self._uses_memory else transform(X)
        views = views_of(X)
        keys = keys_of(X, ball_side, goal_side)
        for view, dims, cols, pairs, coef in self._groups:
            rows = np.flatnonzero(views == view)
            if dims:
                rows = rows[np.isfinite(Z[np.ix_(rows, dims)]).all(axis=1)]
            if not len(rows):
                continue
            same = (
                keys[rows][:, None] == self._key[cols][None, :]
                if match_sides
                else np.ones((len(rows), len(cols)), dtype=bool)
            )
            if not dims:
                d = np.zeros((len(rows), len(cols)))
            else:
                d = np.empty((len(rows), len(cols)))
                pa, pb = pairs[:, 0], pairs[:, 1]
                for lo in range(0, len(rows), _CHUNK):
                    z = Z[rows[lo : lo + _CHUNK]][:, list(dims)]
                    phi = np.concatenate([z[:, pa] * z[:, pb], z, np.ones((len(z), 1))], axis=1)
                    # Rounding can leave a distance a hair below zero at the centre; it is >= 0.
                    d[lo : lo + _CHUNK] = np.maximum(phi @ coef, 0.0)
            out[np.ix_(rows, cols)] = np.where(same, d, np.nan)
        return out

    def classify_deltas(self, deltas: np.ndarray, max_level: int | None = None) -> np.ndarray:
        """State index per row (smallest Delta among containing states), UNKNOWN if none."""
        if not len(self.states):
            return np.full(len(deltas), UNKNOWN)
        bound = (
            self._bound
            if max_level is None
            else np.where(self._level <= max_level, self._bound, -1.0)
        )
        masked = np.where(deltas <= bound, deltas, np.inf)  # NaN compares False: outside
        idx = masked.argmin(axis=1)
        return np.where(np.isfinite(masked[np.arange(len(idx)), idx]), idx, UNKNOWN)

    def nearest_deltas(self, deltas: np.ndarray) -> np.ndarray:
        """The state of the vector's own key nearest by ``Delta / boundary``, inside or not.

        UNKNOWN where the map has no state of that key.
        """
        if not len(self.states):
            return np.full(len(deltas), UNKNOWN)
        rel = np.where(np.isfinite(deltas), deltas / np.maximum(self._bound, 1e-12), np.inf)
        idx = rel.argmin(axis=1)
        return np.where(np.isfinite(rel[np.arange(len(idx)), idx]), idx, UNKNOWN)

    def classify(
        self,
        X: np.ndarray,
        max_level: int | None = None,
        *,
        ball_side: np.ndarray | None = None,
        goal_side: np.ndarray | None = None,
        memory: np.ndarray | None = None,
    ) -> np.ndarray:
        """State index per feature vector (N, 5); UNKNOWN (-1) where in no state.

        ``ball_side``/``goal_side``: last-seen sides; ``memory``: memory columns (``deltas``).
        """
        return self.classify_deltas(self.deltas(X, ball_side, goal_side, memory=memory), max_level)

    def action_for(self, features: Features, memory: np.ndarray | None = None) -> Action | None:
        """The action of the state ``features`` (and memory columns (11,)) fall in, or None."""
        s = int(
            self.classify(
                features.vector()[None],
                ball_side=np.array([int(features.ball_side)]),
                goal_side=np.array([int(features.goal_side)]),
                memory=None if memory is None else np.asarray(memory)[None],
            )[0]
        )
        return None if s == UNKNOWN else Action(self.states[s].action)

    def without_memory(self) -> StateMap:
        """The same states with their memory dimensions marginalised out (same order).

        A state over memory becomes the state of its mean and covariance in the feature
        dimensions alone (no memory dimensions left: a discrete state of its view); states
        without memory stay as they are. The nearest-state default uses it where the robot's
        memory lacks what a state needs (an object never seen).
        """
        out = []
        for s in self.states:
            if not s.memory:
                out.append(s)
                continue
            idx = [i for i, d in enumerate(s.dims) if d < N_FEATURES]
            out.append(
                State(
                    s.mean[idx],
                    s.covariance[np.ix_(idx, idx)],
                    s.action,
                    s.level,
                    s.boundary,
                    s.stats,
                    s.key,
                )
            )
        return StateMap(out, self.metadata)

    def view_counts(self) -> dict[str, int]:
        """Number of states per view kind (``both``, ``ball``, ``goal``, ``none``)."""
        return {
            name: int(sum(s.view == v for s in self.states)) for v, name in enumerate(VIEW_NAMES)
        }

    # -------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict with format name and version."""
        return {
            "format": FORMAT,
            "version": MEMORY_VERSION if self.uses_memory else FORMAT_VERSION,
            "transform": TRANSFORM,
            "metadata": self.metadata,
            "states": [s.to_dict() for s in self.states],
        }

    def save(self, path: str | Path) -> Path:
        """Write the map to ``path`` (JSON), atomically."""
        return write_json(path, self.to_dict(), indent=1)

    @classmethod
    def from_dict(cls, d: Any, source: str = "<dict>") -> StateMap:
        """Build a map from ``to_dict`` output, raising StateMapError naming what is wrong.

        The message names ``source`` (the file), the state (``states[i]``), the field and
        the value; see ``State.from_dict`` for the checks.
        """
        check_header(d, source, fmt=FORMAT, version=READ_VERSIONS, what="state map")
        states_in = d.get("states")
        if not isinstance(states_in, list):
            raise StateMapError(f"{source}: states must be a JSON list, got {states_in!r:.80}")
        metadata = fileformat.check_object(
            d.get("metadata"), "metadata", error=StateMapError, source=source
        )
        states = []
        for i, s in enumerate(states_in):
            try:
                states.append(State.from_dict(s, where=f"states[{i}]"))
            except StateMapError as exc:
                raise StateMapError(f"{source}: {exc}") from exc
        return cls(states, metadata)

    @classmethod
    def load(cls, path: str | Path) -> StateMap:
        """Read a map written by ``save``."""
        d = read_json(path, what="state map", error=StateMapError)
        return cls.from_dict(d, source=str(path))
