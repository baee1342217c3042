"""Fast closed-loop evaluation of any vectorised policy on exact (or noisy) features.

``lfe_tools.rollouts.closed_loop.run_map_fast`` is this loop with a ``StateMap``'s ``MapPolicy``; it
takes any policy with the vectorised decision-rule shape

    policy.reset(n);  actions, info = policy.act(vectors (n, 5), ball_side (n,), goal_side (n,),
                                                 memory (n, 11))

(``MapPolicy``, ``lfe_vision.baselines.kdtree.KdPolicy``, the Q table's ``QPolicy``), so that
variants are compared on the same worlds, sensor delay and noise. Vision in the loop is
``lfe_tools.rollouts.episodes.run_episodes``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from lfe_tools.rollouts.cycles import CycleWatch, world_signature
from lfe_tools.rollouts.feature_noise import FeatureNoise
from lfe_vision.control import REASON_HOLD, REASONS
from lfe_vision.evaluation import reason_shares, summarize_episodes
from lfe_vision.memory import Memory
from lfe_vision.states.runner import EpisodeLog
from sim_render.batch import BatchSim
from sim_render.config import SceneConfig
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


def episode_seeds(seed: int, n: int) -> np.ndarray:
    """The worlds' seeds of ``run_policy_fast(seed=seed)`` over ``n`` placements."""
    return np.random.default_rng(seed).integers(0, 2**31, n)


def same_course(policy: VectorPolicy, log: EpisodeLog, placements: list[Placement]) -> np.ndarray:
    """Per episode of ``log``: whether ``policy`` would have chosen the logged action every period.

    ``policy`` is fed the logged observations, with the memory they and the logged actions
    give, exactly as ``run_policy_fast`` feeds it. Where it agrees at every period an episode
    ran, that episode under ``policy`` *is* the logged one (same start, same seeded world,
    same observations, same actions), so its outcome is known without running it again. Only
    valid for exact or noise-free observations (no random draws depend on which episodes run).
    """
    n = len(log)
    policy.reset(n)
    memory = Memory(n, placements)
    rows = np.arange(n)
    agrees = np.ones(n, dtype=bool)
    for seen, logged, active in zip(log.seen, log.actions, log.active, strict=True):
        if not (active & agrees).any():
            break
        memory.update(seen, rows)
        actions, _ = policy.act(seen, memory.ball, memory.goal, memory.columns())
        agrees &= ~active | (np.asarray(actions) == logged)
        memory.acted(logged)
    return agrees


def run_policy_fast(
    policy: VectorPolicy,
    placements: list[Placement],
    *,
    config: SceneConfig | None = None,
    noise: FeatureNoise | None = None,
    seed: int = 0,
    sim: BatchSim | None = None,
    observe: Callable[[np.random.Generator], np.ndarray] | None = None,
    world_seeds: np.ndarray | None = None,
    record: bool = False,
    cut_cycles: str | None = None,
) -> dict:
    """Run ``policy`` from every placement until each episode ends; summarise.

    ``observe(rng)`` gives each period's features of all worlds, (n, 5), NaN where unseen;
    by default the exact ones with ``noise``. A trial runner passes its own (the rendered one
    perceives frames) for the builder's closed-loop coverage check. ``world_seeds``: the
    worlds' seeds (default ``episode_seeds(seed, n)``; a subset of a larger run passes its
    own). ``record``: also return the ``EpisodeLog`` (``log``). ``cut_cycles``: end an episode
    as a time-out as soon as it repeats exactly (``lfe_tools.rollouts.cycles``; only for a
    deterministic world and policy): ``"features"`` compares what the policy sees without its
    memory columns, ``"memory"`` with them; None (the default) runs every episode to its end.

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
        drawn = rng.integers(0, 2**31, n)  # drawn either way: the noise stream stays the same
        sim.reset(placements, seeds=drawn if world_seeds is None else np.asarray(world_seeds))
        logged: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        policy.reset(n)
        memory = Memory(n, placements)
        rows = np.arange(n)
        history: deque[np.ndarray] = deque(maxlen=cfg.sensor_delay + 1)
        visits: list[np.ndarray] = []  # (world, state) pairs of known states
        by_reason = np.zeros(len(REASONS), dtype=np.int64)
        cycles = CycleWatch(n) if cut_cycles else None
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
            if record:
                logged.append((seen.copy(), np.asarray(actions).copy(), active))
            sim.step(actions)
            memory.acted(actions)
            if cycles is not None:
                signature = world_signature(
                    sim, seen, memory, actions, state, with_memory=cut_cycles == "memory"
                )
                looping = cycles.update(signature, sim.active) & sim.active
                sim.outcome[looping] = int(Outcome.TIMEOUT)  # where the loop would end it
        names = [Outcome(int(o)).name for o in sim.outcome]
        summary = summarize_episodes(names, sim.steps.tolist())
        summary["outcome"] = sim.outcome.copy()
        summary["steps"] = sim.steps.copy()
        summary.update(reason_shares(by_reason))
        if record:
            seen_t, actions_t, active_t = (
                (np.stack(a) for a in zip(*logged, strict=True))
                if logged
                else (np.empty((0, n, 5)), np.empty((0, n), np.int64), np.empty((0, n), bool))
            )
            summary["log"] = EpisodeLog(
                seen_t,
                actions_t.astype(np.int64),
                active_t,
                sim.outcome == int(Outcome.SCORED),
                sim.steps.copy(),
            )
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
