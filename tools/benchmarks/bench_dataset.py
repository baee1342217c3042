"""``lfe bench dataset``: frames written per second by ``lfe dataset make``, 1 worker vs all.

Each repeat renders the same recipe (random actions held 5 frames, light and colour
randomisation, no pixel noise, no segmentation) into a fresh temporary folder, first with one
worker (in this process), then with all cores (spawned workers, start-up included). The median
frames/s of each is reported, and the speed-up as the median of the per-repeat ratios. Targets:
all workers >= 1.6x one worker on 2 cores, and >= 60 frames/s with all workers.
The machine is shared: ``load_average_1min`` (before, after) tells how busy it was.

Examples::

    lfe bench dataset --json
    lfe bench dataset --json --repeats 3 --out out/bench_dataset.json
    lfe bench dataset --quick --json
"""

from __future__ import annotations

import os
import statistics
import tempfile
from pathlib import Path
from typing import Any

from lfe_tools.data.dataset_writer import default_workers, make_dataset
from lfe_tools.data.recipe import Recipe
from lfe_vision.evaluation import paired_ratio

TARGET_SPEEDUP = 1.6
TARGET_FPS = 60.0


def bench_recipe(episodes: int, frames: int) -> Recipe:
    """The benchmark's workload."""
    return Recipe.from_dict(
        {
            "name": "bench",
            "seed": 1234,
            "episodes": episodes,
            "frames": frames,
            "segmentation": False,
            "placement": {"kind": "visible", "difficulty": [0.0, 1.0]},
            "policy": {"kind": "random", "hold": 5},
            "randomise": {"light": 0.2, "colour": 0.1, "noise_sigma": 0.0},
        },
        source="bench",
    )


def workload(episodes: int, frames: int, repeats: int, quick: bool) -> dict[str, Any]:
    """What a run of ``bench_recipe`` rendered (the JSON's ``workload``)."""
    return {
        "episodes": episodes,
        "frames_per_episode": frames,
        "segmentation": False,
        "noise_sigma": 0.0,
        "repeats": repeats,
        "quick": quick,
    }


def run(settings: Any) -> dict[str, Any]:
    """Measure and return the benchmark's JSON object.

    ``settings``: anything with ``repeats`` and ``quick`` (an ``argparse.Namespace``); with
    ``backend="ray"`` the Ray-vs-local comparison instead (``bench_dataset_ray``).
    """
    if getattr(settings, "backend", "local") == "ray":
        from lfe_tools.benchmarks.bench_dataset_ray import run as run_ray

        return run_ray(settings, bench_recipe, workload)
    workers = default_workers()
    quick = bool(getattr(settings, "quick", False))
    repeats = 1 if quick else max(1, int(getattr(settings, "repeats", 5)))
    episodes, frames = (2 * workers, 10) if quick else (8 * workers, 60)
    recipe = bench_recipe(episodes, frames)
    runs: list[dict[str, Any]] = []
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="lfe-bench-dataset-") as tmp:
        for r in range(repeats):
            for n in (1, workers):
                res = make_dataset(recipe, Path(tmp) / f"run{r}_w{n}", workers=n, progress=None)
                runs.append(
                    {
                        "workers": n,
                        "frames": res.frames_written,
                        "seconds": round(res.seconds, 3),
                        "frames_per_second": round(res.frames_per_second, 2),
                    }
                )
    one = statistics.median(x["frames_per_second"] for x in runs if x["workers"] == 1)
    every = statistics.median(x["frames_per_second"] for x in runs if x["workers"] == workers)
    # Speed-up: the median over repeats of each back-to-back pair's ratio, which cancels most of
    # the slow drift of a shared machine's load.
    speedup = paired_ratio([r["frames_per_second"] for r in runs])
    return {
        "target": "dataset",
        "workers_all": workers,
        "workload": workload(episodes, frames, repeats, quick),
        "one_worker_frames_per_second": round(one, 2),
        "all_workers_frames_per_second": round(every, 2),
        "speedup": round(speedup, 3),
        "target_speedup": TARGET_SPEEDUP,
        "target_frames_per_second": TARGET_FPS,
        "meets_speedup": bool(speedup >= TARGET_SPEEDUP),
        "meets_frames_per_second": bool(every >= TARGET_FPS),
        "load_average_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        "runs": runs,
    }
