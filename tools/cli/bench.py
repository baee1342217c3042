"""``lfe bench TARGET [--json]``: speed benchmarks, median of repeated runs, written as JSON.

Each target compares against a baseline measured in the same run (a ratio), because these
machines are shared and noisy. Targets live in ``tools/bench_<target>.py`` and
expose ``run(settings) -> dict``; ``lfe_tools.benchmarks.benchmarks`` dispatches to them.

Examples::

    lfe bench sim --json
    lfe bench sim --json --out out/bench_sim.json
    lfe bench dataset --backend ray --json     # docs/cluster.md
    lfe bench reproduce --backend ray --json   # docs/cluster.md
    lfe bench export --format lerobot --json   # docs/datasets.md
    lfe bench perception --appearance all --perception out/tuned.json --json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lfe_tools.benchmarks.benchmarks import TARGETS, format_benchmark, run_benchmark
from lfe_tools.cli.arguments import default_of, positive_int
from lfe_tools.running.execution import BACKENDS
from lfe_vision.progress import cli_progress
from sim_render.presets import PRESET_NAMES


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``bench`` subcommand."""
    p = sub.add_parser("bench", help="speed benchmarks (JSON)", description=__doc__.splitlines()[0])
    p.add_argument("target", choices=sorted(TARGETS), help="what to measure")
    p.add_argument("--json", action="store_true", help="print one JSON object (default: a table)")
    p.add_argument("--out", type=Path, help="also write the JSON to this file")
    p.add_argument(
        "--repeats",
        type=positive_int,
        default=default_of(run_benchmark, "repeats"),
        help="repeated runs; the median is reported",
    )
    p.add_argument("--quick", action="store_true", help="smaller workloads (for tests)")
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default=default_of(run_benchmark, "backend"),
        help="dataset, reproduce: ray vs local (docs/cluster.md)",
    )
    p.add_argument("--format", choices=("coco", "lerobot"), help="export: the format (coco)")
    p.add_argument(
        "--appearance",
        choices=(*PRESET_NAMES, "all"),
        help="perception: per-condition accuracy on this preset (with studio) or on all",
    )
    p.add_argument(
        "--perception",
        type=Path,
        metavar="CONFIG",
        help="perception: also measure this PerceptionConfig JSON beside the default config",
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Run one benchmark target and print its result."""
    result = run_benchmark(
        args.target,
        repeats=args.repeats,
        quick=args.quick,
        out=args.out,
        backend=args.backend,
        format=args.format,
        appearance=args.appearance,
        perception=args.perception,
        progress=cli_progress(),
    )
    print(json.dumps(result, indent=2, sort_keys=True) if args.json else format_benchmark(result))
    return 0
