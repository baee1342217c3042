"""The nine actions of a robot with two independently driven wheels.

Each wheel is commanded forward (+1), stop (0) or back (-1). Actions are numbered
``3 * left + right`` with 0 = forward, 1 = stop, 2 = back for each wheel, so that

====  =====  =====  ==============================================
 id   left   right  motion (seen from above, nose = camera side)
====  =====  =====  ==============================================
 0    fwd    fwd    straight ahead
 1    fwd    stop   forward arc, nose turns right (pivot on right wheel)
 2    fwd    back   spin in place, nose turns right
 3    stop   fwd    forward arc, nose turns left (pivot on left wheel)
 4    stop   stop   stand still
 5    stop   back   backward arc, nose turns right (pivot on left wheel)
 6    back   fwd    spin in place, nose turns left
 7    back   stop   backward arc, nose turns left (pivot on right wheel)
 8    back   back   straight back
====  =====  =====  ==============================================

Yaw rate is ``(v_right - v_left) / track``: positive (counter-clockwise) turns the nose left.
"""

from __future__ import annotations

import enum

import numpy as np

from lfe_vision.errors import ActionError

_WHEEL = (1.0, 0.0, -1.0)  # forward, stop, back


class Action(enum.IntEnum):
    """The nine actions; the name is left wheel then right wheel (F forward, S stop, B back)."""

    FF = 0
    FS = 1
    FB = 2
    SF = 3
    SS = 4
    SB = 5
    BF = 6
    BS = 7
    BB = 8

    @property
    def wheels(self) -> tuple[float, float]:
        """Commanded (left, right) wheel directions in {-1, 0, +1}."""
        return _WHEEL[self.value // 3], _WHEEL[self.value % 3]

    @classmethod
    def parse(cls, value: object) -> Action:
        """Turn an int, numpy integer, name ("FF") or Action into an Action (or ActionError)."""
        if isinstance(value, Action):
            return value
        if isinstance(value, str):
            try:
                return cls[value.upper()]
            except KeyError:
                raise ActionError(
                    f"unknown action {value!r}; expected one of {[a.name for a in cls]}"
                ) from None
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise ActionError(f"unknown action {value!r}; expected an int 0..8 or a name like 'FF'")
        if not 0 <= int(value) < len(cls):
            raise ActionError(f"unknown action {int(value)}; expected an int 0..8")
        return cls(int(value))


N_ACTIONS = len(Action)

#: (9, 2) table of commanded wheel directions, row = action id, columns = (left, right).
WHEEL_COMMANDS = np.array([a.wheels for a in Action], dtype=np.float64)


def validate_actions(actions: object) -> np.ndarray:
    """Return ``actions`` as an int array, raising ActionError naming the first bad entry."""
    arr = np.asarray(actions)
    if arr.dtype.kind not in "iu":
        raise ActionError(f"actions must be integers 0..8, got dtype {arr.dtype}")
    bad = (arr < 0) | (arr >= N_ACTIONS)
    if bad.any():
        raise ActionError(f"unknown action {int(arr[bad].flat[0])}; expected ints 0..8")
    return arr.astype(np.int64)
