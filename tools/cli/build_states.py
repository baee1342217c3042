"""``lfe build-states``: build a state map by the paper's algorithm and save it.

Prints the per-level report as it goes (trials, successes, states per view, coverage, search
steps). The build runs both-in-view levels, then partial-view levels (``--difficulty``: the
start schedule), and stops when its coverage reaches ``--coverage-target`` (closed loop from
feasible starts and geometric per view kind), when a level of the schedule's last kind adds
nothing, or after ``--max-levels``. Every option left out takes the builder's default
(``lfe_vision.states.builder.StateSpaceBuilder``). The map records the ``PolicyConfig`` its
trials were verified with (``--policy``; by default no rule: ``fallback="map"``). The work:
``lfe_tools.training.build.build``.
Progress is saved after every level to ``OUT.partial.json``; after an interruption,
``--resume`` continues from there (same settings, same map as an uninterrupted build).

Examples::

    lfe build-states --out out/map.json
    lfe build-states --out out/map.json --resume     # after Ctrl-C: continue where it stopped
    lfe build-states --mode split --starts 200 --out out/map_split.json --seed 1
    lfe build-states --difficulty visible:0-0.4,visible:0-1,orbit:0-1,anywhere:0-1 \
        --max-levels 12 --out out/map_custom.json
    lfe build-states --runner rendered --starts 40 --max-levels 2 --out out/map_rendered.json
    lfe build-states --noise-from datasets/reference/reference_clean --out out/map_noisy.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lfe_tools.cli.arguments import (
    default_of,
    nonnegative_int,
    positive_int,
    positive_probability,
)
from lfe_tools.training.build import (
    PARAMS,
    SEARCH_SWITCHES,
    build,
    format_build,
    parse_difficulty,
)
from lfe_vision.progress import cli_progress


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``build-states`` subcommand."""
    p = sub.add_parser(
        "build-states",
        help="build a state map (paper Section 3.2)",
        description=__doc__.splitlines()[0],
    )
    p.add_argument(
        "--runner",
        choices=("fast", "rendered"),
        default=default_of(build, "runner"),
        help="fast: batched trials on exact features; rendered: frames through perception",
    )
    p.add_argument(
        "--mode",
        choices=("paper", "split"),
        help="paper: one ellipsoid per action, key and level; split: a few where one is not convex",
    )
    p.add_argument("--out", type=Path, required=True, help="where to write the state map (JSON)")
    p.add_argument("--seed", type=nonnegative_int)
    p.add_argument("--starts", type=positive_int, help="start placements per level")
    p.add_argument("--max-levels", type=positive_int)
    p.add_argument(
        "--precision", type=positive_probability, help="precision target of both-in-view states"
    )
    p.add_argument(
        "--partial-precision", type=positive_probability, help="precision target of partial views"
    )
    p.add_argument("--max-split", type=positive_int, help="split mode: most ellipsoids per action")
    p.add_argument(
        "--difficulty",
        type=parse_difficulty,
        help="LEM start schedule, one KIND:LO-HI per level (KIND: visible, turned, orbit, "
        "spun, detour, unseen, anywhere; a bare LO-HI is visible), e.g. "
        "0-0.4,0-1,orbit:0-1,anywhere:0-1; the last entry holds for every later level",
    )
    p.add_argument(
        "--coverage",
        choices=("closed_loop", "states"),
        help="stop measure: closed_loop = share of feasible starts from which the map shoots, "
        "with every view kind's geometric coverage; states = the geometric ones (the paper's)",
    )
    p.add_argument("--coverage-target", type=positive_probability, help="stop at this coverage")
    p.add_argument(
        "--coverage-samples",
        type=positive_int,
        help="feasible starts of each kind the coverage is measured on",
    )
    p.add_argument(
        "--memory",
        action=argparse.BooleanOptionalAction,
        help="states over memory (what left the view: the robot's own commands since) in the "
        "levels whose starts the robot reached by driving or remembers nothing of "
        "(spun, detour, unseen, anywhere)",
    )
    p.add_argument(
        "--pilot",
        type=positive_probability,
        metavar="SHARE",
        help="from level 2 on, run this share of a level's starts first and abandon the level "
        "when none succeeds or their states lower the closed-loop success (default 1: no pilot)",
    )
    for flag, text in SEARCH_SWITCHES:
        p.add_argument(flag, action=argparse.BooleanOptionalAction, help=text)
    p.add_argument("--policy", type=Path, help="JSON of PolicyConfig fields the trials verify with")
    p.add_argument("--perception", type=Path, help="PerceptionConfig JSON (rendered runner)")
    p.add_argument(
        "--noise-from",
        type=Path,
        metavar="DATASET",
        help="fast runner: add perception-like feature noise, fitted by running perception "
        "(--perception, or the default) on this dataset's frames against its ground truth",
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON at the end")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted build from OUT.partial.json (otherwise it starts afresh)",
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Build the map and print the report."""
    summary = build(
        args.out,
        runner=args.runner,
        policy=args.policy,
        perception=args.perception,
        noise_from=args.noise_from,
        progress=cli_progress(),
        resume=args.resume,
        **{k: getattr(args, k) for k in PARAMS},
    )
    print(format_build(summary))
    if args.json:
        print(json.dumps(summary, indent=2))
    return 0
