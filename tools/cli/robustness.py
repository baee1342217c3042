"""``lfe robustness``: closed-loop success under the paper's disturbances, per strength and method.

For each disturbance of ``lfe_tools.rollouts.disturbances.SWEEPS`` and each of its strengths
(the other disturbances at the base level, by default the paper's real robot: 33 ms delay,
100 ms motor lag, mild noise), every method runs rendered episodes with vision in the loop from
the same seeded held-out placements, once without and once with Kalman smoothing
(``lfe_tools.experiments.robustness``). Writes under ``--out``:

- ``robustness.json``: every cell (success rate, 95 % Wilson interval, failure causes);
- ``robustness.md``: a summary table and one table per disturbance;
- ``<disturbance>.png``: success rate against strength, one line per method x smoothing.

Each finished cell is cached in ``DIR/cells/`` (keyed by everything that determines it), so an
interrupted run continues where it stopped; cells shared by several sweeps (the base level) run
once. Progress lines go to stderr.

Examples::

    lfe robustness --state-map out/map_default.json --out out/robustness
    lfe robustness --state-map out/map_default.json --methods qlearn=out/q.json --out out/rob
    lfe robustness --state-map out/map.json --disturbances sensor_delay frame_drop --episodes 100
    lfe robustness --state-map out/map.json --quick --out /tmp/rob      # a small end-to-end run
    lfe robustness --state-map out/map.json --out out/rob --backend ray   # cells' episodes on Ray
    lfe robustness --state-map out/map.json --base-only --appearance clutter randomized
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lfe_tools.cli.arguments import default_of, nonnegative_int, positive_int
from lfe_tools.experiments.robustness import (
    BASE_EPISODES,
    CELL_EPISODES,
    QUICK_EPISODES,
    VARIANTS,
    parse_method,
    robustness,
)
from lfe_tools.experiments.robustness_report import summary
from lfe_tools.rollouts.disturbances import SWEEPS
from lfe_tools.running.execution import BACKENDS, make_backend
from lfe_vision.jsonfile import json_default
from lfe_vision.progress import cli_progress
from sim_render.presets import PRESET_NAMES


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``robustness`` subcommand."""
    p = sub.add_parser(
        "robustness",
        help="closed-loop success under delay, motor lag, noise, light, frame drops",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--state-map", type=Path, required=True, help="the proposed method's map")
    p.add_argument(
        "--methods",
        nargs="+",
        type=parse_method,
        metavar="NAME=PATH",
        help="further saved policies to compare (e.g. qlearn=out/q.json)",
    )
    p.add_argument(
        "--disturbances",
        nargs="+",
        choices=sorted(SWEEPS),
        metavar="NAME",
        help=f"sweeps to run (default: all of {', '.join(SWEEPS)})",
    )
    p.add_argument(
        "--episodes",
        type=positive_int,
        help=f"episodes per cell (default {CELL_EPISODES}; quick: {QUICK_EPISODES})",
    )
    p.add_argument(
        "--base-episodes",
        type=positive_int,
        help="episodes of the base-level cell, which every sweep shares "
        f"(default {BASE_EPISODES}; quick: {QUICK_EPISODES})",
    )
    p.add_argument(
        "--base",
        choices=("default", "clean"),
        default=default_of(robustness, "base"),
        help="level of the others",
    )
    p.add_argument("--out", type=Path, default=default_of(robustness, "out"))
    p.add_argument(
        "--seed", type=nonnegative_int, help="placement and noise seed (default: held out)"
    )
    p.add_argument(
        "--max-steps", type=positive_int, help="step limit per episode (default: the scene's)"
    )
    p.add_argument("--perception", type=Path, help="PerceptionConfig JSON (smoothing is set here)")
    p.add_argument("--kalman", type=Path, help="JSON of SmoothingConfig fields for 'kalman'")
    p.add_argument(
        "--policy", type=Path, help="JSON of PolicyConfig fields overriding each map's own"
    )
    p.add_argument("--workers", type=positive_int, help="worker processes (default: all cores)")
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default=default_of(make_backend, "name"),
        help="rendered episodes: docs/cluster.md",
    )
    p.add_argument("--address", help="ray: join this cluster (default $RAY_ADDRESS; else local)")
    p.add_argument("--variants", nargs="+", choices=VARIANTS, help="smoothing off/on")
    p.add_argument("--base-only", action="store_true", help="only the base level, no sweeps")
    p.add_argument(
        "--appearance",
        nargs="+",
        choices=PRESET_NAMES,
        help="also run the base level under these appearance presets (--episodes each)",
    )
    p.add_argument("--quick", action="store_true", help="two strengths, 3 short episodes a cell")
    p.add_argument("--json", action="store_true", help="print the results JSON")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Run the sweep and print where it wrote."""
    report = robustness(
        args.state_map,
        methods=args.methods,
        disturbances=args.disturbances,
        episodes=args.episodes,
        base_episodes=args.base_episodes,
        base=args.base,
        out=args.out,
        seed=args.seed,
        max_steps=args.max_steps,
        perception=args.perception,
        kalman=args.kalman,
        policy=args.policy,
        workers=args.workers,
        backend=make_backend(args.backend, args.address, args.workers),
        quick=args.quick,
        variants=args.variants,
        base_only=args.base_only,
        appearances=args.appearance,
        progress=cli_progress(),
    )
    if args.json:
        print(json.dumps(report, indent=2, default=json_default))
    else:
        print(summary(report, args.out))
    return 0
