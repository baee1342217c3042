"""``lfe replay``: closed-loop episodes with vision in the loop, from a saved policy.

``--state-map`` takes any saved policy file (``lfe_vision.policies``: a state map, or a
baseline such as the ``lfe-q-table`` of ``lfe qlearn``).

Renders every control period, runs perception and the controller, and reports the success
rate with its 95 % interval, mean steps to score and failure causes. ``--rrd`` also records
the first episodes (frames, perceived features, state and action, the trajectory on a
top-down field map, and the ellipsoids as 3-D slices).

Examples::

    lfe replay --state-map out/map.json --episodes 300 --json
    lfe replay --state-map out/map.json --placements anywhere --episodes 100
    lfe replay --state-map out/map.json --episodes 20 --rrd out/replay.rrd
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

#: Seed of the held-out evaluation placements (never used by a builder, whose seeds are small).
HELD_OUT_SEED = 20_240_601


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
    workers: int | None = None,
    progress=None,
) -> dict:
    """Run the episodes and return the summary."""
    from lfe_vision.perception import PerceptionConfig
    from lfe_vision.policies import load_policy_dict
    from lfe_vision.states.statemap import FORMAT, StateMap
    from sim_render import PlacementSampler, SceneConfig
    from sim_render.episodes import EpisodeSpec, run_episodes

    policy = load_policy_dict(state_map)
    if policy["format"] == FORMAT:  # validate state maps fully before starting workers
        policy = StateMap.from_dict(policy).to_dict()
    cfg = SceneConfig()
    places = PlacementSampler(cfg, placements).sample(episodes, seed=seed)
    pcfg = PerceptionConfig.load(perception).to_dict() if perception else None
    spec = EpisodeSpec(cfg, policy, pcfg)
    summary = run_episodes(spec, places, seed=seed, workers=workers, progress=progress)
    summary.update(
        {
            "n_states": _n_states(policy),
            "format": policy["format"],
            "placements": placements,
            "state_map": str(state_map),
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
        workers=args.workers,
        progress=progress,
    )
    if args.rrd:
        from lfe_vision.states.statemap import StateMap
        from sim_render.recording import record_episodes

        record_episodes(
            StateMap.load(args.state_map),
            args.rrd,
            episodes=args.record,
            placements=args.placements,
            seed=args.seed,
            perception=args.perception,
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
            f"{summary['n_states']} states; failures: {summary['failure_causes'] or 'none'}"
        )
    summary["episodes_detail"] = detail
    return 0
