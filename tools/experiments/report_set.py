"""The report set: every method's learning curve measured on one common set of placements.

Each method decides by its own measurements (the builder by its coverage starts, Q-learning
and the peers by their validation placements), so their own curves are not comparable. Here
every *snapshot* of a method, what it would drive with at a point of its search, runs from the
same placements: ``REPORT_EPISODES`` ``visible`` and as many ``anywhere`` ones drawn with
``protocol.REPORT_SEED``, on exact features (``run_policy_fast``). No method sees these
results, so they are not search; they are what the learning-curve plot and the
steps-to-reach table are made from.

Snapshots (``snapshots``):

- a builder row (closed-loop build): one per level, the map after that level: its states of
  that level or lower (a level that was not kept left no state, so its snapshot is the one
  before it), at the build's cumulative search steps after the level;
- Q-learning: the greedy policy of every validation point (``OUT.snapshots/``, written by
  ``lfe qlearn``);
- a peer: the network of every validation point (``OUT/snapshots/``, written by ``lfe peers``);

the search steps of a learner's point are its training steps plus its validation periods so
far (``curves.learner_curve``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lfe_tools.rollouts.protocol import REPORT_EPISODES, REPORT_SEED
from lfe_vision.errors import ConfigError
from lfe_vision.jsonfile import read_json
from lfe_vision.policies import load_policy_dict, rule_from_dict
from sim_render.config import SceneConfig

__all__ = [
    "REACH_TARGETS",
    "evaluate_snapshot",
    "map_after_level",
    "median_steps",
    "reach",
    "reach_markdown",
    "report_curve",
    "report_placements",
    "search_comparison",
    "snapshots",
]

#: The success levels of the steps-to-reach table, per kind of placement.
REACH_TARGETS = {"visible": (0.80, 0.85, 0.90, 0.95), "anywhere": (0.30, 0.40, 0.50)}


def report_placements(scene: SceneConfig | None = None, n: int = REPORT_EPISODES) -> dict:
    """The report set: ``n`` ``visible`` and ``n`` ``anywhere`` placements of ``REPORT_SEED``."""
    from sim_render import PlacementSampler

    scene = scene or SceneConfig()
    return {
        kind: PlacementSampler(scene, kind).sample(n, seed=REPORT_SEED)
        for kind in ("visible", "anywhere")
    }


def map_after_level(policy: dict, level: int) -> dict:
    """A builder map's snapshot after ``level``: its states of that level or lower."""
    return {**policy, "states": [s for s in policy["states"] if int(s["level"]) <= level]}


def snapshots(built: dict) -> list[dict]:
    """A row's snapshots, in search order: ``{"search_steps", "policy", ...}`` each.

    ``built``: the row's build info (``lfe reproduce``'s ``KEY.build``): builder rows have
    ``level_reports``; learners a ``policy`` whose snapshot folder is beside it. Empty when the
    row has none (rules, the kd re-partition, a run trained before snapshots were kept).
    """
    policy_path = Path(built["policy"])
    if built.get("level_reports") and built.get("coverage_measure") == "closed_loop":
        final = load_policy_dict(policy_path)
        out, total = [], 0
        for rep in built["level_reports"]:
            total += int(rep["search_steps"])
            out.append(
                {
                    "search_steps": total,
                    "level": int(rep["level"]),
                    "kept": bool(rep.get("kept", True)),
                    "policy": map_after_level(final, int(rep["level"])),
                }
            )
        return out
    if built.get("level_reports"):
        return []
    if policy_path.suffix == ".json" and policy_path.name == "policy.json":
        folder = policy_path.parent / "snapshots"  # a peer's (lfe peers)
    else:
        from lfe_tools.training.qlearn import snapshot_dir

        folder = snapshot_dir(policy_path)  # Q-learning's (lfe qlearn)
    out = []
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        point = read_json(path, what="snapshot", error=ConfigError)["report"]["point"]
        out.append(
            {
                "search_steps": int(point["training_steps"]) + int(point["validation_periods"]),
                "training_steps": int(point["training_steps"]),
                "policy": str(path),
            }
        )
    return out


def evaluate_snapshot(policy: str | dict, places: dict, scene: SceneConfig | None = None) -> dict:
    """One snapshot from the report set: success rate and episodes per kind (exact features)."""
    from lfe_tools.rollouts.policy_eval import run_policy_fast

    scene = scene or SceneConfig()
    source = policy if isinstance(policy, dict) else load_policy_dict(policy)
    out: dict[str, Any] = {}
    for kind, ps in places.items():
        res = run_policy_fast(rule_from_dict(source), ps, config=scene, seed=REPORT_SEED)
        out[kind] = {k: res[k] for k in ("episodes", "successes", "success_rate")}
    return out


def report_curve(built: dict, scene: SceneConfig | None = None, say=None) -> list[dict]:
    """Every snapshot of a row measured on the report set (one point each, search order).

    A builder level that added no state has the previous level's map: its point repeats that
    result without running it again.
    """
    places = report_placements(scene)
    points: list[dict] = []
    previous: tuple[int, dict] | None = None
    for snap in snapshots(built):
        policy = snap.pop("policy")
        n_states = len(policy["states"]) if isinstance(policy, dict) else None
        if n_states is not None and previous is not None and previous[0] == n_states:
            res = previous[1]
        else:
            res = evaluate_snapshot(policy, places, scene)
        if n_states is not None:
            previous = (n_states, res)
        points.append(
            {
                **snap,
                "visible": res["visible"]["success_rate"],
                "anywhere": res["anywhere"]["success_rate"],
                "episodes": res["visible"]["episodes"],
            }
        )
        if say:
            say(
                f"    report set at {snap['search_steps']:,} search steps: visible "
                f"{points[-1]['visible']:.0%}, anywhere {points[-1]['anywhere']:.0%}"
            )
    return points


def reach(curve: list[dict]) -> dict[str, dict[str, int | None]]:
    """Search steps of the first report-set point at or above each ``REACH_TARGETS`` level."""
    out: dict[str, dict[str, int | None]] = {}
    for kind, targets in REACH_TARGETS.items():
        out[kind] = {}
        for t in targets:
            hit = next((p for p in curve if p[kind] >= t - 1e-12), None)
            out[kind][f"{t:.2f}"] = None if hit is None else int(hit["search_steps"])
    return out


def median_steps(hits: list[int | None]) -> int | None:
    """The median over seeds of the steps to reach a level (None when most never reach it).

    A seed that never reaches the level counts as infinitely many steps.
    """
    values = sorted(float("inf") if h is None else h for h in hits)
    mid = values[(len(values) - 1) // 2]
    return None if mid == float("inf") else int(mid)


def reach_markdown(table: dict) -> str:
    """The steps-to-reach table of every row with a report curve (seeds: their median)."""
    rows = [r for r in table["rows"] if r.get("report_curve")]
    if not rows:
        return ""
    heads = [f"{k} {t:.0%}" for k, ts in REACH_TARGETS.items() for t in ts]
    lines = [
        "| method | seeds | " + " | ".join(heads) + " | best point, visible / anywhere |",
        "|---|---:|" + "---:|" * len(heads) + "---|",
    ]
    for r in rows:
        seeds = r.get("seeds") or [{"report_curve": r["report_curve"]}]
        curves = [s["report_curve"] for s in seeds if s.get("report_curve")]
        cells = []
        for kind, ts in REACH_TARGETS.items():
            for t in ts:
                hits = [reach(c)[kind][f"{t:.2f}"] for c in curves]
                mid = median_steps(hits)
                cells.append("not reached" if mid is None else f"{mid / 1e6:.2f} M")
        best_v = max(p["visible"] for p in r["report_curve"])
        best_a = max(p["anywhere"] for p in r["report_curve"])
        lines.append(
            f"| {r['label']} | {len(curves)} | " + " | ".join(cells)
            + f" | {best_v:.0%} / {best_a:.0%} |"
        )  # fmt: skip
    n = rows[0]["report_curve"][0]["episodes"]
    lines += [
        "",
        f"Search steps (millions) at the first snapshot whose success on the report set "
        f"({n} `visible` and {n} `anywhere` placements, seed {REPORT_SEED}, exact features; no "
        "method sees them) reaches each level; rows with several seeds give the median over "
        "seeds (a seed that never reaches it counts as never), \"not reached\" when most "
        "seeds never do.",
    ]
    return "\n".join(lines) + "\n"


#: Report-set points a learner's plateau is the mean of (its last ones).
PLATEAU_POINTS = 3


def search_comparison(table: dict, reference: str = "default") -> list[dict]:
    """The headline's search against each learner's, at the learner's plateau success.

    For each row with a report curve and no levels (Q-learning, the peers): its plateau on the
    report set from ``visible`` placements (mean of its last ``PLATEAU_POINTS`` points), the
    search steps at its first point reaching that, and the steps at the headline's first level
    reaching it (None when none does); ``ratio`` is headline over learner.
    """
    rows = {r["method"]: r for r in table["rows"]}
    ref = rows.get(reference)
    if not ref or not ref.get("report_curve"):
        return []
    out = []
    for key, row in rows.items():
        curve = row.get("report_curve")
        if key == reference or not curve or "level" in curve[0]:
            continue
        tail = curve[-PLATEAU_POINTS:]
        plateau = sum(p["visible"] for p in tail) / len(tail)
        mine = next(p for p in curve if p["visible"] >= plateau - 1e-12)
        hit = next((p for p in ref["report_curve"] if p["visible"] >= plateau - 1e-12), None)
        out.append(
            {
                "method": key,
                "plateau": plateau,
                "steps": int(mine["search_steps"]),
                "headline_steps": None if hit is None else int(hit["search_steps"]),
                "ratio": None if hit is None else hit["search_steps"] / mine["search_steps"],
            }
        )
    return out
