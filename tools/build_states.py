"""``lfe build-states``: build a state map by the paper's algorithm and save it.

Prints the per-level report as it goes (trials, successes, states per view, coverage, search
steps). The build runs both-in-view levels, then partial-view levels (``--difficulty``: the
start schedule), and stops when its coverage reaches ``--coverage-target`` (closed loop from
feasible starts and geometric per view kind), when a level of the schedule's last kind adds
nothing, or after ``--max-levels``. Every option left out takes the builder's default
(``lfe_vision.states.builder.StateSpaceBuilder``). The map records the ``PolicyConfig`` its
trials were verified with (``--policy``; by default no rule: ``fallback="map"``).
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
import sys
import time
from pathlib import Path
from typing import Any

#: Start kinds a schedule entry may name (``KIND:LO-HI``; a bare ``LO-HI`` is ``visible``).
KINDS = ("visible", "turned", "orbit", "anywhere")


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
        help="paper: one ellipsoid per action, key and level; split: a few where one is not convex",
    )
    p.add_argument("--out", type=Path, required=True, help="where to write the state map (JSON)")
    p.add_argument("--seed", type=_nonnegative_int)
    p.add_argument("--starts", type=_positive_int, help="start placements per level")
    p.add_argument("--max-levels", type=_positive_int)
    p.add_argument("--precision", type=float, help="precision target of both-in-view states")
    p.add_argument("--partial-precision", type=float, help="precision target of partial views")
    p.add_argument("--max-split", type=_positive_int, help="split mode: most ellipsoids per action")
    p.add_argument(
        "--difficulty",
        type=parse_difficulty,
        help="LEM start schedule, one KIND:LO-HI per level (KIND: visible, turned, orbit, "
        "anywhere; a bare LO-HI is visible), e.g. 0-0.4,0-1,orbit:0-1,anywhere:0-1; the "
        "last entry holds for every later level",
    )
    p.add_argument(
        "--coverage",
        choices=("closed_loop", "states"),
        help="stop measure: closed_loop = share of feasible starts from which the map shoots, "
        "with every view kind's geometric coverage; states = the geometric ones (the paper's)",
    )
    p.add_argument("--coverage-target", type=float, help="stop at this coverage")
    p.add_argument(
        "--coverage-samples",
        type=_positive_int,
        help="feasible starts of each kind the coverage is measured on",
    )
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


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def _nonnegative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text}")
    return value


def parse_difficulty(text: str) -> tuple[tuple[str, float, float], ...]:
    """``"0-0.4,orbit:0-1"`` -> ``(("visible", 0.0, 0.4), ("orbit", 0.0, 1.0))``.

    Raises ``argparse.ArgumentTypeError`` naming a bad entry.
    """
    schedule = []
    for part in text.split(","):
        kind, _, rng = part.strip().rpartition(":")
        kind = kind or "visible"
        lo, sep, hi = rng.partition("-")
        try:
            lo_hi = (float(lo), float(hi))
        except ValueError:
            lo_hi = None
        if kind not in KINDS or not sep or lo_hi is None or not 0.0 <= lo_hi[0] <= lo_hi[1] <= 1:
            raise argparse.ArgumentTypeError(
                f"schedule entry {part.strip()!r} is not [KIND:]LO-HI with KIND in {KINDS} "
                "and 0 <= LO <= HI <= 1"
            )
        schedule.append((kind, *lo_hi))
    return tuple(schedule)


#: ``build`` keyword -> ``StateSpaceBuilder`` hyperparameter.
_PARAMS = {
    "mode": "mode",
    "seed": "seed",
    "starts": "starts_per_level",
    "max_levels": "max_levels",
    "precision": "precision_target",
    "partial_precision": "partial_precision",
    "max_split": "max_split",
    "difficulty": "difficulty_schedule",
    "coverage": "coverage",
    "coverage_target": "coverage_target",
    "coverage_samples": "coverage_samples",
}


def build(
    out: Path,
    *,
    runner: str = "fast",
    policy: Path | dict | None = None,
    perception: Path | None = None,
    noise_from: Path | None = None,
    progress=None,
    resume: bool = False,
    **params: Any,
) -> dict:
    """Build, save and return a summary (path, states, search steps, coverage, levels).

    ``params``: builder settings by their CLI names (``starts``, ``max_levels``, ``precision``,
    ``difficulty``, ...; see ``_PARAMS``); a missing or None one takes the builder's default.
    """
    from lfe_vision.control import PolicyConfig
    from lfe_vision.errors import ConfigError
    from lfe_vision.jsonfile import read_json
    from lfe_vision.states.builder import StateSpaceBuilder
    from sim_render.harness.feature_noise import FeatureNoise
    from sim_render.harness.runners import FastTrialRunner, RenderedTrialRunner

    unknown = sorted(set(params) - set(_PARAMS))
    if unknown:
        raise ConfigError(f"unknown build settings {unknown}; known: {sorted(_PARAMS)}")
    kwargs = {_PARAMS[k]: v for k, v in params.items() if v is not None}
    if isinstance(policy, Path):
        policy = read_json(policy, what="PolicyConfig file", error=ConfigError)
    policy_config = PolicyConfig.from_dict(policy, "--policy") if policy else PolicyConfig()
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
        trial_runner = RenderedTrialRunner(perception=p, policy=policy_config)
    else:
        trial_runner = FastTrialRunner(noise=noise, policy=policy_config)
    checkpoint = checkpoint_path(out)
    if not resume:
        checkpoint.unlink(missing_ok=True)
    t0 = time.perf_counter()
    try:
        builder = StateSpaceBuilder(progress=progress, **kwargs).fit(
            trial_runner, checkpoint=checkpoint
        )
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
        "views": smap.view_counts(),
        "search_steps": builder.search_steps_,
        "coverage": builder.coverage_,
        "coverage_measure": builder.coverage,
        "state_coverage": builder.state_coverage_,
        "view_coverage": builder.view_coverage_,
        "coverage_steps": builder.coverage_steps_,
        "stopped_because": builder.stopped_because_,
        "policy_config": policy_config.to_dict(),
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
        policy=args.policy,
        perception=args.perception,
        noise_from=args.noise_from,
        progress=lambda line: print(line, file=sys.stderr, flush=True),
        resume=args.resume,
        **{k: getattr(args, k) for k in _PARAMS},
    )
    views = ", ".join(f"{k} {v}" for k, v in summary["views"].items())
    geo = ", ".join(f"{k} {v:.0%}" for k, v in summary["view_coverage"].items())
    print(
        f"{summary['n_states']} states ({views}), {summary['search_steps']:,} search steps "
        f"(coverage checks {summary['coverage_steps']:,}), coverage {summary['coverage']:.1%} "
        f"({summary['coverage_measure']}; views {geo}), stopped: {summary['stopped_because']}, "
        f"{summary['wall_seconds']:.0f} s -> {summary['path']}"
    )
    for lv in summary["levels"]:
        acts = ", ".join(
            f"{s['action']}@{s['key']} (prec {s['precision']:.2f}, recall {s['recall']:.2f})"
            for s in lv["states"]
        )
        print(
            f"  S{lv['level']} ({lv['kind']}): {len(lv['states'])} states [{acts or '-'}] "
            f"coverage {lv['coverage']:.1%}, {lv['successes']}/{lv['trials']} trials ok, "
            f"{lv['search_steps']:,} steps"
        )
    if args.json:
        print(json.dumps(summary, indent=2))
    return 0
