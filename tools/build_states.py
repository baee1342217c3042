"""``lfe build-states``: build a state map by the paper's algorithm and save it.

Prints the per-level report as it goes (trials, successes, states, coverage, search steps).
The build stops when its coverage reaches ``--coverage-target`` (default: the map shoots from
95 % of 500 seeded feasible starts, ``--coverage closed_loop``), a level adds nothing, or after
``--max-levels``.
Progress is saved after every level to ``OUT.partial.json``; after an interruption,
``--resume`` continues from there (same settings, same map as an uninterrupted build).

Examples::

    lfe build-states --out out/map.json
    lfe build-states --out out/map.json --resume     # after Ctrl-C: continue where it stopped
    lfe build-states --mode split --starts 400 --out out/map_split.json --seed 1
    lfe build-states --mode split --max-split 6 --max-levels 16 --starts 800 \
        --difficulty 0-0.4,0-0.7,0-1,0.4-1 --out out/map_split_hard.json   # the best map
    lfe build-states --runner rendered --starts 40 --max-levels 2 --out out/map_rendered.json
    lfe build-states --noise-from datasets/reference/reference_clean --out out/map_noisy.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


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
        default="fast",
        help="fast: batched trials on exact features; rendered: frames through perception",
    )
    p.add_argument(
        "--mode",
        choices=("paper", "split"),
        default="paper",
        help="paper: one ellipsoid per action and level; split: a few where one is not convex",
    )
    p.add_argument("--out", type=Path, required=True, help="where to write the state map (JSON)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--starts", type=int, default=300, help="start placements per level")
    p.add_argument("--max-levels", type=int, default=8)
    p.add_argument("--precision", type=float, default=0.9, help="precision target per state")
    p.add_argument(
        "--max-split", type=int, default=3, help="split mode: most ellipsoids per action and level"
    )
    p.add_argument(
        "--difficulty",
        type=parse_difficulty,
        default=DEFAULT_DIFFICULTY,
        help="LEM schedule: start difficulty range per level, e.g. 0-0.4,0-0.7,0-1 "
        "(the last range holds for every later level)",
    )
    p.add_argument(
        "--coverage",
        choices=("closed_loop", "states"),
        default="closed_loop",
        help="stop measure: closed_loop = share of feasible starts from which the map shoots; "
        "states = share of their first views inside a state (the paper's, geometric)",
    )
    p.add_argument("--coverage-target", type=float, default=0.95, help="stop at this coverage")
    p.add_argument(
        "--coverage-samples",
        type=int,
        default=500,
        help="feasible starts the coverage is measured on (fewer for the rendered runner)",
    )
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


DEFAULT_DIFFICULTY = ((0.0, 0.4), (0.0, 0.7), (0.0, 1.0))


def parse_difficulty(text: str) -> tuple[tuple[float, float], ...]:
    """``"0-0.4,0-1"`` -> ``((0.0, 0.4), (0.0, 1.0))``, with an error naming a bad range."""
    schedule = []
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            lo_hi = (float(lo), float(hi))
        except ValueError:
            lo_hi = None
        if not sep or lo_hi is None or not 0.0 <= lo_hi[0] <= lo_hi[1] <= 1.0:
            raise argparse.ArgumentTypeError(
                f"difficulty range {part.strip()!r} is not LO-HI with 0 <= LO <= HI <= 1"
            )
        schedule.append(lo_hi)
    return tuple(schedule)


def build(
    out: Path,
    *,
    runner: str = "fast",
    mode: str = "paper",
    seed: int = 0,
    starts: int = 300,
    max_levels: int = 8,
    precision: float = 0.9,
    max_split: int = 3,
    difficulty: tuple[tuple[float, float], ...] = DEFAULT_DIFFICULTY,
    coverage: str = "closed_loop",
    coverage_target: float = 0.95,
    coverage_samples: int = 500,
    perception: Path | None = None,
    noise_from: Path | None = None,
    progress=None,
    resume: bool = False,
) -> dict:
    """Build, save and return a summary (path, states, search steps, coverage, levels)."""
    from lfe_vision.errors import ConfigError
    from lfe_vision.states.builder import StateSpaceBuilder
    from sim_render.feature_noise import FeatureNoise
    from sim_render.runners import FastTrialRunner, RenderedTrialRunner

    noise = None
    if noise_from is not None:
        if runner != "fast":
            raise ConfigError("--noise-from is for the fast runner (rendered trials perceive)")
        from lfe_vision.perception import Perception, PerceptionConfig

        p = Perception(PerceptionConfig.load(perception) if perception else None)
        noise = FeatureNoise.from_dataset(noise_from, frames=None, perception=p)
    if runner == "rendered":
        from lfe_vision.perception import Perception, PerceptionConfig

        p = Perception(PerceptionConfig.load(perception) if perception else None)
        trial_runner = RenderedTrialRunner(perception=p)
    else:
        trial_runner = FastTrialRunner(noise=noise)
    checkpoint = checkpoint_path(out)
    if not resume:
        checkpoint.unlink(missing_ok=True)
    t0 = time.perf_counter()
    try:
        builder = StateSpaceBuilder(
            mode=mode,
            starts_per_level=starts,
            max_levels=max_levels,
            precision_target=precision,
            max_split=max_split,
            difficulty_schedule=tuple(difficulty),
            coverage=coverage,
            coverage_target=coverage_target,
            coverage_samples=coverage_samples,
            seed=seed,
            progress=progress,
        ).fit(trial_runner, checkpoint=checkpoint)
    finally:
        trial_runner.close()
    smap = builder.state_map_
    smap.metadata.update({"runner": runner, "wall_seconds": time.perf_counter() - t0})
    if noise is not None:
        smap.metadata["feature_noise"] = noise.to_dict()
    smap.save(out)
    return {
        "path": str(out),
        "n_states": len(smap),
        "search_steps": builder.search_steps_,
        "coverage": builder.coverage_,
        "coverage_measure": coverage,
        "state_coverage": builder.state_coverage_,
        "coverage_steps": builder.coverage_steps_,
        "stopped_because": builder.stopped_because_,
        "wall_seconds": smap.metadata["wall_seconds"],
        "levels": smap.metadata["levels"],
    }


def checkpoint_path(out: Path) -> Path:
    """Where an interrupted build of ``out`` keeps its progress."""
    out = Path(out)
    return out.with_name(out.stem + ".partial.json")


def main(args: argparse.Namespace) -> int:
    """Build the map and print the report."""
    summary = build(
        args.out,
        runner=args.runner,
        mode=args.mode,
        seed=args.seed,
        starts=args.starts,
        max_levels=args.max_levels,
        precision=args.precision,
        max_split=args.max_split,
        difficulty=args.difficulty,
        coverage=args.coverage,
        coverage_target=args.coverage_target,
        coverage_samples=args.coverage_samples,
        perception=args.perception,
        noise_from=args.noise_from,
        progress=lambda line: print(line, file=sys.stderr, flush=True),
        resume=args.resume,
    )
    print(
        f"{summary['n_states']} states, {summary['search_steps']:,} search steps, "
        f"coverage {summary['coverage']:.1%} ({summary['coverage_measure']}; states "
        f"{summary['state_coverage']:.1%}), stopped: {summary['stopped_because']}, "
        f"{summary['wall_seconds']:.0f} s -> {summary['path']}"
    )
    for lv in summary["levels"]:
        acts = ", ".join(
            f"{s['action']} (prec {s['precision']:.2f}, recall {s['recall']:.2f})"
            for s in lv["states"]
        )
        print(
            f"  S{lv['level']}: {len(lv['states'])} states [{acts or '-'}] "
            f"coverage {lv['coverage']:.1%} (states {lv.get('state_coverage', 0.0):.1%}), "
            f"{lv['successes']}/{lv['trials']} trials ok, {lv['search_steps']:,} steps"
        )
    if args.json:
        print(json.dumps(summary, indent=2))
    return 0
