"""``lfe demo``: the toolkit's jobs on the default scene in a few minutes (``make demo``).

1. A small rendered dataset driven by the state map, made and verified (``lfe dataset``).
2. The robot shooting in closed loop with vision in the loop (rendered frames -> perception ->
   map) from held-out ``visible`` and ``anywhere`` placements, with the committed full-scale
   map without memory and the one over memory (``datasets/maps``; ``--build`` builds them
   here instead), and both success figures.
3. A Rerun recording of the first episodes and a PNG strip of the first one with the perceived
   features drawn on it.
4. The committed full-scale Table 1 headline and how to reproduce it (``make table1-small``).

The work: ``lfe_tools.experiments.demo.run_demo``.

Examples::

    lfe demo --out out/demo
    lfe demo --out out/demo --episodes 60 --no-memory
    lfe demo --out out/demo --build --starts 40      # maps built here, at a small scale
    rerun out/demo/replay.rrd                         # view the recording
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lfe_tools.cli.arguments import default_of, nonnegative_int, positive_int
from lfe_tools.experiments.demo import format_demo, run_demo
from lfe_vision.progress import cli_progress


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    p = sub.add_parser(
        "demo", help="the toolkit's jobs in a few minutes", description=__doc__.splitlines()[0]
    )
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    p.add_argument(
        "--episodes",
        type=positive_int,
        default=default_of(run_demo, "episodes"),
        help="closed-loop episodes with vision from each kind of placement, each map",
    )
    p.add_argument(
        "--record",
        type=positive_int,
        default=default_of(run_demo, "record"),
        help="episodes to record",
    )
    p.add_argument(
        "--dataset-episodes",
        type=positive_int,
        default=default_of(run_demo, "dataset_episodes"),
        help="episodes of the rendered dataset",
    )
    p.add_argument(
        "--memory",
        action=argparse.BooleanOptionalAction,
        default=default_of(run_demo, "memory"),
        help="also replay the map with states over memory",
    )
    p.add_argument("--build", action="store_true", help="build the maps here (minutes)")
    p.add_argument("--starts", type=positive_int, help="--build: starts per level (default)")
    p.add_argument("--levels", type=positive_int, help="--build: levels at most (default)")
    p.add_argument(
        "--seed",
        type=nonnegative_int,
        default=default_of(run_demo, "seed"),
        help="--build: builder seed",
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Run the demo and print the summary."""
    res = run_demo(
        args.out,
        episodes=args.episodes,
        record=args.record,
        dataset_episodes=args.dataset_episodes,
        memory=args.memory,
        build=args.build,
        starts=args.starts,
        levels=args.levels,
        seed=args.seed,
        say=cli_progress(),
    )
    print(format_demo(res))
    return 0
