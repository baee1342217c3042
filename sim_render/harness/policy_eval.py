"""Fast closed-loop evaluation of any vectorised policy on exact (or noisy) features.

``sim_render.harness.closed_loop.run_map_fast`` is this loop with a ``StateMap``'s ``MapPolicy``; it
takes any policy with the vectorised decision-rule shape

    policy.reset(n);  actions, info = policy.act(vectors (n, 5), ball_side (n,), goal_side (n,),
                                                 memory (n, 11))

(``MapPolicy``, ``lfe_vision.baselines.kdtree.KdPolicy``, the Q table's ``QPolicy``), so that
variants are compared on the same worlds, sensor delay and noise. Vision in the loop is
``sim_render.harness.episodes.run_episodes``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from lfe_vision.control import REASON_HOLD, REASONS
from lfe_vision.evaluation import reason_shares, summarize_episodes
from lfe_vision.memory import Memory
from sim_render.batch import BatchSim
from sim_render.config import SceneConfig
from sim_render.harness.feature_noise import FeatureNoise
from sim_render.placement import Placement
from sim_render.sim import Outcome


class VectorPolicy(Protocol):
    """A decision rule for many robots at once."""

    def reset(self, n: int) -> None:
        """Forget everything (new episodes for ``n`` robots)."""

    def act(
        self,
        vectors: np.ndarray,
        ball_side: np.ndarray,
        goal_side: np.ndarray,
        memory: np.ndarray | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Actions (n,) for feature vectors (n, 5), last-seen sides (n,), memory (n, 11)."""


def reason_codes(info: dict[str, Any], n: int) -> np.ndarray:
    """``info["reason"]`` of a decision rule, (n,).

    Rules that give none act from a state where they know it (``info["state"] >= 0``) and
    hold otherwise.
    """
    if "reason" in info:
        return np.asarray(info["reason"], dtype=np.int64)
    return np.where(np.asarray(info["state"]) >= 0, 0, REASON_HOLD).astype(np.int64)


def run_policy_fast(
    policy: VectorPolicy,
    placements: list[Placement],
    *,
    config: SceneConfig | None = None,
    noise: FeatureNoise | None = None,
    seed: int = 0,
    sim: BatchSim | None = None,
    observe: Callable[[np.random.Generator], np.ndarray] | None = None,
) -> dict:
    """Run ``policy`` from every placement until each episode ends; summarise.

    ``observe(rng)`` gives each period's features of all worlds, (n, 5), NaN where unseen;
    by default the exact ones with ``noise``. A trial runner passes its own (the rendered one
    perceives frames) for the builder's closed-loop coverage check.

    Returns ``summarize_episodes`` plus ``outcome`` and ``steps`` arrays, the shares of
    control periods by what chose the action (``reason_shares``: ``state_share``,
    ``hold_share``, ``fallback_share``, pooled over every period; ``unknown_share`` is
    ``1 - state_share``) and ``mean_states_visited`` (distinct known states per episode).
    """
    cfg = config or SceneConfig()
    own = sim is None
    sim = sim or BatchSim(cfg)
    rng = np.random.default_rng(seed)
    noise = noise or FeatureNoise()
    try:
        n = len(placements)
        sim.reset(placements, seeds=rng.integers(0, 2**31, n))
        policy.reset(n)
        memory = Memory(n, placements)
        rows = np.arange(n)
        history: deque[np.ndarray] = deque(maxlen=cfg.sensor_delay + 1)
        visits: list[np.ndarray] = []  # (world, state) pairs of known states
        by_reason = np.zeros(len(REASONS), dtype=np.int64)
        while sim.active.any():
            active = sim.active.copy()
            history.append(
                observe(rng) if observe else noise.apply(sim.ground_truth().vectors, rng)
            )
            seen = history[0]  # sensor_delay periods old once the stream is that long
            memory.update(seen, rows)
            actions, info = policy.act(seen, memory.ball, memory.goal, memory.columns())
            state = np.asarray(info["state"])
            by_reason += np.bincount(reason_codes(info, len(state))[active], minlength=len(REASONS))
            known = active & (state >= 0)
            visits.append(np.c_[rows[known], state[known]])
            sim.step(actions)
            memory.acted(actions)
        names = [Outcome(int(o)).name for o in sim.outcome]
        summary = summarize_episodes(names, sim.steps.tolist())
        summary["outcome"] = sim.outcome.copy()
        summary["steps"] = sim.steps.copy()
        summary.update(reason_shares(by_reason))
        pairs = np.unique(np.concatenate(visits), axis=0) if visits else np.empty((0, 2))
        summary["mean_states_visited"] = (
            float(np.bincount(pairs[:, 0].astype(np.int64), minlength=n).mean())
            if n
            else float("nan")
        )
        return summary
    finally:
        if own:
            sim.close()
