"""``lfe demo``: the whole pipeline at a small scale on the default scene (``make demo``).

1. Build a state map with the paper's algorithm on the fast runner (the builder's defaults:
   both-in-view levels, then partial-view levels; the map drives with no rule of ours).
2. Replay it in closed loop with vision in the loop (rendered frames -> perception -> map)
   from seeded held-out ``visible`` and ``anywhere`` placements and print the success rates
   and what chose the actions (shares of periods: state, map-derived hold, rule).
3. Record the first episodes to a Rerun file and write the first one's onboard frames as
   lossless PNGs.
4. Table 1 at the small scale (``lfe reproduce --scale small --out OUT/reproduce``: every
   method on the same held-out placements, vision in the loop; cached, so a re-run is quick).

The work: ``lfe_tools.experiments.demo.run_demo``.

Examples::

    lfe demo --out out/demo
    lfe demo --out out/demo --starts 100 --episodes 60
    rerun out/demo/replay.rrd      # view the recording
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lfe_tools.cli.arguments import default_of, nonnegative_int, positive_int
from lfe_tools.experiments.demo import format_demo, run_demo


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    p = sub.add_parser(
        "demo", help="the whole pipeline, small", description=__doc__.splitlines()[0]
    )
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    p.add_argument(
        "--seed", type=nonnegative_int, default=default_of(run_demo, "seed"), help="builder seed"
    )
    p.add_argument(
        "--starts", type=positive_int, help="start placements per level (builder default)"
    )
    p.add_argument("--levels", type=positive_int, help="levels at most (builder default)")
    p.add_argument(
        "--episodes",
        type=positive_int,
        default=default_of(run_demo, "episodes"),
        help="closed-loop episodes with vision",
    )
    p.add_argument(
        "--record",
        type=nonnegative_int,
        default=default_of(run_demo, "record"),
        help="episodes to record",
    )
    p.add_argument(
        "--memory",
        action=argparse.BooleanOptionalAction,
        default=default_of(run_demo, "memory"),
        help="also build and replay a map with states over memory (step 2)",
    )
    p.add_argument("--no-table", action="store_true", help="skip step 5 (Table 1, small)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Run the demo and print the summary."""
    res = run_demo(
        args.out,
        seed=args.seed,
        starts=args.starts,
        levels=args.levels,
        episodes=args.episodes,
        record=args.record,
        memory=args.memory,
        table=not args.no_table,
        say=lambda s: print(s, file=sys.stderr, flush=True),
    )
    print(format_demo(res))
    return 0
