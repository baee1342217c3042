"""The ``lfe bench`` targets: name -> harness module with ``run(settings) -> dict``.

Each target (``bench_sim``, ``bench_states``, ``bench_dataset``, ``bench_perception``,
``bench_export``, ``bench_reproduce``)
compares against a baseline measured in the same run (a ratio): these machines are shared.
"""

from __future__ import annotations

import importlib
import json
import statistics
import time
from collections.abc import Callable, Hashable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from lfe_vision.jsonfile import write_text_atomic
from lfe_vision.outputs import locks_outputs
from lfe_vision.progress import Progress, Steps

#: Benchmark targets: name -> module in ``lfe_tools`` providing ``run(settings)``.
TARGETS = {
    "sim": "bench_sim",
    "states": "bench_states",
    "dataset": "bench_dataset",
    "perception": "bench_perception",
    "export": "bench_export",
    "reproduce": "bench_reproduce",
}
#: Targets that compare the ray backend with the local one (``--backend ray``).
RAY_TARGETS = ("dataset", "reproduce")


def interleaved(
    passes: dict[Hashable, Callable[[], Any]], repeats: int, progress: Progress | None = None
) -> dict[Hashable, dict[str, float]]:
    """Each pass's median wall and CPU seconds and work rate over ``repeats`` rounds.

    Every round runs each pass once, in order, so a change of the machine's load during the run
    hits every pass alike. A pass returns the work it did (a number; None counts as 1):
    ``rate`` is the median of work / wall seconds. CPU time (``time.process_time``, all of the
    process's threads) is what other jobs on a shared machine change least. ``progress``: a
    line per round, with an ETA.
    """
    wall: dict[Hashable, list[float]] = {k: [] for k in passes}
    cpu: dict[Hashable, list[float]] = {k: [] for k in passes}
    rate: dict[Hashable, list[float]] = {k: [] for k in passes}
    rounds = Steps(progress, repeats, label="timed rounds", unit="rounds")
    for _ in range(repeats):
        for name, run_pass in passes.items():
            t0, c0 = time.perf_counter(), time.process_time()
            work = run_pass()
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
            rate[name].append((1 if work is None else work) / wall[name][-1])
        rounds.advance()
    return {
        k: {
            "wall": statistics.median(wall[k]),
            "cpu": statistics.median(cpu[k]),
            "rate": statistics.median(rate[k]),
        }
        for k in passes
    }


@locks_outputs(out="file")
def run_benchmark(
    target: str,
    *,
    repeats: int = 5,
    quick: bool = False,
    out: Path | None = None,
    backend: str = "local",
    format: str | None = None,
    appearance: str | None = None,
    perception: Path | None = None,
    progress: Progress | None = None,
) -> dict:
    """Run one target (median of ``repeats`` runs); also write its JSON to ``out`` if given.

    ``backend``: ``ray`` compares the ray execution backend with the local one (``dataset``,
    ``reproduce``; docs/cluster.md).
    ``format``: the export format measured by ``export`` (``coco`` when None).
    ``appearance``: ``perception`` only: measure on this preset (``sim_render.presets``) with
    studio in the same run, or on every preset (``all``): ``bench_perception.run_presets``.
    ``perception``: ``perception`` only: also measure this ``PerceptionConfig`` file beside the
    default config in the same run (read before anything is rendered: a bad file fails first).
    ``progress``: lines of the targets that report it (``settings.progress``; None: quiet).
    """
    from lfe_vision.errors import ConfigError

    if target not in TARGETS:
        raise ConfigError(f"unknown benchmark {target!r}; known: {sorted(TARGETS)}")
    if repeats < 1:
        raise ConfigError(f"repeats must be >= 1, got {repeats!r}")
    module = importlib.import_module(f"lfe_tools.benchmarks.{TARGETS[target]}")
    if backend != "local" and target not in RAY_TARGETS:
        raise ConfigError(
            f"--backend {backend} applies to the {' and '.join(RAY_TARGETS)} benchmarks only"
        )
    if format is not None and target != "export":
        raise ConfigError(f"--format {format} applies to the export benchmark only")
    if appearance is not None and target != "perception":
        raise ConfigError(f"--appearance {appearance} applies to the perception benchmark only")
    if perception is not None and target != "perception":
        raise ConfigError(f"--perception {perception} applies to the perception benchmark only")
    settings = SimpleNamespace(
        repeats=repeats,
        quick=quick,
        backend=backend,
        format=format,
        appearance=appearance,
        perception=perception,
        progress=progress,
    )
    result = module.run(settings)
    if out is not None:
        write_text_atomic(out, json.dumps(result, indent=2, sort_keys=True) + "\n")
    return result


def format_benchmark(result: dict) -> str:
    """The table ``lfe bench`` prints without ``--json``: one ``key: value`` line each."""
    return "\n".join(f"{key:>28}: {value}" for key, value in result.items())
