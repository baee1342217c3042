"""A kd-tree discretisation of the builder's trial data: the paper's "many more states" claim.

The paper's discussion: clustering by kd-trees or k nearest neighbours "do[es] not seem
suitable ... we would have a large number of states". This measures it. Input: the vectors
the ellipsoid builder kept (``StateSpaceBuilder.positives_``: every vector of the
fewest-steps successful trial from each start, outside the states of earlier levels, with the
winning action and the level), so both methods use exactly the same trials and search steps.

The partition lives in the builder's transformed space (``states/transform.py``):

1. Recursively split a node at the median of the dimension with the largest spread (the
   dimensions share one ``SCALE``, so spreads compare directly), as long as both children
   keep at least ``min_leaf`` points; with ``stop_pure`` a node whose points all share one
   action is not split further (a leaf only where the action changes, otherwise the count
   would be just ``n / min_leaf``). So every leaf holds at least ``min_leaf`` points (unless
   the whole data set is smaller) and a mixed-action leaf fewer than ``2 * min_leaf``.
2. Every leaf is a state: its action is the majority action of its points (ties: the lower
   action id), its level the lowest level among the points with that action.
3. A leaf covers its cell of the partition, clipped to the bounding box of all the training
   vectors grown by ``pad * SCALE`` per side (``box="cell"``, the default: the tree divides the
   region the trials explored, as a kd-tree does), or only its own points' bounding box grown
   so (``box="points"``, tighter; the two were within noise of each other on one small build;
   the kd baseline's measured results are in docs/baselines.md and docs/results.md).
   A vector outside its leaf's box (or not seeing ball and goal) is unknown, as a vector
   outside every ellipsoid is for a ``StateMap``, and the controller falls back the same way.

Decision rule (``KdPolicy``, vectorised over many robots like ``control.MapPolicy``, with the
same ``PolicyConfig``): the leaf's action; hysteresis keeps the current leaf while the vector
is still inside its box unless the new leaf has a lower level; short unknown spells hold the
last action; then what ``PolicyConfig.fallback`` says (with ``"map"``, the default, the action
is held: boxes have no distance to pick a nearest leaf by).

Saved as one JSON file, format ``lfe-kd-states`` version ``FORMAT_VERSION`` (floats with
``repr`` precision: a load gives back exactly the same numbers); registered with
``lfe_vision.policies`` so that rendered episodes run it like any other method.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lfe_vision import fileformat
from lfe_vision.actions import N_ACTIONS, Action
from lfe_vision.control import FeatureSource, PolicyConfig, StatePolicy, VectorController
from lfe_vision.errors import ActionError, ConfigError, FeatureError, StateMapError
from lfe_vision.features import N_FEATURES
from lfe_vision.jsonfile import read_json, write_json
from lfe_vision.states.statemap import TRANSFORM, UNKNOWN, check_header
from lfe_vision.states.transform import SCALE, transform

FORMAT = "lfe-kd-states"
FORMAT_VERSION = 1
_LEAF = -1  # ``feature`` of a leaf node
#: What a leaf covers (``KdConfig.box``).
BOXES = ("cell", "points")


@dataclass(frozen=True)
class KdConfig:
    """Hyperparameters of the kd partition (see the module docstring).

    ``min_leaf`` defaults to the builder's ``min_points`` (40): a leaf needs as many vectors as
    an ellipsoid does.
    """

    min_leaf: int = 40
    stop_pure: bool = True
    box: str = "cell"
    pad: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.min_leaf, int) or self.min_leaf < 1:
            raise ConfigError(f"min_leaf must be a positive int, got {self.min_leaf!r}")
        if self.box not in BOXES:
            raise ConfigError(f"box must be one of {BOXES}, got {self.box!r}")
        if not self.pad >= 0.0:
            raise ConfigError(f"pad must be >= 0, got {self.pad!r}")


class KdStates:
    """A fitted kd partition: tree arrays, one state per leaf, vectorised classification.

    Node ``i`` is a leaf when ``feature[i] == -1`` (``leaf[i]`` is then its state index); else
    vectors with ``z[feature[i]] <= threshold[i]`` go to ``left[i]``, the others to
    ``right[i]``. State ``j`` has ``action[j]``, ``level[j]``, ``count[j]`` training points,
    ``purity[j]`` (share with its action) and the box ``lo[j] <= z <= hi[j]``.
    """

    def __init__(
        self,
        *,
        feature: np.ndarray,
        threshold: np.ndarray,
        left: np.ndarray,
        right: np.ndarray,
        leaf: np.ndarray,
        action: np.ndarray,
        level: np.ndarray,
        count: np.ndarray,
        purity: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        metadata: dict[str, Any] | None = None,
    ) -> None:
        self.feature = np.asarray(feature, dtype=np.int64)
        self.threshold = np.asarray(threshold, dtype=np.float64)
        self.left = np.asarray(left, dtype=np.int64)
        self.right = np.asarray(right, dtype=np.int64)
        self.leaf = np.asarray(leaf, dtype=np.int64)
        self.action = np.asarray(action, dtype=np.int64)
        self.level = np.asarray(level, dtype=np.int64)
        self.count = np.asarray(count, dtype=np.int64)
        self.purity = np.asarray(purity, dtype=np.float64)
        self.lo = np.asarray(lo, dtype=np.float64).reshape(-1, N_FEATURES)
        self.hi = np.asarray(hi, dtype=np.float64).reshape(-1, N_FEATURES)
        self.metadata: dict[str, Any] = dict(metadata or {})
        self._check()

    # -------------------------------------------------------------------------------------
    @classmethod
    def _grow(
        cls,
        vectors: np.ndarray,
        actions: np.ndarray,
        levels: np.ndarray | None = None,
        config: KdConfig | None = None,
    ) -> KdStates:
        """Partition feature vectors (n, 5) labelled with actions (n,) (and levels) into leaves."""
        cfg = config or KdConfig()
        x = np.asarray(vectors, dtype=np.float64)
        a = np.asarray(actions, dtype=np.int64)
        lv = np.ones(len(a), np.int64) if levels is None else np.asarray(levels, dtype=np.int64)
        if x.ndim != 2 or x.shape[1] != N_FEATURES or len(x) != len(a) or len(a) != len(lv):
            raise FeatureError(
                f"expected vectors (n, {N_FEATURES}) with n actions and levels, got "
                f"{x.shape}, {a.shape}, {lv.shape}"
            )
        keep = np.isfinite(x).all(axis=1)
        x, a, lv = x[keep], a[keep], lv[keep]
        if not len(x):
            raise FeatureError("no finite vectors to partition")
        if a.min() < 0 or a.max() >= N_ACTIONS:
            raise ActionError(f"actions must be in 0..{N_ACTIONS - 1}, got {a.min()}..{a.max()}")
        z = transform(x)
        nodes: list[list[float]] = []  # [feature, threshold, left, right, leaf]
        leaves: list[tuple[int, int, int, float, np.ndarray, np.ndarray]] = []
        pad = cfg.pad * SCALE
        root = (z.min(axis=0) - pad, z.max(axis=0) + pad)
        stack = [(np.arange(len(z)), cls._new(nodes), root)]
        while stack:
            idx, node, (c_lo, c_hi) = stack.pop()
            split = cls._split(z[idx], a[idx], cfg)
            if split is None:
                act, lev, purity = _majority(a[idx], lv[idx])
                nodes[node][4] = len(leaves)
                zi = z[idx]
                box = (
                    (c_lo, c_hi)
                    if cfg.box == "cell"
                    else (zi.min(axis=0) - pad, zi.max(axis=0) + pad)
                )
                leaves.append((act, lev, len(idx), purity, *box))
                continue
            dim, thr = split
            go_left = z[idx, dim] <= thr
            left, right = cls._new(nodes), cls._new(nodes)
            nodes[node][:4] = [dim, thr, left, right]
            l_hi, r_lo = c_hi.copy(), c_lo.copy()
            l_hi[dim] = r_lo[dim] = thr
            stack.append((idx[~go_left], right, (r_lo, c_hi)))
            stack.append((idx[go_left], left, (c_lo, l_hi)))
        arr = list(zip(*nodes, strict=True))
        act, lev, cnt, pur, lo, hi = (list(c) for c in zip(*leaves, strict=True))
        return cls(
            feature=arr[0],
            threshold=arr[1],
            left=arr[2],
            right=arr[3],
            leaf=arr[4],
            action=act,
            level=lev,
            count=cnt,
            purity=pur,
            lo=np.array(lo),
            hi=np.array(hi),
            metadata={"kd": asdict(cfg), "points": int(len(z))},
        )

    @staticmethod
    def _new(nodes: list[list[float]]) -> int:
        nodes.append([_LEAF, 0.0, -1, -1, -1])
        return len(nodes) - 1

    @staticmethod
    def _split(z: np.ndarray, a: np.ndarray, cfg: KdConfig) -> tuple[int, float] | None:
        """(dimension, threshold) of the median split, or None when the node is a leaf."""
        n, k = len(z), cfg.min_leaf
        if n < 2 * k or (cfg.stop_pure and (a == a[0]).all()):
            return None
        for dim in np.argsort(-(z.max(axis=0) - z.min(axis=0)), kind="stable"):
            col = np.sort(z[:, dim])
            # Split positions j (left = the j smallest) with both sides >= k and a gap there;
            # take the one closest to the median.
            j = np.arange(k, n - k + 1)
            j = j[col[j - 1] < col[j]]
            if len(j):
                best = int(j[np.argmin(np.abs(j - n / 2))])
                return int(dim), float(0.5 * (col[best - 1] + col[best]))
        return None

    # -------------------------------------------------------------------------------------
    def __len__(self) -> int:
        """Number of states (leaves)."""
        return len(self.action)

    @property
    def n_nodes(self) -> int:
        """Number of tree nodes (inner and leaves)."""
        return len(self.feature)

    def leaf_of_z(self, Z: np.ndarray) -> np.ndarray:
        """Leaf (state index) whose cell holds each transformed vector (no box test; NaN: -1)."""
        Z = np.atleast_2d(np.asarray(Z, dtype=np.float64))
        node = np.zeros(len(Z), dtype=np.int64)
        ok = np.isfinite(Z).all(axis=1)
        inner = ok & (self.feature[node] != _LEAF)
        while inner.any():
            rows = np.flatnonzero(inner)
            nd = node[rows]
            go_left = Z[rows, self.feature[nd]] <= self.threshold[nd]
            node[rows] = np.where(go_left, self.left[nd], self.right[nd])
            inner[rows] = self.feature[node[rows]] != _LEAF
        return np.where(ok, self.leaf[node], UNKNOWN)

    def in_box_z(self, Z: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Whether each transformed vector lies inside the box of the given state (-1: False)."""
        Z = np.atleast_2d(np.asarray(Z, dtype=np.float64))
        s = np.maximum(states, 0)
        inside = ((Z >= self.lo[s]) & (Z <= self.hi[s])).all(axis=1)  # NaN compares False
        return inside & (states >= 0)

    def classify_z(self, Z: np.ndarray) -> np.ndarray:
        """State per transformed vector: its leaf when inside the leaf's box, else UNKNOWN."""
        leaf = self.leaf_of_z(Z)
        return np.where(self.in_box_z(Z, leaf), leaf, UNKNOWN)

    def classify(self, X: np.ndarray) -> np.ndarray:
        """State index per feature vector (N, 5); UNKNOWN (-1) outside or not visible."""
        return self.classify_z(transform(np.atleast_2d(X)))

    # -------------------------------------------------------------------------------------
    def _check(self, source: str = "<kd states>") -> None:
        n, k = len(self.feature), len(self.action)
        for name in ("threshold", "left", "right", "leaf"):
            if getattr(self, name).shape != (n,):
                raise StateMapError(
                    f"{source}: node array {name!r} has {getattr(self, name).shape}"
                )
        for name in ("level", "count", "purity"):
            if getattr(self, name).shape != (k,):
                raise StateMapError(
                    f"{source}: leaf array {name!r} has {getattr(self, name).shape}"
                )
        if self.lo.shape != (k, N_FEATURES) or self.hi.shape != (k, N_FEATURES):
            raise StateMapError(f"{source}: boxes have shapes {self.lo.shape}, {self.hi.shape}")
        if n == 0 or k == 0:
            raise StateMapError(f"{source}: a kd partition needs at least one node and one leaf")
        inner = self.feature != _LEAF
        if ((self.feature < _LEAF) | (self.feature >= N_FEATURES)).any():
            raise StateMapError(f"{source}: split features must be -1 (leaf) or 0..4")
        kids = np.r_[self.left[inner], self.right[inner]]
        if len(kids) and (kids.min() < 1 or kids.max() >= n or len(np.unique(kids)) != len(kids)):
            raise StateMapError(f"{source}: child indices are not a tree over {n} nodes")
        if inner.sum() * 2 != n - 1:
            raise StateMapError(f"{source}: {inner.sum()} inner nodes cannot hold {n} nodes")
        leaves = np.sort(self.leaf[~inner])
        if not np.array_equal(leaves, np.arange(k)):
            raise StateMapError(f"{source}: leaves do not number the {k} states 0..{k - 1}")
        if self.action.min() < 0 or self.action.max() >= N_ACTIONS:
            raise StateMapError(f"{source}: leaf actions must be 0..{N_ACTIONS - 1}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict with format name and version."""
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "transform": TRANSFORM,
            "metadata": self.metadata,
            "nodes": {
                "feature": self.feature.tolist(),
                "threshold": self.threshold.tolist(),
                "left": self.left.tolist(),
                "right": self.right.tolist(),
                "leaf": self.leaf.tolist(),
            },
            "states": {
                "action": [Action(int(a)).name for a in self.action],
                "level": self.level.tolist(),
                "count": self.count.tolist(),
                "purity": self.purity.tolist(),
                "lo": self.lo.tolist(),
                "hi": self.hi.tolist(),
            },
        }

    @classmethod
    def from_dict(cls, d: Any, source: str = "<dict>") -> KdStates:
        """Inverse of ``to_dict``, raising StateMapError naming what is wrong."""
        check_header(d, source, fmt=FORMAT, version=FORMAT_VERSION, what="kd state file")
        for part, names in (
            ("nodes", ("feature", "threshold", "left", "right", "leaf")),
            ("states", ("level", "count", "purity", "lo", "hi")),
        ):
            sub = d.get(part)
            if not isinstance(sub, dict):
                raise StateMapError(f"{source}: {part} must be a JSON object, got {sub!r:.80}")
            for name in names:
                if name not in sub:
                    raise StateMapError(f"{source}: {part}.{name} is missing")
                fileformat.check_numbers(
                    sub[name], f"{part}.{name}", error=StateMapError, source=source
                )
        for part, name in (
            ("nodes", "feature"),
            ("nodes", "left"),
            ("nodes", "right"),
            ("nodes", "leaf"),
            ("states", "level"),
            ("states", "count"),
        ):
            bad = [v for v in d[part][name] if not isinstance(v, int)]
            if bad:
                raise StateMapError(f"{source}: {part}.{name} holds {bad[0]!r}, not an int")
        if any(v < 1 for v in d["states"]["level"]):
            raise StateMapError(
                f"{source}: states.level holds {min(d['states']['level'])!r}; levels are >= 1"
            )
        fileformat.check_object(d.get("metadata"), "metadata", error=StateMapError, source=source)
        try:
            nodes, states = d["nodes"], d["states"]
            obj = cls.__new__(cls)
            obj.feature = np.asarray(nodes["feature"], dtype=np.int64)
            obj.threshold = np.asarray(nodes["threshold"], dtype=np.float64)
            obj.left = np.asarray(nodes["left"], dtype=np.int64)
            obj.right = np.asarray(nodes["right"], dtype=np.int64)
            obj.leaf = np.asarray(nodes["leaf"], dtype=np.int64)
            try:
                obj.action = np.array([int(Action.parse(a)) for a in states["action"]], np.int64)
            except ActionError as exc:
                raise StateMapError(f"{source}: states.action: {exc}") from None
            obj.level = np.asarray(states["level"], dtype=np.int64)
            obj.count = np.asarray(states["count"], dtype=np.int64)
            obj.purity = np.asarray(states["purity"], dtype=np.float64)
            obj.lo = np.asarray(states["lo"], dtype=np.float64)
            obj.hi = np.asarray(states["hi"], dtype=np.float64)
            obj.metadata = dict(d.get("metadata", {}))
        except (KeyError, TypeError, ValueError) as exc:
            raise StateMapError(f"{source} has a malformed kd partition: {exc!r}") from exc
        if obj.lo.ndim != 2 or obj.hi.ndim != 2:
            raise StateMapError(f"{source}: boxes have shapes {obj.lo.shape}, {obj.hi.shape}")
        obj._check(source)
        return obj

    def save(self, path: str | Path) -> Path:
        """Write the partition to ``path`` (JSON), atomically."""
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> KdStates:
        """Read a partition written by ``save``."""
        d = read_json(path, what="kd state file", error=StateMapError)
        return cls.from_dict(d, source=str(path))


def _majority(a: np.ndarray, lv: np.ndarray) -> tuple[int, int, float]:
    """Majority action (ties: lowest id), the lowest level among its points, its share."""
    counts = np.bincount(a, minlength=N_ACTIONS)
    act = int(np.argmax(counts))
    return act, int(lv[a == act].min()), float(counts[act] / len(a))


class KdPolicy(StatePolicy):
    """The decision rule over kd states for ``n`` robots at once (see the module docstring)."""

    def __init__(self, states: KdStates, config: PolicyConfig | None = None) -> None:
        self.states = states
        super().__init__(config)

    def _choose(
        self,
        vectors: np.ndarray,
        ball_side: np.ndarray,
        goal_side: np.ndarray,
        memory: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        ks = self.states
        z = transform(vectors)
        state = ks.classify_z(z)
        if self.config.hysteresis:
            cur = self.state
            still = ks.in_box_z(z, cur)
            lower = (state >= 0) & (cur >= 0) & (ks.level[state] < ks.level[np.maximum(cur, 0)])
            state = np.where(still & ~lower, cur, state)
        return state, ks.action[np.maximum(state, 0)]


class KdController(VectorController):
    """One robot in closed loop on kd states: ``act(frame) -> (action, info)``."""

    def __init__(
        self, states: KdStates, perception: FeatureSource, *, config: PolicyConfig | None = None
    ) -> None:
        super().__init__(KdPolicy(states, config), perception)

    @property
    def policy(self) -> KdPolicy:
        """The decision rule (a ``KdPolicy``)."""
        return self.rule

    def describe(self, state: int, info: dict[str, np.ndarray]) -> dict[str, Any]:
        """Level of the leaf's vectors, and why the action was chosen."""
        level = None if state < 0 else int(self.rule.states.level[state])
        return {"level": level, **super().describe(state, info)}


def controller_factory(d: dict, perception: Any, policy: dict | None) -> KdController:
    """The frame controller of a saved kd partition (``lfe_vision.policies.FORMATS``)."""
    cfg = PolicyConfig(**policy) if policy else None
    return KdController(KdStates.from_dict(d), perception, config=cfg)


def rule_factory(d: dict, policy: dict | None) -> KdPolicy:
    """The vectorised decision rule of a saved kd partition (``lfe_vision.policies.FORMATS``)."""
    return KdPolicy(KdStates.from_dict(d), PolicyConfig(**policy) if policy else None)


class KdLearner:
    """Grows kd-tree leaves from labelled feature vectors; scikit-learn estimator shape.

    ``KdLearner(config).fit(vectors, actions, levels)`` sets ``states_``, the ``KdStates``
    (as ``StateSpaceBuilder.fit`` sets ``state_map_``).
    """

    def __init__(self, config: KdConfig | None = None) -> None:
        self.config = config or KdConfig()

    def fit(
        self, vectors: np.ndarray, actions: np.ndarray, levels: np.ndarray | None = None
    ) -> KdLearner:
        """Partition vectors (n, 5) labelled with actions (n,) (and levels) into ``states_``."""
        self.states_ = KdStates._grow(vectors, actions, levels, self.config)
        return self
