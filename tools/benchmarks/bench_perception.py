"""``lfe bench perception``: speed and accuracy of the image pipeline against a generic baseline.

On one seeded evaluation frame set (``sim_render.frameset``, 200 frames; 60 with ``--quick``),
in one process, reports

- ``fps``: frames per second of ``Perception.extract`` (wall clock, median over ``--repeats``
  passes over all frames; the paper's pipeline processor took 33 ms a frame, the target is
  1 ms), with ``fps_best`` (the fastest pass) and ``cpu_ms_per_frame`` (process CPU time, less
  sensitive to other jobs on a shared machine);
- ``baseline_fps``: the same for ``HoughBaseline`` (full-frame HSV masks, ``cv2.HoughCircles``
  for the ball, contours for the goal), and ``speed_ratio = fps / baseline_fps``;
- ``errors`` / ``baseline_errors``: per feature median, p95 and max absolute error against the
  exact ground truth, and ``visibility`` / ``baseline_visibility``: how often the visibility
  flags are right.

``--perception CONFIG`` also measures a ``PerceptionConfig`` file beside the default config in
the same run (both timed interleaved, ``benchmarks.interleaved``): ``config`` holds its rates,
errors and visibility, and ``config_vs_default`` the default's CPU time a frame over the
config's (below 1: the config is slower). With ``--appearance``, the same per preset.

Example::

    lfe bench perception --json
    lfe bench perception --appearance all --perception out/floor_studio.json --json
"""

from __future__ import annotations

import contextlib
import os
import platform
import statistics
import time
from typing import Any

import numpy as np

from lfe_tools.benchmarks.benchmarks import interleaved
from lfe_tools.rollouts.protocol import PRESET_SEED
from lfe_vision.progress import Steps


def _rates(extract: Any, frames: np.ndarray, repeats: int, reset: Any = None) -> dict[str, float]:
    """Frames per second over ``repeats`` passes: wall-clock median and best, CPU-time median."""
    wall, cpu = [], []
    for _ in range(repeats):
        if reset is not None:
            reset()
        t0, c0 = time.perf_counter(), time.process_time()
        for f in frames:
            extract(f)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    n = len(frames)
    return {
        "fps": n / statistics.median(wall),
        "fps_best": n / min(wall),
        "cpu_ms_per_frame": 1e3 * statistics.median(cpu) / n,
    }


def run(settings: Any) -> dict[str, Any]:
    """Measure and return the benchmark record.

    ``settings``: anything with ``repeats`` and ``quick`` (an ``argparse.Namespace``), and
    optionally ``appearance`` (a preset name or ``all``: ``run_presets``).
    """
    if getattr(settings, "appearance", None) is not None:
        return run_presets(settings)
    import cv2

    from lfe_vision.perception import Perception
    from lfe_vision.perception.baseline import HoughBaseline
    from lfe_vision.perception.evaluate import error_table, visibility_agreement
    from sim_render.frameset import render_frameset

    quick = getattr(settings, "quick", False)
    repeats = max(1, int(getattr(settings, "repeats", 5)))
    config = _config(settings)  # a bad file fails before anything is rendered
    n = 60 if quick else 200
    seed = 12345
    fs = render_frameset(n, seed=seed, segmentation=False)
    ours = Perception()
    base = HoughBaseline(ours.config)
    for f in fs.frames[:5]:  # warm-up (first calls allocate)
        ours.extract(f)
        base.extract(f)
    ours_rate = _rates(ours.extract, fs.frames, repeats, ours.reset)
    base_rate = _rates(base.extract, fs.frames, repeats)
    fps, base_fps = ours_rate["fps"], base_rate["fps"]
    ours_vec = np.array([ours.measure(f).vector() for f in fs.frames])
    base_vec = np.array([base.extract(f).vector() for f in fs.frames])
    return {
        "target": "perception",
        "frames": n,
        "seed": seed,
        "repeats": repeats,
        "fps": round(fps, 1),
        "fps_best": round(ours_rate["fps_best"], 1),
        "ms_per_frame": round(1e3 / fps, 4),
        "cpu_ms_per_frame": round(ours_rate["cpu_ms_per_frame"], 4),
        "baseline": "HoughCircles (ball) + contours (goal) on full-frame HSV masks",
        "baseline_fps": round(base_fps, 1),
        "baseline_fps_best": round(base_rate["fps_best"], 1),
        "baseline_cpu_ms_per_frame": round(base_rate["cpu_ms_per_frame"], 4),
        "speed_ratio": round(fps / base_fps, 2),
        "paper_ms_per_frame": 33.0,
        "target_fps": 1000.0,
        "errors": error_table(ours_vec, fs.truth),
        "baseline_errors": error_table(base_vec, fs.truth),
        "visibility": visibility_agreement(ours_vec, fs.truth),
        "baseline_visibility": visibility_agreement(base_vec, fs.truth),
        **_config_record(config, settings, fs, repeats),
        "machine": {
            "python": platform.python_version(),
            "opencv": cv2.__version__,
            "cpus": os.cpu_count(),
            "opencv_threads": cv2.getNumThreads(),
            "load_average_1min": round(os.getloadavg()[0], 2),
        },
    }


def _config(settings: Any) -> Any:
    """The ``PerceptionConfig`` of ``settings.perception`` (a JSON path), or None."""
    path = getattr(settings, "perception", None)
    if path is None:
        return None
    from lfe_vision.perception import PerceptionConfig

    return PerceptionConfig.load(path)


def _config_record(config: Any, settings: Any, fs: Any, repeats: int) -> dict[str, Any]:
    """With ``--perception`` (``config``): it against the default on ``fs``, timed interleaved."""
    if config is None:
        return {}
    from lfe_vision.perception import Perception
    from lfe_vision.perception.evaluate import error_table, visibility_agreement

    default, other = Perception(), Perception(config)
    vec = np.array([other.measure(f).vector() for f in fs.frames])
    passes = {
        "default": _extract_pass(default.extract, fs.frames, default.reset),
        "config": _extract_pass(other.extract, fs.frames, other.reset),
    }
    times = interleaved(passes, repeats)
    n = len(fs.frames)
    return {
        "perception": str(settings.perception),
        "config": {
            "fps": round(n / times["config"]["wall"], 1),
            "cpu_ms_per_frame": round(1e3 * times["config"]["cpu"] / n, 4),
            "errors": error_table(vec, fs.truth),
            "visibility": visibility_agreement(vec, fs.truth),
        },
        "config_vs_default": round(times["default"]["cpu"] / times["config"]["cpu"], 3),
    }


def _extract_pass(extract: Any, frames: np.ndarray, reset: Any = None) -> Any:
    """One pass of ``extract`` over ``frames`` (from a reset sequence when ``reset``)."""

    def run_pass() -> None:
        if reset is not None:
            reset()
        for f in frames:
            extract(f)

    return run_pass


def _render_pass(name: str, n: int, stack: Any) -> Any:
    """One pass rendering ``n`` onboard-camera frames of preset ``name`` (``visible`` starts)."""
    from sim_render import PlacementSampler
    from sim_render.render import Renderer
    from sim_render.rig import rig_for
    from sim_render.sim import SoccerSim

    sim = SoccerSim(None, name)
    places = PlacementSampler(sim.config, "visible").sample(n, seed=0)
    rig = rig_for(sim)
    rng = np.random.default_rng(0)
    renderer = stack.enter_context(Renderer(sim.model, sim.config))
    buf = np.empty((sim.config.image_height, sim.config.image_width, 3), dtype=np.uint8)

    def run_pass() -> None:
        for p in places:
            rig.draw(rng)
            sim.reset(p)
            renderer.render(sim.data, out=buf)

    return run_pass


def _preset_record(
    name: str, n: int, config: Any = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """One preset's accuracy by condition and its timed passes.

    Pipeline, baseline, and ``config`` (a ``PerceptionConfig``) when given.
    """
    from lfe_tools.experiments.perception_conditions import condition_report
    from lfe_vision.perception import Perception
    from lfe_vision.perception.baseline import HoughBaseline
    from sim_render.frameset import render_frameset

    fs = render_frameset(n, seed=PRESET_SEED, segmentation=False, preset=name)
    ours = Perception()
    base = HoughBaseline(ours.config)
    for f in fs.frames[:5]:
        ours.extract(f)
        base.extract(f)
    ours_vec = np.array([ours.measure(f).vector() for f in fs.frames])
    base_vec = np.array([base.extract(f).vector() for f in fs.frames])
    record = {
        "frames": n,
        "ours": condition_report(ours_vec, fs),
        "baseline": condition_report(base_vec, fs),
    }
    passes = {
        "ours": _extract_pass(ours.extract, fs.frames, ours.reset),
        "baseline": _extract_pass(base.extract, fs.frames),
    }
    if config is not None:
        other = Perception(config)
        record["config"] = condition_report(
            np.array([other.measure(f).vector() for f in fs.frames]), fs
        )
        passes["config"] = _extract_pass(other.extract, fs.frames, other.reset)
    return record, passes


def run_presets(settings: Any) -> dict[str, Any]:
    """Per-preset accuracy by condition, perception and rendering speed, in one run.

    ``settings.appearance``: a preset name (measured with ``studio``, the in-run reference for
    the speed ratios) or ``all``. Per preset: ``fps`` / ``baseline_fps`` of perception,
    ``render_fps`` (onboard camera, ``visible`` placements) and the condition tables of
    ``lfe_tools.experiments.perception_conditions`` for the pipeline (``ours``) and the Hough
    baseline; ratios to studio in ``fps_vs_studio`` and ``render_vs_studio``, and to the
    baseline in ``fps_vs_baseline``; with ``settings.perception``, that config's condition
    table (``config``), rates and ``config_vs_default``. Every preset's passes (pipeline,
    baseline, rendering) run interleaved, round after round (``benchmarks.interleaved``); the
    rates are wall-clock medians, the ratios CPU-time ones (``*_cpu_ms_per_frame``).
    """
    import cv2

    from lfe_tools.running.provenance import provenance
    from sim_render.presets import PRESET_NAMES, preset

    quick = getattr(settings, "quick", False)
    repeats = max(1, int(getattr(settings, "repeats", 5)))
    choice = settings.appearance
    names = list(PRESET_NAMES) if choice == "all" else ["studio", preset(choice).name]
    names = list(dict.fromkeys(names))
    n = 40 if quick else 300
    n_render = 20 if quick else 100
    say = getattr(settings, "progress", None)
    config = _config(settings)
    records, passes = {}, {}
    prepared = Steps(say, len(names), label="presets rendered and scored", unit="presets")
    with contextlib.ExitStack() as stack:
        for name in names:
            records[name], own = _preset_record(name, n, config)
            passes.update({(name, who): run for who, run in own.items()})
            passes[(name, "render")] = _render_pass(name, n_render, stack)
            prepared.advance(note=name)
        times = interleaved(passes, repeats, progress=say)
    for name, rec in records.items():
        ours, base, render = (times[(name, who)] for who in ("ours", "baseline", "render"))
        rec["fps"] = round(n / ours["wall"], 1)
        rec["baseline_fps"] = round(n / base["wall"], 1)
        rec["render_fps"] = round(n_render / render["wall"], 1)
        rec["cpu_ms_per_frame"] = round(1e3 * ours["cpu"] / n, 3)
        rec["baseline_cpu_ms_per_frame"] = round(1e3 * base["cpu"] / n, 3)
        rec["render_cpu_ms_per_frame"] = round(1e3 * render["cpu"] / n_render, 3)
        if config is not None:
            rec["config_fps"] = round(n / times[(name, "config")]["wall"], 1)
            rec["config_cpu_ms_per_frame"] = round(1e3 * times[(name, "config")]["cpu"] / n, 3)
            rec["config_vs_default"] = round(ours["cpu"] / times[(name, "config")]["cpu"], 3)
    studio = records["studio"]
    for rec in records.values():
        rec["fps_vs_studio"] = round(studio["cpu_ms_per_frame"] / rec["cpu_ms_per_frame"], 3)
        rec["fps_vs_baseline"] = round(
            rec["baseline_cpu_ms_per_frame"] / rec["cpu_ms_per_frame"], 3
        )
        rec["render_vs_studio"] = round(
            studio["render_cpu_ms_per_frame"] / rec["render_cpu_ms_per_frame"], 3
        )
    return {
        "target": "perception",
        "appearance": choice,
        "seed": PRESET_SEED,
        "frames": n,
        "repeats": repeats,
        "baseline": "HoughCircles (ball) + contours (goal) on full-frame HSV masks",
        "presets": records,
        **({"perception": str(settings.perception)} if config is not None else {}),
        "provenance": provenance(),
        "machine": {
            "python": platform.python_version(),
            "opencv": cv2.__version__,
            "cpus": os.cpu_count(),
            "load_average_1min": round(os.getloadavg()[0], 2),
        },
    }
