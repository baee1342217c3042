"""``lfe bench dataset --backend ray``: frames/s of ``lfe dataset make`` with Ray vs local.

Each repeat renders the benchmark recipe (``bench_dataset.bench_recipe``; at least 32 episodes x
60 frames, ``--quick`` 2 per core x 10) into fresh folders, first with the local backend (all
cores, spawned workers: their start-up included), then with the ray backend on a Ray instance
started for that repeat on this machine (loopback only, ``num_cpus`` = all cores) and shut down
after it: Ray's start-up (``ray.init``) and its workers' warm-up (imports, a renderer each) are
inside the timed run. ``ray_vs_local`` is the median over repeats of each back-to-back pair's
ratio of frames/s (target >= 0.8 on 2 cores). ``startup_seconds``: ``ray`` is ``ray.init``'s
median time; ``local`` the median time for a fresh local pool to have a renderer in every worker
(measured apart, once per repeat). When Ray is already running in this process (or
``RAY_ADDRESS`` names a cluster) it is used as it is and its start-up is not counted.

Example::

    lfe bench dataset --backend ray --json --repeats 3
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from lfe_vision.evaluation import paired_ratio
from sim_render.harness.dataset_writer import EpisodeRenderer, default_workers, make_dataset
from sim_render.harness.execution import Backend, import_ray, ray_init, run_jobs

TARGET_RAY_VS_LOCAL = 0.8


def _startup_probe(recipe: dict[str, Any]) -> int:
    """A job: build (and free) the renderer a dataset worker would build; its pid."""
    from sim_render.harness.recipe import Recipe

    EpisodeRenderer(Recipe.from_dict(recipe)).close()
    return os.getpid()


def run(settings: Any, recipe_for, describe) -> dict[str, Any]:
    """Measure the Ray-vs-local comparison and return its JSON object.

    ``recipe_for(episodes, frames)`` gives the workload (``bench_dataset.bench_recipe``) and
    ``describe(episodes, frames, repeats, quick)`` its JSON (``bench_dataset.workload``).
    """
    ray = import_ray()
    workers = default_workers()
    quick = bool(getattr(settings, "quick", False))
    repeats = 1 if quick else max(1, int(getattr(settings, "repeats", 5)))
    episodes, frames = (2 * workers, 10) if quick else (max(32, 16 * workers), 60)
    recipe = recipe_for(episodes, frames)
    address = getattr(settings, "address", None)
    external = ray.is_initialized() or bool(address or os.environ.get("RAY_ADDRESS"))
    runs: list[dict[str, Any]] = []
    startup: dict[str, list[float]] = {"local": [], "ray": []}
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="lfe-bench-dataset-ray-") as tmp:
        for r in range(repeats):
            t0 = time.perf_counter()
            run_jobs(_startup_probe, [recipe.to_dict()] * workers, backend=Backend(workers=workers))
            startup["local"].append(time.perf_counter() - t0)
            for name in ("local", "ray"):
                t0 = time.perf_counter()
                backend = Backend(name, workers=workers, address=address)
                init = ray_init(backend) if name == "ray" else 0.0
                try:
                    res = make_dataset(
                        recipe, Path(tmp) / f"run{r}_{name}", backend=backend, progress=None
                    )
                finally:
                    seconds = time.perf_counter() - t0
                    if name == "ray" and not external:
                        ray.shutdown()
                if name == "ray" and not external:
                    startup["ray"].append(init)
                runs.append(
                    {
                        "backend": name,
                        "frames": res.frames_written,
                        "seconds": round(seconds, 3),
                        "frames_per_second": round(res.frames_written / seconds, 2),
                    }
                )
    fps = {
        name: statistics.median(x["frames_per_second"] for x in runs if x["backend"] == name)
        for name in ("local", "ray")
    }
    ratio = paired_ratio([r["frames_per_second"] for r in runs])
    return {
        "target": "dataset",
        "backend": "ray",
        "ray_version": ray.__version__,
        "workers_all": workers,
        "workload": describe(episodes, frames, repeats, quick),
        "local_frames_per_second": round(fps["local"], 2),
        "ray_frames_per_second": round(fps["ray"], 2),
        "ray_vs_local": round(ratio, 3),
        "target_ray_vs_local": TARGET_RAY_VS_LOCAL,
        "meets_ray_vs_local": bool(ratio >= TARGET_RAY_VS_LOCAL),
        "startup_seconds": {
            "local": round(statistics.median(startup["local"]), 3),
            "ray": round(statistics.median(startup["ray"]), 3) if startup["ray"] else None,
        },
        "ray_startup_counted": not external,
        "load_average_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        "runs": runs,
    }
