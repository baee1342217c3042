"""``lfe replay``: closed-loop episodes with vision in the loop, from a saved policy.

``--state-map`` takes any saved policy file (``lfe_vision.policies``: a state map, or a
baseline such as the ``lfe-q-table`` of ``lfe qlearn``).

Renders every control period, runs perception and the controller, and reports the success
rate with its 95 % interval, mean steps to score, failure causes, and what chose the actions:
``state_share`` (periods whose view lies in the state that acted), ``hold_share`` (in no state,
a map-derived action: the held one, or the nearest state's) and ``fallback_share`` (a
hand-written rule: only with an ablation ``--policy``). A state map drives with the
``PolicyConfig`` it records (the one it was built and verified with) unless ``--policy`` gives
other fields; the summary says which (``policy_config``, ``policy_source``). ``--rrd`` also
records the first episodes (frames, perceived features, state and action, the trajectory on a
top-down field map, and the ellipsoids as 3-D slices).

Examples::

    lfe replay --state-map out/map.json --episodes 300 --json
    lfe replay --state-map out/map.json --placements anywhere --episodes 100
    lfe replay --state-map out/map.json --episodes 20 --rrd out/replay.rrd
    echo '{"fallback": "line_up"}' > out/line_up.json      # the ablation: map + our rule
    lfe replay --state-map out/map.json --policy out/line_up.json --episodes 100
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sim_render.harness.protocol import HELD_OUT_SEED


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``replay`` subcommand."""
    p = sub.add_parser(
        "replay",
        help="closed-loop episodes with vision in the loop",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--state-map", type=Path, required=True)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--placements", choices=("visible", "anywhere"), default="visible")
    p.add_argument(
        "--seed", type=int, default=HELD_OUT_SEED, help="placement seed (held out by default)"
    )
    p.add_argument("--perception", type=Path, help="PerceptionConfig JSON")
    p.add_argument(
        "--policy", type=Path, help="JSON of PolicyConfig fields (overrides the map's own)"
    )
    p.add_argument("--workers", type=int, help="worker processes (default: all cores)")
    p.add_argument("--rrd", type=Path, help="record the first episodes to this Rerun file")
    p.add_argument("--record", type=int, default=3, help="episodes to record with --rrd")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=main)


def replay(
    state_map: Path,
    *,
    episodes: int = 100,
    placements: str = "visible",
    seed: int = HELD_OUT_SEED,
    perception: Path | None = None,
    policy_config: Path | dict | None = None,
    workers: int | None = None,
    progress=None,
) -> dict:
    """Run the episodes and return the summary.

    ``policy_config``: PolicyConfig fields (a dict, or a JSON file of them) overriding the
    map's own.
    """
    from lfe_vision.control import map_policy_config
    from lfe_vision.errors import ConfigError
    from lfe_vision.jsonfile import read_json
    from lfe_vision.perception import PerceptionConfig
    from lfe_vision.policies import load_policy_dict
    from lfe_vision.states.statemap import FORMAT, StateMap
    from sim_render import PlacementSampler, SceneConfig
    from sim_render.harness.episodes import EpisodeSpec, run_episodes

    if episodes < 1:
        raise ConfigError(f"--episodes must be at least 1, got {episodes}")
    policy = load_policy_dict(state_map)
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
    spec = EpisodeSpec(cfg, policy, pcfg, policy=override)
    summary = run_episodes(spec, places, seed=seed, workers=workers, progress=progress)
    summary.update(
        {
            "n_states": _n_states(policy),
            "format": policy["format"],
            "placements": placements,
            "state_map": str(state_map),
            "policy_config": None if config is None else config.to_dict(),
            "policy_source": source,
            "uses_rule": bool(config is not None and config.uses_rule),
        }
    )
    return summary


def _n_states(policy: dict) -> int | None:
    """Number of discrete states of a saved policy of any format (None if it does not say)."""
    if isinstance(policy.get("n_states"), int):
        return policy["n_states"]
    if isinstance(policy.get("states"), list):
        return len(policy["states"])
    return None


def main(args: argparse.Namespace) -> int:
    """Replay and print the summary."""

    def progress(done: int, total: int) -> None:
        print(f"  {done}/{total} episodes", file=sys.stderr, flush=True)

    if args.rrd:  # say it before the episodes run, not after
        from lfe_vision.errors import StateMapError
        from lfe_vision.policies import load_policy_dict
        from lfe_vision.states.statemap import FORMAT

        fmt = load_policy_dict(args.state_map)["format"]
        if fmt != FORMAT:
            raise StateMapError(
                f"--rrd records state maps (format {FORMAT!r}) only; {args.state_map} is {fmt!r}"
            )
    summary = replay(
        args.state_map,
        episodes=args.episodes,
        placements=args.placements,
        seed=args.seed,
        perception=args.perception,
        policy_config=args.policy,
        workers=args.workers,
        progress=progress,
    )
    if args.rrd:
        from lfe_vision.states.statemap import StateMap
        from sim_render.harness.recording import record_episodes

        record_episodes(
            StateMap.load(args.state_map),
            args.rrd,
            episodes=args.record,
            placements=args.placements,
            seed=args.seed,
            perception=args.perception,
            policy=summary["policy_config"],
        )
        summary["rrd"] = str(args.rrd)
    detail = summary.pop("episodes_detail")
    if args.json:
        print(json.dumps(summary, indent=2, default=float))
    else:
        lo, hi = summary["ci95"]
        print(
            f"{summary['successes']}/{summary['episodes']} scored: {summary['success_rate']:.1%} "
            f"(95% CI {lo:.1%}-{hi:.1%}), mean {summary['mean_steps']:.0f} steps to score, "
            f"{summary['n_states']} states; failures: {summary['failure_causes'] or 'none'}; "
            f"periods: state {summary['state_share']:.1%}, hold {summary['hold_share']:.1%}, "
            f"fallback {summary['fallback_share']:.1%}"
        )
    summary["episodes_detail"] = detail
    return 0
