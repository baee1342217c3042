"""Limit cycles of a closed loop: worlds whose episode has become periodic and cannot score.

A map's controller can lock the robot into a short loop: two states that send it back and
forth, the ball jammed in front of it. The simulated world is deterministic (with the default
``SceneConfig``: no execution noise), so once the robot, the ball, what the controller was fed
and what it did are the same as ``k`` periods before, period after period for a whole window,
the loop repeats until the episode's step limit and the episode times out. ``CycleWatch``
finds such worlds, so that a runner can end them at once instead of stepping them to the
limit: the outcome is the same, only the periods nobody learns from are not spent.

The comparison is of everything that decides the next period: the poses (the velocities follow
from poses that repeat over the window), the observation the controller was given (features,
last-seen sides and, for controllers that use it, the memory columns), the state it acted from
and the action it chose.
"""

from __future__ import annotations

import numpy as np

from lfe_vision.memory import Memory
from sim_render.batch import BatchSim

#: Longest period (control periods) looked for, and how many periods in a row must repeat.
MAX_PERIOD, WINDOW = 30, 30
#: Largest difference (metres, radians, pixels) that still counts as the same.
TOLERANCE = 1e-6


class CycleWatch:
    """Per world: whether the last ``window`` periods repeated those ``k`` periods earlier.

    ``update(signature, counting)`` is called once per period with every world's signature
    (n, d) (``signature``) and which worlds are in the loop being watched (``counting``);
    a world's run of repeats starts again whenever it is not counting, so only periods of that
    loop are compared with each other.
    """

    def __init__(
        self,
        n: int,
        *,
        max_period: int = MAX_PERIOD,
        window: int = WINDOW,
        tolerance: float = TOLERANCE,
    ) -> None:
        self.window, self.tolerance, self.max_period = window, tolerance, max_period
        self._past: np.ndarray | None = None  # ring of the last max_period + 1 signatures
        self._t = 0  # periods recorded
        self._runs = np.zeros((max_period, n), dtype=np.int64)  # repeats in a row, per lag
        self._counted = np.zeros(n, dtype=np.int64)  # periods in the loop so far

    def update(self, signature: np.ndarray, counting: np.ndarray) -> np.ndarray:
        """Record this period; the worlds (n,) now known to be in a cycle."""
        sig = np.nan_to_num(np.asarray(signature, dtype=np.float64), nan=-1e9)
        counting = np.asarray(counting, dtype=bool)
        ring = self.max_period + 1
        if self._past is None:
            self._past = np.zeros((ring,) + sig.shape)
        self._counted = np.where(counting, self._counted + 1, 0)
        self._runs[:, ~counting] = 0
        self._past[self._t % ring] = sig
        rows = np.flatnonzero(counting)
        # Compare only the watched worlds when they are few; views of whole rows otherwise.
        sub = rows if len(rows) < len(counting) // 2 else slice(None)
        now, watched, counted = sig[sub], counting[sub], self._counted[sub]
        for k in range(1, min(self._t, self.max_period) + 1):
            same = (np.abs(self._past[(self._t - k) % ring][sub] - now) <= self.tolerance).all(
                axis=1
            )
            # Both periods compared must lie in the watched loop.
            same &= watched & (counted > k)
            runs = self._runs[k - 1]
            runs[sub] = np.where(same, runs[sub] + 1, 0)
        self._t += 1
        return (self._runs >= self.window).any(axis=0)


def world_signature(
    sim: BatchSim,
    seen: np.ndarray,
    memory: Memory,
    actions: np.ndarray,
    states: np.ndarray,
    *,
    with_memory: bool,
) -> np.ndarray:
    """What decides each world's next period, one row per world (``CycleWatch.update``).

    The robot's pose (its yaw as cosine and sine, so that a full turn is the same heading),
    the ball's position, the features the controller was given (``seen``), its last-seen
    sides, the action it chose, the state it acted from (``info["state"]``: the state its
    hysteresis keeps, -1 for none) and, ``with_memory``, its memory columns.
    """
    robot, yaw = sim.robot, sim.robot[:, 2]
    cols = [robot[:, :2], np.cos(yaw)[:, None], np.sin(yaw)[:, None], sim.ball[:, :3], seen]
    decided = np.c_[memory.ball, memory.goal, np.asarray(actions), np.asarray(states)]
    cols.append(decided.astype(np.float64))
    if with_memory:
        cols.append(memory.columns())
    return np.concatenate(cols, axis=1)
