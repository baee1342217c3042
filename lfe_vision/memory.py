"""What a robot remembers of ball and goal after they leave the view: its camera and commands only.

The paper's robot knows no camera parameters, sizes or kinematics, so it cannot dead-reckon
where an object went. What it can know is what it last measured and what it has done since.
``Memory`` keeps, for ``n`` robots at once and per object (ball, goal):

=====  ====================  ===================  =============================================
 col   name                  bounds               meaning
=====  ====================  ===================  =============================================
 0     ball_last_size        [0, 1024] px         x1 when the ball was last in view
 1     ball_last_pos         [-1024, 1024] px     x2 when the ball was last in view
 2     ball_since            [0, SINCE_CAP]       control periods since the ball was in view
 3     ball_turn             [-2 cap, 2 cap]      sum of (right - left) wheel commands since
 4     ball_drive            [-2 cap, 2 cap]      sum of (left + right) wheel commands since
 5     goal_last_size        [0, 480] px          x3 when the goal was last in view
 6     goal_last_pos         [-256, 256] px       x4 when the goal was last in view
 7     goal_last_orient      [-1, 1]              x5 when the goal was last in view
 8     goal_since            [0, SINCE_CAP]       control periods since the goal was in view
 9     goal_turn             [-2 cap, 2 cap]      as ``ball_turn``, since the goal was in view
 10    goal_drive            [-2 cap, 2 cap]      as ``ball_drive``, since the goal was in view
=====  ====================  ===================  =============================================

Wheel commands are +1 forward, 0 stop, -1 back (``Action.wheels``); ``turn`` grows while the
robot turns left (counter-clockwise), ``drive`` while it moves forward. They are sums of the
robot's own commands, in command-periods, not distances: nothing here knows a wheel radius.
While an object is in view its ``since``, ``turn`` and ``drive`` are 0 and its ``last`` values
are the current ones. Before an object is first seen its ``last`` values are NaN and the
counters run from the episode start. Counters stop at ``SINCE_CAP`` periods (``2 * SINCE_CAP``
command units).

Order within a control period: ``update(vectors)`` with what the camera shows, the decision
(``columns()`` is what the robot knows then), then ``acted(actions)`` with the command sent.
The same class serves the simulator's exact features, ``Perception`` on rendered frames (via
``MemoryTracker``, one robot over ``Features`` records) and the learners' observations.

A start the robot reached by driving from an earlier view (the builder's ``spun`` and
``detour`` starts) carries what it remembers then as ``seen_memory`` (the 11 columns) next to
``seen_sides``; ``Memory(n, seen=placements)`` starts from those.

The learners' observation with memory (``encode_with_memory``) is the 9 columns of
``features.encode`` followed by these 11, 20 in all (``OBS_MEMORY_COLUMNS``); the memoryless
observation stays as it is.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lfe_vision.actions import WHEEL_COMMANDS, Action
from lfe_vision.errors import FeatureError
from lfe_vision.features import (
    BALL_SLICE,
    FILL_VALUE,
    GOAL_SLICE,
    N_FEATURES,
    OBS_COLUMNS,
    OBS_HIGH,
    OBS_LOW,
    Features,
    SideMemory,
    encode,
)

MEMORY_COLUMNS: tuple[str, ...] = (
    "ball_last_size",
    "ball_last_pos",
    "ball_since",
    "ball_turn",
    "ball_drive",
    "goal_last_size",
    "goal_last_pos",
    "goal_last_orient",
    "goal_since",
    "goal_turn",
    "goal_drive",
)
N_MEMORY = len(MEMORY_COLUMNS)
#: Longest count kept, in control periods (30 s at the default 33 ms).
SINCE_CAP = 900
#: Columns of each object's last-seen features, and of its since / turn / drive counters.
LAST_COLUMNS = ((0, 1), (5, 6, 7))
COUNTER_COLUMNS = ((2, 3, 4), (8, 9, 10))
#: Feature columns (x1..x5) of each object.
_FEATURE_COLUMNS = (tuple(range(N_FEATURES))[BALL_SLICE], tuple(range(N_FEATURES))[GOAL_SLICE])
MEMORY_LOW = np.array(
    [0, -1024, 0, -2 * SINCE_CAP, -2 * SINCE_CAP, 0, -256, -1, 0, -2 * SINCE_CAP, -2 * SINCE_CAP],
    dtype=np.float64,
)
MEMORY_HIGH = np.array(
    [1024, 1024, SINCE_CAP, 2 * SINCE_CAP, 2 * SINCE_CAP, 480, 256, 1, SINCE_CAP]
    + [2 * SINCE_CAP, 2 * SINCE_CAP],
    dtype=np.float64,
)
# (turn, drive) per action: turn = right - left, drive = left + right.
_TURN_DRIVE = np.array(
    [[right - left, left + right] for left, right in np.asarray(WHEEL_COMMANDS)], dtype=np.float64
)


class Memory(SideMemory):
    """Per-object memory of ``n`` robots (module docstring); also the last-seen sides.

    ``ball``/``goal`` are the sides, as in ``SideMemory``; ``last`` (n, 5) holds the features
    each object last showed (NaN before it was seen), ``counters`` (n, 2, 3) per object
    ``since``, ``turn``, ``drive``. ``seen``: per robot a ``Placement`` (its ``seen_sides`` and
    ``seen_memory``), a sides pair, or None.
    """

    def __init__(self, n: int = 1, seen: Sequence[object] | None = None) -> None:
        self.last = np.full((n, N_FEATURES), np.nan)
        self.counters = np.zeros((n, 2, 3))
        super().__init__(n, seen)

    def _set_seen(self, rows: np.ndarray, seen: Sequence[object] | None) -> None:
        super()._set_seen(rows, seen)
        for i, item in zip(rows, seen or [], strict=False):
            cols = getattr(item, "seen_memory", None)
            if cols is not None:
                self.set_columns(np.asarray(cols, dtype=np.float64)[None], np.array([i]))

    def reset(self, rows: np.ndarray | slice | None = None, seen: Sequence[object] | None = None):
        """Forget ``rows`` (default all): a new episode, optionally starting from ``seen``."""
        rows = slice(None) if rows is None else rows
        self.last[rows] = np.nan
        self.counters[rows] = 0.0
        super().reset(rows, seen)

    def update(self, vectors: np.ndarray, rows: np.ndarray | slice | None = None) -> None:
        """What the camera shows now (n or len(rows), 5): visible objects are remembered."""
        rows = np.arange(len(self.ball))[slice(None) if rows is None else rows]
        vectors = _rows_of(np.asarray(vectors, dtype=np.float64), rows, len(self.ball), N_FEATURES)
        super().update(vectors, rows)
        for obj, cols in enumerate(_FEATURE_COLUMNS):
            vis = np.isfinite(vectors[:, list(cols)]).all(axis=1)
            r = rows[vis]
            self.last[np.ix_(r, cols)] = vectors[vis][:, list(cols)]
            self.counters[r, obj] = 0.0

    def acted(self, actions: np.ndarray, rows: np.ndarray | slice | None = None) -> None:
        """The commands sent this period (n or len(rows),): every counter moves on."""
        rows = np.arange(len(self.ball))[slice(None) if rows is None else rows]
        actions = _rows_of(np.asarray(actions, dtype=np.int64), rows, len(self.ball))
        td = _TURN_DRIVE[actions]  # (len(rows), 2)
        c = self.counters[rows]
        c[:, :, 0] += 1.0
        c[:, :, 1:] += td[:, None, :]
        c[:, :, 0] = np.minimum(c[:, :, 0], SINCE_CAP)
        np.clip(c[:, :, 1:], -2 * SINCE_CAP, 2 * SINCE_CAP, out=c[:, :, 1:])
        self.counters[rows] = c

    def columns(self, rows: np.ndarray | slice | None = None) -> np.ndarray:
        """The memory (n or len(rows), 11) in the order of ``MEMORY_COLUMNS``; NaN = never seen."""
        rows = slice(None) if rows is None else rows
        last, cnt = self.last[rows], self.counters[rows]
        out = np.empty((len(last), N_MEMORY))
        for obj in range(2):
            out[:, list(LAST_COLUMNS[obj])] = last[:, list(_FEATURE_COLUMNS[obj])]
            out[:, list(COUNTER_COLUMNS[obj])] = cnt[:, obj]
        return out

    def set_columns(self, columns: np.ndarray, rows: np.ndarray) -> None:
        """Overwrite the memory of ``rows`` with ``columns`` (len(rows), 11) in column order."""
        columns = np.asarray(columns, dtype=np.float64).reshape(-1, N_MEMORY)
        for obj in range(2):
            self.last[np.ix_(rows, _FEATURE_COLUMNS[obj])] = columns[:, list(LAST_COLUMNS[obj])]
            self.counters[rows, obj] = columns[:, list(COUNTER_COLUMNS[obj])]


def _rows_of(values: np.ndarray, rows: np.ndarray, n: int, width: int | None = None) -> np.ndarray:
    """``values`` for ``rows``: given per row (len(rows)) or for all ``n`` robots."""
    shape_ok = values.ndim == (1 if width is None else 2) and (
        width is None or values.shape[1] == width
    )
    if not shape_ok or len(values) not in (len(rows), n):
        what = "(n,)" if width is None else f"(n, {width})"
        raise FeatureError(
            f"memory expected {what} values for {len(rows)} of {n} robots, got shape {values.shape}"
        )
    return values if len(values) == len(rows) else values[rows]


def memory_seen(columns: np.ndarray) -> np.ndarray:
    """Which objects each memory row has ever seen: (n, 2) bool (ball, goal)."""
    columns = np.atleast_2d(np.asarray(columns, dtype=np.float64))
    return np.stack(
        [np.isfinite(columns[:, list(LAST_COLUMNS[o])]).all(axis=1) for o in range(2)], axis=1
    )


class MemoryTracker:
    """One robot's ``Memory`` over ``Features`` records, frame after frame.

    ``update(features)`` with each frame's features returns the memory columns (11,) the
    robot decides on; ``acted(action)`` records the command it then sent.
    """

    def __init__(self) -> None:
        self._memory = Memory(1)

    def reset(self) -> None:
        """Forget everything (a new episode)."""
        self._memory.reset()

    def update(self, features: Features) -> np.ndarray:
        """Remember what ``features`` shows; the memory columns (11,) after it."""
        self._memory.update(features.vector()[None])
        return self._memory.columns()[0]

    def acted(self, action: int | Action) -> None:
        """The command sent after the last ``update``."""
        self._memory.acted(np.array([int(action)]))

    def columns(self) -> np.ndarray:
        """The memory columns (11,) now."""
        return self._memory.columns()[0]


# -- the memory observation (the learners' encoding with memory) --------------------------------
#: Columns of the observation with memory: ``features.OBS_COLUMNS`` then ``MEMORY_COLUMNS``.
OBS_MEMORY_COLUMNS: tuple[str, ...] = OBS_COLUMNS + MEMORY_COLUMNS
N_OBS_MEMORY = len(OBS_MEMORY_COLUMNS)
OBS_MEMORY_LOW = np.concatenate([OBS_LOW, MEMORY_LOW]).astype(np.float32)
OBS_MEMORY_HIGH = np.concatenate([OBS_HIGH, MEMORY_HIGH]).astype(np.float32)


def encode_with_memory(
    vectors: np.ndarray, ball_side: np.ndarray, goal_side: np.ndarray, memory: np.ndarray
) -> np.ndarray:
    """Observations (N, 20) float32: ``features.encode`` (9 columns) then the memory (11).

    A never-seen object's last values hold ``FILL_VALUE`` (its side column, 0, says it was
    never seen); everything is clipped to ``OBS_MEMORY_LOW``/``OBS_MEMORY_HIGH``.
    """
    memory = np.asarray(memory, dtype=np.float64).reshape(-1, N_MEMORY)
    mem = np.clip(np.nan_to_num(memory, nan=FILL_VALUE), MEMORY_LOW, MEMORY_HIGH)
    return np.concatenate([encode(vectors, ball_side, goal_side), mem.astype(np.float32)], axis=1)
