"""``lfe bench reproduce --backend ray``: a small ``lfe reproduce`` with Ray against local.

The workload: ``lfe reproduce --scale tiny --no-peers`` on all cores (every row's build or
Q-learning run, its rendered and exact-feature evaluations, the failure breakdown and Figure 5)
into a fresh folder per run. The local backend runs the learning steps in the driver's process
and the rendered episodes on local workers; the ray backend runs every step as a Ray task
(``lfe_tools.experiments.table1_jobs``). Measured as ``lfe_tools.benchmarks.bench_ray.measure``
says: Ray's start-up apart, its first run, a warm run, the ratios' medians. Only the ray
backend is a comparison here (``--backend ray``).

Example::

    lfe bench reproduce --backend ray --json --repeats 3
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from lfe_tools.benchmarks.bench_ray import measure
from lfe_tools.running.execution import Backend, default_workers
from lfe_vision.errors import ConfigError

#: The workload's scale (``table1_scales.SCALES``).
SCALE = "tiny"


def run(settings: Any) -> dict[str, Any]:
    """Measure the Ray-vs-local comparison of a tiny ``lfe reproduce``; its JSON object."""
    from lfe_tools.experiments.reproduce import reproduce

    if getattr(settings, "backend", "local") != "ray":
        raise ConfigError("lfe bench reproduce compares the backends: use --backend ray")
    quick = bool(getattr(settings, "quick", False))
    repeats = 1 if quick else max(1, int(getattr(settings, "repeats", 3)))
    workers = default_workers()
    with tempfile.TemporaryDirectory(prefix="lfe-bench-reproduce-") as tmp:

        def work(backend: Backend, tag: str) -> float:
            table = reproduce(
                Path(tmp) / tag,
                scale=SCALE,
                workers=workers,
                peers=False,
                say=lambda line: None,
                backend=backend,
            )
            return len(table["rows"])

        result = measure(work, repeats, getattr(settings, "address", None))
    return {
        "target": "reproduce",
        "workload": {
            "scale": SCALE,
            "peers": False,
            "workers": workers,
            "describe": f"scale {SCALE}, no peers, {workers} cores",
        },
        **result,
    }
