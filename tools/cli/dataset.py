"""``lfe dataset``: make, verify, summarise, replay, view and export rendered datasets.

The format is described in ``datasets/README.md``. The work: ``make`` is
``lfe_tools.data.dataset_writer.make_dataset``, ``export`` is
``lfe_tools.data.dataset_export.export``, the others are ``lfe_vision.dataset`` functions::

    lfe dataset make datasets/recipes/random_walk.toml --out out/random_walk [--resume]
    lfe dataset verify out/random_walk            # exit status 1 when anything is wrong
    lfe dataset replay datasets/reference/reference_clean --config perception.json --json  # info
    lfe dataset view datasets/reference/reference_clean --rrd out/reference.rrd
    lfe dataset export datasets/reference/reference_clean --format coco --out out/coco  # lerobot
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from lfe_tools.cli.arguments import index_list, positive_int
from lfe_tools.running.execution import BACKENDS, make_backend
from lfe_vision.progress import cli_progress


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``dataset`` subcommand and its actions."""
    p = sub.add_parser(
        "dataset",
        help="rendered datasets: make, verify, info, replay, view, export",
        description=__doc__.splitlines()[0],
    )
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")

    m = actions.add_parser("make", help="render a dataset from a recipe")
    m.add_argument("recipe", type=Path, help="recipe file (.toml or .json), see datasets/recipes/")
    m.add_argument("--out", type=Path, required=True, help="dataset folder to write")
    m.add_argument("--workers", type=positive_int, help="worker processes (default: all cores)")
    m.add_argument("--resume", action="store_true", help="finish an interrupted run in --out")
    m.add_argument("--backend", choices=BACKENDS, default="local", help="docs/cluster.md")
    m.add_argument("--address", help="ray: join this cluster (default $RAY_ADDRESS; else local)")
    m.add_argument("--quiet", action="store_true", help="no progress lines")
    m.add_argument("--json", action="store_true", help="print a JSON summary")
    m.set_defaults(func=cmd_make)

    v = actions.add_parser("verify", help="check schema, checksums, frame counts and tables")
    v.add_argument("dir", type=Path)
    v.add_argument("--json", action="store_true", help="print a JSON report")
    v.set_defaults(func=cmd_verify)

    i = actions.add_parser("info", help="counts, outcomes, feature ranges")
    i.add_argument("dir", type=Path)
    i.add_argument("--json", action="store_true", help="print JSON")
    i.set_defaults(func=cmd_info)

    r = actions.add_parser("replay", help="run perception over the frames, error vs ground truth")
    r.add_argument("dir", type=Path)
    r.add_argument("--config", type=Path, help="perception config JSON (default: built-in)")
    r.add_argument("--json", action="store_true", help="print JSON")
    r.set_defaults(func=cmd_replay)

    w = actions.add_parser("view", help="write a Rerun recording (.rrd) of the episodes")
    w.add_argument("dir", type=Path)
    w.add_argument("--rrd", type=Path, required=True, help="recording file to write")
    w.add_argument("--episodes", type=index_list, help="comma-separated episode indices")
    w.add_argument("--config", type=Path, help="perception config JSON (default: built-in)")
    w.add_argument("--no-perception", action="store_true", help="ground truth only")
    w.add_argument("--raw", action="store_true", help="raw frames instead of JPEG in the recording")
    w.set_defaults(func=cmd_view)

    e = actions.add_parser("export", help="as COCO (detectors) or LeRobot v3 (policies)")
    e.add_argument("dir", type=Path)
    e.add_argument("--format", choices=("coco", "lerobot"), required=True)
    e.add_argument("--out", type=Path, required=True, help="new folder to write")
    e.add_argument("--quiet", action="store_true", help="no progress lines")
    e.add_argument("--json", action="store_true", help="print a JSON summary")
    e.set_defaults(func=cmd_export)


def _perception(config: Path | None) -> Any:
    from lfe_vision.perception import Perception, PerceptionConfig

    return Perception(PerceptionConfig.load(config) if config else PerceptionConfig())


def cmd_make(args: argparse.Namespace) -> int:
    """Validate the recipe (before any rendering), then render the dataset."""
    from lfe_tools.data.dataset_writer import format_make, make_dataset
    from lfe_tools.data.recipe import load_recipe

    recipe, backend = load_recipe(args.recipe), make_backend(args.backend, args.address)
    opts = {"workers": args.workers, "resume": args.resume, "backend": backend}
    result = make_dataset(recipe, args.out, progress=cli_progress(args.quiet), **opts)
    print(json.dumps(result.to_dict(), indent=2) if args.json else format_make(result))
    return 0


def cmd_verify(args: argparse.Namespace) -> int:
    """Check everything; exit status 1 when any problem is found."""
    from lfe_vision.dataset.verify import format_report, verify_dataset

    report = verify_dataset(args.dir)
    print(json.dumps(report.to_dict(), indent=2) if args.json else format_report(report))
    return 0 if report.ok else 1


def cmd_info(args: argparse.Namespace) -> int:
    """Print the summary of a dataset."""
    from lfe_vision.dataset import Dataset, dataset_info
    from lfe_vision.dataset.summary import format_info

    info = dataset_info(Dataset.open(args.dir))
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """Run perception over the stored frames and print the per-feature error table."""
    from lfe_vision.dataset import Dataset
    from lfe_vision.dataset.replay import format_replay, replay_dataset

    result = replay_dataset(Dataset.open(args.dir), _perception(args.config))
    print(json.dumps(result.to_dict(), indent=2) if args.json else format_replay(result))
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    """Write the Rerun recording."""
    from lfe_vision.dataset import Dataset
    from lfe_vision.dataset.view import export_rerun

    path = export_rerun(
        Dataset.open(args.dir),
        args.rrd,
        episodes=args.episodes,
        perception=None if args.no_perception else _perception(args.config),
        jpeg_quality=None if args.raw else 90,
    )
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB); open it with: rerun {path}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """Check the source, then write the export (docs/datasets.md)."""
    from lfe_tools.data.dataset_export import export, format_export

    result = export(args.dir, args.format, args.out, progress=cli_progress(args.quiet))
    print(json.dumps(result, indent=2) if args.json else format_export(result))
    return 0
