"""``lfe bench TARGET [--json]``: speed benchmarks, median of repeated runs, written as JSON.

Each target compares against a baseline measured in the same run (a ratio), because these
machines are shared and noisy. Targets live in ``bench_<target>.py`` beside this module and
expose ``run(args) -> dict``.

Examples::

    lfe bench sim --json
    lfe bench sim --json --out out/bench_sim.json
"""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path

#: Benchmark targets: name -> module (in lfe_vision.tools) providing ``run(args) -> dict``.
TARGETS = {
    "sim": "bench_sim",
    "states": "bench_states",
    "dataset": "bench_dataset",
    "perception": "bench_perception",
}


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``bench`` subcommand."""
    p = sub.add_parser("bench", help="speed benchmarks (JSON)", description=__doc__.splitlines()[0])
    p.add_argument("target", choices=sorted(TARGETS), help="what to measure")
    p.add_argument("--json", action="store_true", help="print one JSON object (default: a table)")
    p.add_argument("--out", type=Path, help="also write the JSON to this file")
    p.add_argument("--repeats", type=int, default=5, help="repeated runs; the median is reported")
    p.add_argument("--quick", action="store_true", help="smaller workloads (for tests)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Run one benchmark target and print its result."""
    result = importlib.import_module(f"lfe_vision.tools.{TARGETS[args.target]}").run(args)
    text = json.dumps(result, indent=2, sort_keys=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    if args.json:
        print(text)
    else:
        for key, value in result.items():
            print(f"{key:>28}: {value}")
    return 0
