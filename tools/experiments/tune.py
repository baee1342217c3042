"""Fit a perception config to rendered (or dataset) frames (``lfe tune``).

Renders a seeded frame set (``sim_render.frameset``, optionally of an appearance preset) or
reads one from a dataset, fits the ball and goal HSV boxes and picks the goal's shape checks
(``lfe_vision.perception.tuning.fit_config``), writes the tuned config, measures the per-feature
error before and after, and optionally writes a Rerun recording. With ``held_out`` it also
scores the starting and the tuned config on each preset's held-out frames (seed
``protocol.PRESET_SEED``, never used to tune) by condition
(``perception_conditions.condition_report``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from lfe_vision.outputs import locks_outputs
from lfe_vision.progress import Progress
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


@locks_outputs(out="file", rrd="file", report="file")
def tune(
    *,
    out: Path,
    frames: int = 300,
    seed: int = 0,
    config: Path | None = None,
    rrd: Path | None = None,
    dataset: Path | None = None,
    appearance: str | None = None,
    held_out: str | None = None,
    held_out_frames: int = 300,
    floor_only: bool = False,
    report: Path | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Render, fit, evaluate, write; returns what it wrote and the before/after errors.

    ``appearance``: the preset of the rendered tuning frames (default: the frame set's mild
    randomisation on ``studio``); ``held_out``: a preset name or ``all``, whose held-out frames
    (``held_out_frames`` each) score the starting and the tuned config; ``report``: also write
    the result, with provenance, as JSON there. ``floor_only``: learn only the floor priors of
    balls and poles cut by the border (``floor_prior.with_floor_prior``: from the whole balls
    and poles the starting config finds, no labels), as a robot calibrates its own fixed
    camera. ``progress``: a line per stage (rendering, each few candidates, each held-out preset).
    """
    say = progress or (lambda line: None)
    from lfe_tools.rollouts.protocol import PRESET_SEED
    from lfe_vision.errors import ConfigError
    from lfe_vision.perception import Perception, PerceptionConfig
    from lfe_vision.perception.tuning import fit_config
    from sim_render.frameset import render_frameset
    from sim_render.presets import PRESET_NAMES
    from sim_render.presets import preset as resolve_preset

    if frames < 1:
        raise ConfigError(f"--frames must be >= 1, got {frames}")
    if held_out_frames < 1:
        raise ConfigError(f"--held-out-frames must be >= 1, got {held_out_frames}")
    if dataset is not None and appearance is not None:
        raise ConfigError("--appearance renders the tuning frames: it cannot go with --dataset")
    look = resolve_preset(appearance).name if appearance is not None else None
    presets = None
    if held_out is not None:
        if dataset is None and seed == PRESET_SEED:
            raise ConfigError(f"--seed {seed} is the held-out frames' seed: tune on another one")
        presets = list(PRESET_NAMES) if held_out == "all" else [resolve_preset(held_out).name]
    start = PerceptionConfig.load(config) if config else PerceptionConfig()
    if dataset is not None:
        from lfe_vision.dataset import Dataset, load_arrays

        fs = load_arrays(Dataset.open(dataset), frames=frames, segmentation=True)
    else:
        say(f"rendering {frames} tuning frames (seed {seed}, {look or 'studio'})")
        fs = render_frameset(frames, seed=seed, preset=look)
    if floor_only:
        from lfe_vision.perception.floor_prior import with_floor_prior

        say("learning the floor priors from the whole balls and poles in view")
        tuned, scores = with_floor_prior(start, fs.frames), []
    else:
        tuned, scores = fit_config(fs.frames, fs.segmentation, fs.truth, start, progress=say)
    before = _evaluate(Perception(start), fs.frames, fs.truth)
    after = _evaluate(Perception(tuned), fs.frames, fs.truth)
    written = tuned.save(out)
    result: dict[str, Any] = {
        "config": str(written),
        "frames": len(fs.frames),
        "seed": fs.seed,
        "appearance": look or "studio",
        "ball_hsv": tuned.to_dict()["ball_hsv"],
        "goal_hsv": tuned.to_dict()["goal_hsv"],
        "min_pole_aspect": tuned.min_pole_aspect,
        "min_crossbar_aspect": tuned.min_crossbar_aspect,
        "floor_only": floor_only,
        "ball_floor": tuned.ball_floor,
        "ball_floor_spread": tuned.ball_floor_spread,
        "pole_floor": tuned.pole_floor,
        "candidates": scores,
        "before": before,
        "after": after,
    }
    if dataset is not None:
        result["dataset"] = str(dataset)
        del result["appearance"]
    if presets is not None:
        result["held_out"] = held_out_report(
            start, tuned, presets, held_out_frames, PRESET_SEED, progress=say
        )
        result["held_out_seed"] = PRESET_SEED
        result["held_out_frames"] = held_out_frames
    if rrd is not None:
        result["rrd"] = str(write_rrd(rrd, fs, Perception(tuned)))
    if report is not None:
        from lfe_tools.running.provenance import provenance
        from lfe_vision.jsonfile import write_text_atomic

        result["provenance"] = provenance()
        result["report"] = str(report)
        write_text_atomic(report, json.dumps(result, indent=2, sort_keys=True) + "\n")
    return result


def held_out_report(
    start: Any,
    tuned: Any,
    presets: list[str],
    n: int,
    seed: int,
    progress: Progress | None = None,
) -> dict[str, dict[str, Any]]:
    """Per preset, the condition tables of the starting and the tuned config on ``n`` frames."""
    from lfe_tools.experiments.perception_conditions import condition_report
    from lfe_vision.perception import Perception
    from lfe_vision.progress import Steps
    from sim_render.frameset import render_frameset

    out = {}
    steps = Steps(progress, len(presets), label="held-out presets", unit="presets")
    for name in presets:
        fs = render_frameset(n, seed=seed, segmentation=False, preset=name)
        out[name] = {
            who: condition_report(
                np.array([Perception(cfg).measure(f).vector() for f in fs.frames]), fs
            )
            for who, cfg in (("default", start), ("tuned", tuned))
        }
        steps.advance(note=name)
    return out


def format_result(result: dict[str, Any]) -> str:
    """The before/after table and the files written."""
    from lfe_vision.perception.evaluate import format_table

    lines = [
        f"tuned on {result['frames']} frames (seed {result['seed']}"
        + (f", {result['appearance']})" if "appearance" in result else ")"),
        f"ball_hsv {result['ball_hsv']}",
        f"goal_hsv {result['goal_hsv']}",
        f"min_pole_aspect {result['min_pole_aspect']:g}, "
        f"min_crossbar_aspect {result['min_crossbar_aspect']:g}",
        "",
        format_table({"before": result["before"]["errors"], "after": result["after"]["errors"]}),
        "",
        "visibility right (ball, goal, both): before "
        + ", ".join(f"{result['before']['visibility'][k]:.4f}" for k in ("ball", "goal", "both"))
        + "; after "
        + ", ".join(f"{result['after']['visibility'][k]:.4f}" for k in ("ball", "goal", "both")),
        f"wrote {result['config']}",
    ]
    if "held_out" in result:
        from lfe_tools.experiments.perception_conditions import tuned_markdown

        lines += ["", tuned_markdown(result).rstrip()]
    if "rrd" in result:
        lines.append(f"wrote {result['rrd']} (open it with: rerun {result['rrd']})")
    return "\n".join(lines)
