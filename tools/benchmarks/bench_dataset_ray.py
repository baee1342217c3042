"""``lfe bench dataset --backend ray``: ``lfe dataset make`` with Ray against local, costs apart.

Each repeat renders the benchmark recipe (``bench_dataset.bench_recipe``; at least 32 episodes x
60 frames, ``--quick`` 2 per core x 10) into fresh folders with the local backend (all cores,
spawned workers: their start-up included, as in every ``lfe dataset make``), then on a Ray
instance started for the repeat: ``ray.init`` timed apart, a first run (Ray's workers warm up)
and a warm one (``lfe_tools.benchmarks.bench_ray.measure``). Reported: Ray's start-up, the
steady-state ratio (local seconds / warm Ray seconds; target >= 0.9) and the ratio with
start-up included, medians of the repeats' own ratios; ``startup_seconds.local``: the time
for a fresh local pool to have a renderer in every worker (measured apart, ``repeats`` times).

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

from lfe_tools.benchmarks.bench_ray import measure
from lfe_tools.data.dataset_writer import default_workers, make_dataset
from lfe_tools.data.episode_render import EpisodeRenderer
from lfe_tools.running.execution import Backend, run_jobs


def _startup_probe(recipe: dict[str, Any]) -> int:
    """A job: build (and free) the renderer a dataset worker would build; its pid."""
    from lfe_tools.data.recipe import Recipe

    EpisodeRenderer(Recipe.from_dict(recipe)).close()
    return os.getpid()


def run(settings: Any, recipe_for, describe) -> dict[str, Any]:
    """Measure the Ray-vs-local comparison and return its JSON object.

    ``recipe_for(episodes, frames)`` gives the workload (``bench_dataset.bench_recipe``) and
    ``describe(episodes, frames, repeats, quick)`` its JSON (``bench_dataset.workload``).
    """
    workers = default_workers()
    quick = bool(getattr(settings, "quick", False))
    repeats = 1 if quick else max(1, int(getattr(settings, "repeats", 5)))
    episodes, frames = (2 * workers, 10) if quick else (max(32, 16 * workers), 60)
    recipe = recipe_for(episodes, frames)
    local_pool = []
    for _ in range(repeats):  # a fresh local pool's start-up, measured apart
        t0 = time.perf_counter()
        run_jobs(_startup_probe, [recipe.to_dict()] * workers, backend=Backend(workers=workers))
        local_pool.append(time.perf_counter() - t0)
    with tempfile.TemporaryDirectory(prefix="lfe-bench-dataset-ray-") as tmp:

        def work(backend: Backend, tag: str) -> float:
            res = make_dataset(recipe, Path(tmp) / tag, backend=backend, progress=None)
            return res.frames_written

        result = measure(work, repeats, getattr(settings, "address", None))
    return {
        "target": "dataset",
        "workload": {
            **describe(episodes, frames, repeats, quick),
            "describe": f"{episodes} episodes x {frames} frames",
        },
        **result,
        "local_pool_startup_seconds": round(statistics.median(local_pool), 3),
    }
