"""Closed-loop episodes with vision in the loop from a saved policy (``lfe replay``).

Runs the episodes (``episodes.run_episodes``) on seeded placements, optionally records the
first ones to a Rerun file, and formats the summary the command prints.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lfe_tools.rollouts.protocol import HELD_OUT_SEED
from lfe_vision.outputs import locks_outputs


@locks_outputs(rrd="file")
def replay(
    state_map: Path,
    *,
    episodes: int = 100,
    placements: str = "visible",
    seed: int = HELD_OUT_SEED,
    perception: Path | None = None,
    policy_config: Path | dict | None = None,
    workers: int | None = None,
    backend: Any = None,
    progress=None,
    rrd: Path | None = None,
    record: int = 3,
    appearance: str = "studio",
) -> dict:
    """Run the episodes and return the summary.

    ``appearance``: the look of the scene and the camera model (``sim_render.presets``).
    ``policy_config``: PolicyConfig fields (a dict, or a JSON file of them) overriding the
    map's own. ``rrd``: also record the first ``record`` episodes there (state maps only; checked
    before any episode runs). ``backend``: an ``execution.Backend`` for the episodes (None:
    local worker processes; ``run_episodes``), the same results on any.
    """
    from lfe_tools.rollouts.episodes import EpisodeSpec, run_episodes
    from lfe_vision.control import map_policy_config
    from lfe_vision.errors import ConfigError, StateMapError
    from lfe_vision.jsonfile import read_json
    from lfe_vision.perception import PerceptionConfig
    from lfe_vision.policies import load_policy_dict
    from lfe_vision.states.statemap import FORMAT, StateMap
    from sim_render import PlacementSampler, SceneConfig
    from sim_render.presets import preset

    if episodes < 1:
        raise ConfigError(f"--episodes must be at least 1, got {episodes}")
    appearance = preset(appearance).name
    policy = load_policy_dict(state_map)
    if rrd is not None and policy["format"] != FORMAT:
        raise StateMapError(
            f"--rrd records state maps (format {FORMAT!r}) only; {state_map} is "
            f"{policy['format']!r}"
        )
    override = (
        read_json(policy_config, what="PolicyConfig file", error=ConfigError)
        if isinstance(policy_config, Path)
        else policy_config
    )
    config, source = None, "none"
    if policy["format"] == FORMAT:  # validate state maps fully before starting workers
        smap = StateMap.from_dict(policy, source=str(state_map))
        policy = smap.to_dict()
        config, source = map_policy_config(smap.metadata, override)
        override = config.to_dict()
    cfg = SceneConfig()
    places = PlacementSampler(cfg, placements).sample(episodes, seed=seed)
    pcfg = PerceptionConfig.load(perception).to_dict() if perception else None
    spec = EpisodeSpec(cfg, policy, pcfg, policy=override, appearance=appearance)
    summary = run_episodes(
        spec, places, seed=seed, workers=workers, progress=progress, backend=backend
    )
    summary.update(
        {
            "n_states": _n_states(policy),
            "format": policy["format"],
            "placements": placements,
            "state_map": str(state_map),
            "policy_config": None if config is None else config.to_dict(),
            "policy_source": source,
            "uses_rule": bool(config is not None and config.uses_rule),
            "appearance": appearance,
        }
    )
    if rrd is not None:
        from lfe_tools.rollouts.recording import record_episodes

        record_episodes(
            StateMap.load(state_map),
            rrd,
            episodes=record,
            placements=placements,
            seed=seed,
            perception=perception,
            policy=summary["policy_config"],
        )
        summary["rrd"] = str(rrd)
    return summary


def _n_states(policy: dict) -> int | None:
    """Number of discrete states of a saved policy of any format (None if it does not say)."""
    if isinstance(policy.get("n_states"), int):
        return policy["n_states"]
    if isinstance(policy.get("states"), list):
        return len(policy["states"])
    return None


def format_replay(summary: dict) -> str:
    """The one-line summary ``lfe replay`` prints."""
    lo, hi = summary["ci95"]
    return (
        f"{summary['successes']}/{summary['episodes']} scored: {summary['success_rate']:.1%} "
        f"(95% CI {lo:.1%}-{hi:.1%}), mean {summary['mean_steps']:.0f} steps to score, "
        f"{summary['n_states']} states; failures: {summary['failure_causes'] or 'none'}; "
        f"periods: state {summary['state_share']:.1%}, hold {summary['hold_share']:.1%}, "
        f"fallback {summary['fallback_share']:.1%}"
    )
