"""Closed-loop episodes of a state-map policy, fast: many worlds, exact (or noisy) features.

Used by the builder's verification, by fast evaluation of maps, and by baselines. The
vision-in-the-loop counterpart (rendered frames through perception) is
``lfe_tools.rollouts.episodes``.
"""

from __future__ import annotations

from lfe_tools.rollouts.feature_noise import FeatureNoise
from lfe_tools.rollouts.policy_eval import run_policy_fast
from lfe_vision.control import MapPolicy, PolicyConfig
from lfe_vision.states.statemap import StateMap
from sim_render.batch import BatchSim
from sim_render.config import SceneConfig
from sim_render.placement import Placement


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
    """Run the map's policy from every placement until each episode ends; summarise.

    The loop is ``lfe_tools.rollouts.policy_eval.run_policy_fast`` with the map's ``MapPolicy``.
    """
    return run_policy_fast(
        MapPolicy(state_map, policy), placements, config=config, noise=noise, seed=seed, sim=sim
    )
