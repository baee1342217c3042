"""Closed-loop episodes of a state-map policy, fast: many worlds, exact (or noisy) features.

Used by the builder's verification, by fast evaluation of maps, and by baselines. The
vision-in-the-loop counterpart (rendered frames through perception) is ``sim_render.episodes``.
"""

from __future__ import annotations

import numpy as np

from lfe_vision.control import MapPolicy, PolicyConfig
from lfe_vision.evaluation import summarize_episodes
from lfe_vision.states.statemap import StateMap
from sim_render.batch import BatchSim
from sim_render.config import SceneConfig
from sim_render.placement import Placement
from sim_render.runners import FeatureNoise, SideMemory
from sim_render.sim import Outcome


def run_map_fast(
    state_map: StateMap,
    placements: list[Placement],
    *,
    config: SceneConfig | None = None,
    policy: PolicyConfig | None = None,
    noise: FeatureNoise | None = None,
    seed: int = 0,
    sim: BatchSim | None = None,
) -> dict:
    """Run the map's policy from every placement until each episode ends; summarise."""
    cfg = config or SceneConfig()
    own = sim is None
    sim = sim or BatchSim(cfg)
    rng = np.random.default_rng(seed)
    noise = noise or FeatureNoise()
    try:
        n = len(placements)
        sim.reset(placements, seeds=rng.integers(0, 2**31, n))
        pol = MapPolicy(state_map, policy)
        pol.reset(n)
        sides = SideMemory(n)
        history: list[np.ndarray] = []
        delay = cfg.sensor_delay
        while sim.active.any():
            vec = noise.apply(sim.ground_truth().vectors, rng)
            history.append(vec)
            seen = history[max(0, len(history) - 1 - delay)]
            sides.update(seen, np.arange(n))
            actions, _ = pol.act(seen, sides.ball, sides.goal)
            sim.step(actions)
        names = [Outcome(int(o)).name for o in sim.outcome]
        summary = summarize_episodes(names, sim.steps.tolist())
        summary["outcome"] = sim.outcome.copy()
        summary["steps"] = sim.steps.copy()
        return summary
    finally:
        if own:
            sim.close()
