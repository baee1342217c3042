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

Example::

    lfe bench perception --json
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from typing import Any

import numpy as np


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

    ``settings``: anything with ``repeats`` and ``quick`` (an ``argparse.Namespace``).
    """
    import cv2

    from lfe_vision.perception import Perception
    from lfe_vision.perception.baseline import HoughBaseline
    from lfe_vision.perception.evaluate import error_table, visibility_agreement
    from sim_render.frameset import render_frameset

    quick = getattr(settings, "quick", False)
    repeats = max(1, int(getattr(settings, "repeats", 5)))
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
        "machine": {
            "python": platform.python_version(),
            "opencv": cv2.__version__,
            "cpus": os.cpu_count(),
            "opencv_threads": cv2.getNumThreads(),
            "load_average_1min": round(os.getloadavg()[0], 2),
        },
    }
