"""Ray against the local backend with Ray's costs apart: start-up, first run, steady state.

``lfe bench dataset --backend ray`` and ``lfe bench reproduce --backend ray`` measure the same
way (``measure``). Each repeat runs the workload

1. with the local backend (its worker processes are started for the run, as every command does);
2. on a Ray instance started for the repeat on this machine (loopback only, all cores):
   ``ray.init`` is timed apart (``startup_seconds``), then the workload's *first* run on it
   (Ray's workers start and import the project: its warm-up) and a *second*, warm run on the
   same instance, and Ray is shut down.

Figures (each a median over repeats of the repeat's own ratio, so a shared machine's drift in
load cancels): ``steady_state`` = local seconds / warm Ray seconds (the target: >= 0.9; Ray
already running, as on a cluster), ``with_startup`` = local seconds / (``ray.init`` + first Ray
run). With ``--address`` (or ``RAY_ADDRESS``, or Ray already running in this process) the
instance is used as it is: no start-up is measured and ``with_startup`` is the first run's.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from typing import Any

from lfe_tools.running.execution import Backend, default_workers, import_ray, ray_init
from lfe_tools.running.provenance import provenance

#: Steady-state Ray / local target (datasets and a small ``lfe reproduce``).
TARGET_STEADY_STATE = 0.9


def measure(
    work: Callable[[Backend, str], float], repeats: int, address: str | None = None
) -> dict[str, Any]:
    """Time ``work(backend, tag)`` (returns its amount, e.g. frames) as the module docstring says.

    ``tag`` names the run (``"r0-local"``, ``"r0-ray-first"``, ``"r0-ray-warm"``) so ``work``
    can write into a fresh folder each time.
    """
    ray = import_ray()
    workers = default_workers()
    external = ray.is_initialized() or bool(address or os.environ.get("RAY_ADDRESS"))
    runs: list[dict[str, Any]] = []
    load_before = os.getloadavg()[0]
    for r in range(repeats):
        row: dict[str, Any] = {"repeat": r}
        for name in ("local", "ray-first", "ray-warm"):
            backend = Backend("local" if name == "local" else "ray", workers=workers,
                              address=address)  # fmt: skip
            if name == "ray-first":
                row["ray_init_seconds"] = round(ray_init(backend), 3)
            t0 = time.perf_counter()
            amount = work(backend, f"r{r}-{name}")
            row[f"{name.replace('-', '_')}_seconds"] = round(time.perf_counter() - t0, 3)
            row["amount"] = amount
        if not external:
            ray.shutdown()
        row["steady_state"] = round(row["local_seconds"] / row["ray_warm_seconds"], 4)
        start = row["ray_init_seconds"] if not external else 0.0
        row["with_startup"] = round(row["local_seconds"] / (start + row["ray_first_seconds"]), 4)
        runs.append(row)

    def median(key: str) -> float:
        return round(statistics.median(x[key] for x in runs), 3)

    steady = median("steady_state")
    return {
        "backend": "ray",
        "ray_version": ray.__version__,
        "workers_all": workers,
        "repeats": repeats,
        "startup_seconds": median("ray_init_seconds") if not external else None,
        "ray_startup_counted": not external,
        "first_run_extra_seconds": round(
            statistics.median(x["ray_first_seconds"] - x["ray_warm_seconds"] for x in runs), 3
        ),
        "local_seconds": median("local_seconds"),
        "ray_first_seconds": median("ray_first_seconds"),
        "ray_warm_seconds": median("ray_warm_seconds"),
        "steady_state_ray_vs_local": steady,
        "with_startup_ray_vs_local": median("with_startup"),
        "target_steady_state": TARGET_STEADY_STATE,
        "meets_steady_state": bool(steady >= TARGET_STEADY_STATE),
        "load_average_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        "runs": runs,
        "provenance": provenance(),
    }


def speed_markdown(dataset: dict, reproduce: dict) -> str:
    """docs/cluster.md's table of the two Ray benchmarks (``lfe bench ... --backend ray``)."""

    def cells(b: dict) -> list[str]:
        met = "met" if b["meets_steady_state"] else "missed"
        start = f"{b['startup_seconds']:.1f} s" if b["startup_seconds"] is not None else "-"
        return [
            f"{b['local_seconds']:.1f} s",
            start,
            f"{b['first_run_extra_seconds']:.1f} s",
            f"{b['ray_warm_seconds']:.1f} s",
            f"**{b['steady_state_ray_vs_local']:.3f}** ({met})",
            "{:.2f}-{:.2f}".format(*_spread(b, "steady_state")),
            f"{b['with_startup_ray_vs_local']:.3f}",
            f"{b['repeats']}",
            f"{b['load_average_1min'][0]:.1f} / {b['load_average_1min'][1]:.1f}",
        ]

    head = (
        "| benchmark | local run | Ray start-up (`ray.init`) | Ray's first run, extra | "
        "Ray, warm run | steady state, Ray / local (target >= 0.9) | its repeats | with start-up "
        "| repeats | load before / after |"
    )
    lines = [head, "|" + "---|" * 10]
    for name, b in (("dataset", dataset), ("reproduce", reproduce)):
        what = b["workload"]["describe"]
        lines.append(
            f"| `lfe bench {name} --backend ray` ({what}) | " + " | ".join(cells(b)) + " |"
        )
    return "\n".join(lines) + "\n"


def _spread(bench: dict, key: str) -> tuple[float, float]:
    """The lowest and highest per-repeat value of ``key`` (how much the load moved it)."""
    values = [r[key] for r in bench["runs"]]
    return min(values), max(values)
