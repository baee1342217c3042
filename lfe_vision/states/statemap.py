"""The state map: states (ellipsoid, action, level) and vectorised classification.

A vector is classified into the state whose ellipsoid contains it with the smallest normalised
distance ``Delta_j = (z - mu_j)^T Sigma_j^-1 (z - mu_j)`` (paper, Section 3.2 step 4); a vector
in no ellipsoid, or with ball or goal not visible, is "unknown" (-1). Distances are computed for
all states at once as one matrix product: with ``P_j = Sigma_j^-1 = W_j W_j^T``,

    Delta_j(z) = sum_{a<=b} c_ab z_a z_b + sum_a l_a z_a + k,
    c_aa = P_aa, c_ab = 2 P_ab (a < b), l = -2 P_j mu_j, k = mu_j^T P_j mu_j,

so ``Delta = Phi(z) C`` with quadratic features ``Phi = [z_a z_b (a <= b), z, 1]``.

Saved as one JSON file (format ``lfe-state-map``, version ``FORMAT_VERSION``); floats are
written with ``repr`` precision, so a load gives back exactly the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lfe_vision.actions import Action
from lfe_vision.errors import StateMapError
from lfe_vision.features import Features
from lfe_vision.jsonfile import read_json, write_json
from lfe_vision.states.ellipsoid import ConcentrationEllipsoid
from lfe_vision.states.transform import transform

FORMAT = "lfe-state-map"
FORMAT_VERSION = 1
TRANSFORM = "log-size-relative-pos-v1"
UNKNOWN = -1
_CHUNK = 1 << 16


def check_header(d: Any, source: str, *, fmt: str, version: int, what: str) -> None:
    """Raise StateMapError unless ``d`` is a ``fmt`` dict of ``version`` in our transform.

    The shared head of every saved state partition (state maps, kd states).
    """
    if not isinstance(d, dict) or d.get("format") != fmt:
        raise StateMapError(f"{source} is not a {what} (expected format {fmt!r})")
    if d.get("version") != version:
        raise StateMapError(
            f"{source} has {fmt} format version {d.get('version')!r}; this version reads {version}"
        )
    if d.get("transform") != TRANSFORM:
        raise StateMapError(
            f"{source} uses feature transform {d.get('transform')!r}; expected {TRANSFORM!r}"
        )


@dataclass(frozen=True)
class State:
    """One state: an ellipsoid in the transformed space, its action and its level (S1, S2, ...)."""

    mean: np.ndarray
    covariance: np.ndarray
    action: int
    level: int
    boundary: float
    stats: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def ellipsoid(self) -> ConcentrationEllipsoid:
        """The state's ellipsoid as an estimator object."""
        return ConcentrationEllipsoid.from_params(
            self.mean, self.covariance, boundary=self.boundary
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict."""
        return {
            "mean": self.mean.tolist(),
            "covariance": self.covariance.tolist(),
            "action": Action(self.action).name,
            "level": self.level,
            "boundary": self.boundary,
            "stats": self.stats,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> State:
        """Inverse of ``to_dict``."""
        mean = np.asarray(d["mean"], dtype=np.float64)
        cov = np.asarray(d["covariance"], dtype=np.float64)
        if mean.ndim != 1 or cov.shape != (len(mean), len(mean)):
            raise StateMapError(f"state has mean of shape {mean.shape} and covariance {cov.shape}")
        return cls(
            mean,
            cov,
            int(Action.parse(d["action"])),
            int(d["level"]),
            float(d["boundary"]),
            dict(d.get("stats", {})),
        )


class StateMap:
    """An ordered list of states with vectorised classification."""

    def __init__(
        self, states: list[State] | None = None, metadata: dict[str, Any] | None = None
    ) -> None:
        self.states: list[State] = list(states or [])
        self.metadata: dict[str, Any] = dict(metadata or {})
        self._compile()

    def _compile(self) -> None:
        k = len(self.states)
        m = len(self.states[0].mean) if k else 5
        self._m = m
        self._pairs = np.array([(a, b) for a in range(m) for b in range(a, m)])
        self._coef = np.zeros((len(self._pairs) + m + 1, k))
        self._bound = np.array([s.boundary for s in self.states])
        self._level = np.array([s.level for s in self.states], dtype=np.int64)
        self._action = np.array([s.action for s in self.states], dtype=np.int64)
        for j, s in enumerate(self.states):
            w = s.ellipsoid.whitener_
            prec = w @ w.T
            quad = (
                np.where(self._pairs[:, 0] == self._pairs[:, 1], 1.0, 2.0)
                * prec[self._pairs[:, 0], self._pairs[:, 1]]
            )
            lin = -2.0 * prec @ s.mean
            self._coef[:, j] = np.concatenate([quad, lin, [s.mean @ prec @ s.mean]])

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

    def deltas_z(self, Z: np.ndarray) -> np.ndarray:
        """Normalised distances (N, K) of transformed vectors to every state (NaN rows stay NaN)."""
        Z = np.atleast_2d(np.asarray(Z, dtype=np.float64))
        n, k = len(Z), len(self.states)
        out = np.empty((n, k))
        pa, pb = self._pairs[:, 0], self._pairs[:, 1]
        for lo in range(0, n, _CHUNK):
            z = Z[lo : lo + _CHUNK]
            phi = np.concatenate([z[:, pa] * z[:, pb], z, np.ones((len(z), 1))], axis=1)
            # Rounding can leave a distance a hair below zero at the centre; it is >= 0.
            out[lo : lo + _CHUNK] = np.maximum(phi @ self._coef, 0.0)
        return out

    def deltas(self, X: np.ndarray) -> np.ndarray:
        """Normalised distances (N, K) of feature vectors (N, 5) to every state."""
        return self.deltas_z(transform(np.atleast_2d(X)))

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

    def classify(self, X: np.ndarray, max_level: int | None = None) -> np.ndarray:
        """State index per feature vector (N, 5); UNKNOWN (-1) where in no state or not visible."""
        return self.classify_deltas(self.deltas(X), max_level)

    def action_for(self, features: Features) -> Action | None:
        """The action of the state ``features`` falls in, or None when unknown."""
        s = int(self.classify(features.vector()[None])[0])
        return None if s == UNKNOWN else Action(self.states[s].action)

    # -------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict with format name and version."""
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "transform": TRANSFORM,
            "metadata": self.metadata,
            "states": [s.to_dict() for s in self.states],
        }

    def save(self, path: str | Path) -> Path:
        """Write the map to ``path`` (JSON), atomically."""
        return write_json(path, self.to_dict(), indent=1)

    @classmethod
    def from_dict(cls, d: Any, source: str = "<dict>") -> StateMap:
        """Build a map from ``to_dict`` output, raising StateMapError naming what is wrong."""
        check_header(d, source, fmt=FORMAT, version=FORMAT_VERSION, what="state map")
        try:
            states = [State.from_dict(s) for s in d["states"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise StateMapError(f"{source} has a malformed state: {exc!r}") from exc
        return cls(states, d.get("metadata", {}))

    @classmethod
    def load(cls, path: str | Path) -> StateMap:
        """Read a map written by ``save``."""
        d = read_json(path, what="state map", error=StateMapError)
        return cls.from_dict(d, source=str(path))
