"""The reference that needs no learning at all: always forward.

A learned policy must beat the baseline that would pass without what it learned. On easy
placements driving straight ahead scores nearly every time, so "always forward" is the floor
every closed-loop check of a learned map or network is set against (the best hand-written
rule, ``line_up``, is the other reference: ``lfe_vision.control.fallback_actions``).
"""

from __future__ import annotations

import numpy as np

from lfe_vision.actions import Action


class AlwaysForward:
    """FF every period, whatever is seen; the vectorised decision-rule shape.

    ``reset(n)`` and ``act(vectors, ball_side, goal_side) -> (actions, info)`` as the rules of
    ``lfe_vision.policies.rule_from_dict``; ``info["state"]`` is -1 (no state) and
    ``info["reason"]`` 0 (the policy itself chose) in every row.
    """

    def reset(self, n: int) -> None:
        """Nothing to forget: the rule has no memory."""

    def act(
        self,
        vectors: np.ndarray,
        ball_side: np.ndarray,
        goal_side: np.ndarray,
        memory: np.ndarray | None = None,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """``Action.FF`` for each of the ``len(vectors)`` worlds."""
        n = len(vectors)
        info = {"state": np.full(n, -1, dtype=np.int64), "reason": np.zeros(n, dtype=np.int64)}
        return np.full(n, int(Action.FF), dtype=np.int64), info
