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
top-down field map, and the ellipsoids as 3-D slices). The work:
``lfe_tools.rollouts.replay.replay``.

Examples::

    lfe replay --state-map out/map.json --episodes 300 --json
    lfe replay --state-map out/map.json --placements anywhere --episodes 100
    lfe replay --state-map out/map.json --episodes 20 --rrd out/replay.rrd
    lfe replay --state-map out/map.json --episodes 300 --backend ray --address 10.0.0.1:6379
    echo '{"fallback": "line_up"}' > out/line_up.json      # the ablation: map + our rule
    lfe replay --state-map out/map.json --policy out/line_up.json --episodes 100
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lfe_tools.cli.arguments import default_of, nonnegative_int, positive_int
from lfe_tools.rollouts.replay import format_replay, replay
from lfe_tools.running.execution import BACKENDS, make_backend
from lfe_vision.jsonfile import json_default
from lfe_vision.progress import cli_progress
from sim_render.presets import PRESET_NAMES


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``replay`` subcommand."""
    p = sub.add_parser(
        "replay",
        help="closed-loop episodes with vision in the loop",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--state-map", type=Path, required=True)
    p.add_argument("--episodes", type=positive_int, default=default_of(replay, "episodes"))
    p.add_argument(
        "--placements",
        choices=("visible", "anywhere"),
        default=default_of(replay, "placements"),
    )
    p.add_argument(
        "--seed",
        type=nonnegative_int,
        default=default_of(replay, "seed"),
        help="placement seed (held out by default)",
    )
    p.add_argument("--perception", type=Path, help="PerceptionConfig JSON")
    p.add_argument(
        "--appearance",
        choices=PRESET_NAMES,
        default=default_of(replay, "appearance"),
        help="look of the scene and camera model (docs/simulator.md)",
    )
    p.add_argument(
        "--policy", type=Path, help="JSON of PolicyConfig fields (overrides the map's own)"
    )
    p.add_argument("--workers", type=positive_int, help="worker processes (default: all cores)")
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default=default_of(make_backend, "name"),
        help="rendered episodes: docs/cluster.md",
    )
    p.add_argument("--address", help="ray: join this cluster (default $RAY_ADDRESS; else local)")
    p.add_argument("--rrd", type=Path, help="record the first episodes to this Rerun file")
    p.add_argument(
        "--record",
        type=nonnegative_int,
        default=default_of(replay, "record"),
        help="episodes to record with --rrd",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Replay and print the summary."""
    summary = replay(
        args.state_map,
        episodes=args.episodes,
        placements=args.placements,
        seed=args.seed,
        perception=args.perception,
        appearance=args.appearance,
        policy_config=args.policy,
        workers=args.workers,
        backend=make_backend(args.backend, args.address, args.workers),
        progress=cli_progress(),
        rrd=args.rrd,
        record=args.record,
    )
    summary.pop("episodes_detail")
    print(
        json.dumps(summary, indent=2, default=json_default) if args.json else format_replay(summary)
    )
    return 0
