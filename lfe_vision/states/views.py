"""View kinds: which objects a feature vector shows, and the key a state is filed under.

The paper's vector already counts partial observation (ball position to +-270 px, the goal's
"poles or ends in image"); a view with only the ball, only the goal, or neither is a state too
(docs/states.md). A state lives in the components its view shows:

==========  ==========================  =========================================
 view        components (``VIEW_DIMS``)  what else keys the state
==========  ==========================  =========================================
 both        x1..x5                       nothing
 ball        x1, x2 (ball)                the side the goal was last seen on
 goal        x3, x4, x5 (goal)            the side the ball was last seen on
 none        nothing (a discrete state)   the last-seen sides of ball and goal
==========  ==========================  =========================================

A side is ``Side.LEFT``, ``Side.RIGHT`` or ``Side.UNKNOWN`` (never seen in this episode), so
there are ``N_KEYS = 1 + 3 + 3 + 9 = 16`` keys. A vector can only lie in states of its own key.

A state *over memory* (``dims_of_key(key, memory=True)``) also lives in the memory dimensions
(``transform.transform_with_memory``) of every object out of view whose side is known, i.e.
that was seen before: a ball-only view keyed by a known goal side adds the goal's memory
(4 dimensions: 6 in all), a goal-only view the ball's (7), the view with nothing in sight the
memory of each object seen (4 or 8). Only a view with nothing in sight and nothing ever seen
stays discrete.
"""

from __future__ import annotations

import numpy as np

from lfe_vision.errors import StateMapError
from lfe_vision.features import Side
from lfe_vision.states.transform import BALL_MEMORY_DIMS, GOAL_MEMORY_DIMS

VIEW_BOTH, VIEW_BALL, VIEW_GOAL, VIEW_NONE = 0, 1, 2, 3
VIEW_NAMES = ("both", "ball", "goal", "none")
#: Feature columns a state of each view lives in.
VIEW_DIMS: tuple[tuple[int, ...], ...] = ((0, 1, 2, 3, 4), (0, 1), (2, 3, 4), ())
N_KEYS = 16
_SIDE_NAMES = {int(Side.LEFT): "left", int(Side.UNKNOWN): "unknown", int(Side.RIGHT): "right"}


def views_of(vectors: np.ndarray) -> np.ndarray:
    """View kind (n,) of feature vectors (n, 5): which objects are visible (not NaN)."""
    x = np.atleast_2d(np.asarray(vectors, dtype=np.float64))
    ball = np.isfinite(x[:, 0:2]).all(axis=1)
    goal = np.isfinite(x[:, 2:5]).all(axis=1)
    return np.select(
        [ball & goal, ball, goal], [VIEW_BOTH, VIEW_BALL, VIEW_GOAL], default=VIEW_NONE
    ).astype(np.int64)


def keys_of(
    vectors: np.ndarray, ball_side: np.ndarray | None = None, goal_side: np.ndarray | None = None
) -> np.ndarray:
    """State key (n,) of feature vectors and the last-seen sides of ball and goal.

    Sides of visible objects do not matter; sides not given count as ``Side.UNKNOWN``.
    """
    view = views_of(vectors)
    n = len(view)
    b = np.zeros(n, np.int64) if ball_side is None else np.broadcast_to(ball_side, n)
    g = np.zeros(n, np.int64) if goal_side is None else np.broadcast_to(goal_side, n)
    b = np.clip(np.asarray(b, dtype=np.int64), -1, 1) + 1
    g = np.clip(np.asarray(g, dtype=np.int64), -1, 1) + 1
    return np.select(
        [view == VIEW_BOTH, view == VIEW_BALL, view == VIEW_GOAL],
        [np.zeros(n, np.int64), 1 + g, 4 + b],
        default=7 + 3 * b + g,
    ).astype(np.int64)


def view_of_key(key: int) -> int:
    """The view kind of a state key."""
    if not 0 <= key < N_KEYS:
        raise StateMapError(f"state key must be in [0, {N_KEYS}), got {key!r}")
    return VIEW_BOTH if key == 0 else VIEW_BALL if key < 4 else VIEW_GOAL if key < 7 else VIEW_NONE


def key_name(key: int) -> str:
    """Readable name of a key, as saved in map files: ``both``, ``ball/goal=left``, ...."""
    view = view_of_key(key)
    if view == VIEW_BOTH:
        return "both"
    if view == VIEW_BALL:
        return f"ball/goal={_SIDE_NAMES[key - 2]}"
    if view == VIEW_GOAL:
        return f"goal/ball={_SIDE_NAMES[key - 5]}"
    b, g = divmod(key - 7, 3)
    return f"none/ball={_SIDE_NAMES[b - 1]},goal={_SIDE_NAMES[g - 1]}"


KEY_NAMES = tuple(key_name(k) for k in range(N_KEYS))
_KEY_OF_NAME = {name: k for k, name in enumerate(KEY_NAMES)}


def parse_key(name: str) -> int:
    """Inverse of ``key_name`` (StateMapError naming the bad value)."""
    if name not in _KEY_OF_NAME:
        raise StateMapError(f"unknown state key {name!r}; expected one of {list(KEY_NAMES)}")
    return _KEY_OF_NAME[name]


def dims_of_key(key: int, memory: bool = False) -> tuple[int, ...]:
    """State dimensions of a state filed under ``key`` (with ``memory``: see the docstring)."""
    view = view_of_key(key)
    dims = VIEW_DIMS[view]
    if not memory or view == VIEW_BOTH:
        return dims
    ball_known, goal_known = sides_known(key)
    if view in (VIEW_GOAL, VIEW_NONE) and ball_known:
        dims = dims + BALL_MEMORY_DIMS
    if view in (VIEW_BALL, VIEW_NONE) and goal_known:
        dims = dims + GOAL_MEMORY_DIMS
    return dims


def sides_known(key: int) -> tuple[bool, bool]:
    """Whether the key says on which side ball and goal were last seen (in view counts)."""
    view = view_of_key(key)
    if view == VIEW_BOTH:
        return True, True
    if view == VIEW_BALL:
        return True, key - 2 != int(Side.UNKNOWN)
    if view == VIEW_GOAL:
        return key - 5 != int(Side.UNKNOWN), True
    b, g = divmod(key - 7, 3)
    return b - 1 != int(Side.UNKNOWN), g - 1 != int(Side.UNKNOWN)
