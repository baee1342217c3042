"""``lfe tune``: fit the perception's colour boxes to rendered frames and their segmentation.

Renders a seeded evaluation frame set (``sim_render.frameset``: varied placements including
partly visible balls and goals, light and colour randomisation, pixel noise), fits the ball and
goal HSV boxes to the segmentation labels (``lfe_vision.perception.tuning``), writes the tuned
``PerceptionConfig`` as JSON and prints the per-feature error (median, p95, max) against the
exact ground truth before and after. With ``--rrd`` it also writes a Rerun recording: per frame
the image, both masks, the ball's edge points and fitted outline, the pole segments, and the
feature values (perceived and true) over time. The work: ``lfe_tools.experiments.tune.tune``.

Examples::

    lfe tune --out out/perception.json
    lfe tune --frames 300 --seed 1 --out out/perception.json --rrd out/tune.rrd
    lfe tune --config my.json --out out/tuned.json --json
    lfe tune --dataset datasets/reference/reference_clean --out out/perception.json
    lfe tune --appearance randomized --held-out all --out out/tuned.json --report out/tune.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lfe_tools.cli.arguments import default_of, nonnegative_int, positive_int
from lfe_tools.experiments.tune import format_result, tune
from lfe_vision.progress import cli_progress


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``tune`` subcommand."""
    p = sub.add_parser(
        "tune",
        help="fit the perception colour thresholds to rendered, labelled frames",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--out", type=Path, required=True, help="tuned PerceptionConfig JSON to write")
    p.add_argument(
        "--frames",
        type=positive_int,
        default=default_of(tune, "frames"),
        help="frames to render (default %(default)s)",
    )
    p.add_argument(
        "--seed",
        type=nonnegative_int,
        default=default_of(tune, "seed"),
        help="seed of the frame set (default %(default)s)",
    )
    p.add_argument(
        "--config", type=Path, help="PerceptionConfig JSON to start from (default: built-in)"
    )
    p.add_argument("--rrd", type=Path, help="also write a Rerun recording of every frame's stages")
    p.add_argument(
        "--dataset",
        type=Path,
        help="tune on up to --frames frames of a dataset with segmentation instead",
    )
    p.add_argument(
        "--appearance",
        help="appearance preset of the rendered tuning frames (e.g. randomized)",
    )
    p.add_argument(
        "--held-out",
        metavar="PRESET",
        help="also score the starting and the tuned config on this preset's (or all) "
        "held-out frames",
    )
    p.add_argument(
        "--held-out-frames",
        type=positive_int,
        default=default_of(tune, "held_out_frames"),
        help="held-out frames per preset (default %(default)s)",
    )
    p.add_argument(
        "--floor-only",
        action="store_true",
        help="learn only the floor priors of cut balls and poles from the frames' whole balls "
        "and poles (no labels); keep every other value of the starting config",
    )
    p.add_argument("--report", type=Path, help="also write the result as JSON to this file")
    p.add_argument(
        "--json", action="store_true", help="print the result as JSON instead of a table"
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Run ``lfe tune``."""
    result = tune(
        out=args.out,
        frames=args.frames,
        seed=args.seed,
        config=args.config,
        rrd=args.rrd,
        dataset=args.dataset,
        appearance=args.appearance,
        held_out=args.held_out,
        held_out_frames=args.held_out_frames,
        floor_only=args.floor_only,
        report=args.report,
        progress=cli_progress(),
    )
    print(json.dumps(result, indent=2, sort_keys=True) if args.json else format_result(result))
    return 0
