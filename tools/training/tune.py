"""Fit the perception's colour boxes to rendered (or dataset) frames (``lfe tune``).

Renders a seeded frame set (``sim_render.frameset``) or reads one from a dataset, fits the
ball and goal HSV boxes (``lfe_vision.perception.tuning``), writes the tuned config, measures
the per-feature error before and after, and optionally writes a Rerun recording.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lfe_vision.outputs import locks_outputs
from lfe_vision.rrd import rrd_file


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
    with rrd_file(path, "lfe_tune", recording_id=f"tune-{frameset.seed}") as rec:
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
    return path


@locks_outputs(out="file", rrd="file")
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
