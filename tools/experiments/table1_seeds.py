"""Table 1 over seeds: which rows run again with other seeds, and their spread.

The headline build (builder seed), Q-learning (learner seed) and the strongest peer (by success
from ``anywhere`` placements with vision, then from ``visible`` ones) run with each seed of
``SEEDS``; every seed is measured on the same held-out placements as seed 0, the row Table 1
shows. Each such row gets ``seeds`` (one entry per seed) and ``seed_spread`` (mean, lowest and
highest over the seeds); the other learned rows are one seed, and the table says so.
"""

from __future__ import annotations

from typing import Any

__all__ = ["SEEDS", "SEEDED_ROWS", "seed_entry", "seed_name", "seed_spread", "seeded_methods"]

#: The seeds of the seeded rows (0 is the row itself).
SEEDS = (0, 1, 2)
#: The rows always run over ``SEEDS``; the strongest peer joins them.
SEEDED_ROWS = ("default", "previous")
#: The figures whose spread over seeds is reported.
SPREAD = ("vision_visible", "vision_anywhere", "exact_visible", "exact_anywhere")


def seed_name(key: str, seed: int) -> str:
    """The cache and policy name of row ``key`` with ``seed`` (``KEY_seedS``; seed 0: ``KEY``)."""
    return key if seed == 0 else f"{key}_seed{seed}"


def seeded_methods(rows: list[dict], peer_methods: tuple[str, ...]) -> tuple[str, ...]:
    """``SEEDED_ROWS`` present in ``rows``, then the strongest peer row (if any)."""
    present = {r["method"]: r for r in rows}
    out = [k for k in SEEDED_ROWS if k in present]
    peers = [present[k] for k in peer_methods if k in present]
    if peers:
        best = max(
            peers,
            key=lambda r: (
                r["vision_anywhere"]["success_rate"],
                r["vision_visible"]["success_rate"],
            ),
        )
        out.append(best["method"])
    return tuple(out)


def seed_entry(seed: int, row: dict) -> dict[str, Any]:
    """One seed's figures, from a row made as Table 1's rows are."""
    keys = ("n_states", "search_steps", "policy", "report_curve", *SPREAD)
    return {"seed": seed, **{k: row.get(k) for k in keys}}


def seed_spread(entries: list[dict]) -> dict[str, dict[str, float]]:
    """Mean, lowest and highest over the seeds of each success rate, the steps and states."""
    out: dict[str, dict[str, float]] = {}
    for name in SPREAD:
        rates = [e[name]["success_rate"] for e in entries if e.get(name)]
        if len(rates) == len(entries):
            out[name] = _summary(rates)
    out["search_steps"] = _summary([float(e["search_steps"]) for e in entries])
    out["n_states"] = _summary([float(e["n_states"]) for e in entries])
    return out


def _summary(values: list[float]) -> dict[str, float]:
    return {"mean": sum(values) / len(values), "min": min(values), "max": max(values)}
