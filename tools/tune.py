"""``lfe tune``: fit the perception's colour boxes to rendered frames and their segmentation.

Renders a seeded evaluation frame set (``sim_render.frameset``: varied placements including
partly visible balls and goals, light and colour randomisation, pixel noise), fits the ball and
goal HSV boxes to the segmentation labels (``lfe_vision.perception.tuning``), writes the tuned
``PerceptionConfig`` as JSON and prints the per-feature error (median, p95, max) against the
exact ground truth before and after. With ``--rrd`` it also writes a Rerun recording: per frame
the image, both masks, the ball's edge points and fitted outline, the pole segments, and the
feature values (perceived and true) over time.

Examples::

    lfe tune --out out/perception.json
    lfe tune --frames 300 --seed 1 --out out/perception.json --rrd out/tune.rrd
    lfe tune --config my.json --out out/tuned.json --json
    lfe tune --dataset datasets/reference/reference_clean --out out/perception.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``tune`` subcommand."""
    p = sub.add_parser(
        "tune",
        help="fit the perception colour thresholds to rendered, labelled frames",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--out", type=Path, required=True, help="tuned PerceptionConfig JSON to write")
    p.add_argument("--frames", type=int, default=300, help="frames to render (default 300)")
    p.add_argument("--seed", type=int, default=0, help="seed of the frame set (default 0)")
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
        "--json", action="store_true", help="print the result as JSON instead of a table"
    )
    p.set_defaults(func=main)


def _evaluate(perception: Any, frames: np.ndarray, truth: np.ndarray) -> dict[str, Any]:
    from lfe_vision.perception.evaluate import error_table, visibility_agreement

    perceived = np.array([perception.measure(f).vector() for f in frames])
    return {
        "errors": error_table(perceived, truth),
        "visibility": visibility_agreement(perceived, truth),
    }


def write_rrd(path: Path, frameset: Any, perception: Any) -> Path:
    """Rerun recording of every frame's stages (``lfe_vision.perception.viz``); returns the path."""
    import rerun as rr

    from lfe_vision.perception.viz import log_debug

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("lfe_tune", recording_id=f"tune-{frameset.seed}")
    rec.save(str(path))
    rec.log(
        "perception/image/ball_mask",
        rr.AnnotationContext([(1, "ball", (255, 40, 40))]),
        static=True,
    )
    rec.log(
        "perception/image/goal_mask",
        rr.AnnotationContext([(2, "goal", (40, 80, 255))]),
        static=True,
    )
    for i, frame in enumerate(frameset.frames):
        rec.set_time("frame", sequence=i)
        log_debug(rec, frame, perception.debug(frame), truth=frameset.truth[i])
    rec.flush(timeout_sec=30.0)
    rec.disconnect()
    return path


def tune(
    *,
    out: Path,
    frames: int = 300,
    seed: int = 0,
    config: Path | None = None,
    rrd: Path | None = None,
    dataset: Path | None = None,
) -> dict[str, Any]:
    """Render, fit, evaluate, write; returns what it wrote and the before/after errors."""
    from lfe_vision.errors import ConfigError
    from lfe_vision.perception import Perception, PerceptionConfig
    from lfe_vision.perception.tuning import fit_colours
    from sim_render.frameset import render_frameset

    if frames < 1:
        raise ConfigError(f"--frames must be >= 1, got {frames}")
    start = PerceptionConfig.load(config) if config else PerceptionConfig()
    if dataset is not None:
        from lfe_vision.dataset import Dataset, load_arrays

        fs = load_arrays(Dataset.open(dataset), frames=frames, segmentation=True)
    else:
        fs = render_frameset(frames, seed=seed)
    tuned = fit_colours(fs.frames, fs.segmentation, start)
    before = _evaluate(Perception(start), fs.frames, fs.truth)
    after = _evaluate(Perception(tuned), fs.frames, fs.truth)
    written = tuned.save(out)
    result: dict[str, Any] = {
        "config": str(written),
        "frames": len(fs.frames),
        "seed": fs.seed,
        "ball_hsv": tuned.to_dict()["ball_hsv"],
        "goal_hsv": tuned.to_dict()["goal_hsv"],
        "before": before,
        "after": after,
    }
    if dataset is not None:
        result["dataset"] = str(dataset)
    if rrd is not None:
        result["rrd"] = str(write_rrd(rrd, fs, Perception(tuned)))
    return result


def format_result(result: dict[str, Any]) -> str:
    """The before/after table and the files written."""
    from lfe_vision.perception.evaluate import format_table

    lines = [
        f"tuned on {result['frames']} rendered frames (seed {result['seed']})",
        f"ball_hsv {result['ball_hsv']}",
        f"goal_hsv {result['goal_hsv']}",
        "",
        format_table({"before": result["before"]["errors"], "after": result["after"]["errors"]}),
        "",
        "visibility right (ball, goal, both): before "
        + ", ".join(f"{result['before']['visibility'][k]:.4f}" for k in ("ball", "goal", "both"))
        + "; after "
        + ", ".join(f"{result['after']['visibility'][k]:.4f}" for k in ("ball", "goal", "both")),
        f"wrote {result['config']}",
    ]
    if "rrd" in result:
        lines.append(f"wrote {result['rrd']} (open it with: rerun {result['rrd']})")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    """Run ``lfe tune``."""
    result = tune(
        out=args.out,
        frames=args.frames,
        seed=args.seed,
        config=args.config,
        rrd=args.rrd,
        dataset=args.dataset,
    )
    print(json.dumps(result, indent=2, sort_keys=True) if args.json else format_result(result))
    return 0
