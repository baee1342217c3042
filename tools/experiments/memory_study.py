"""Builder variants over seeds: the studies behind the memory and keep-states tables.

``memory`` (docs/results.md's "Memory" section): does memory help the learned map?
``keep-states`` (docs/states.md): does keeping a level's states that do not lower the
closed-loop success pay, and at what search cost?

For each builder variant of the study (``STUDIES``) and each builder seed, build a map at the
builder's full scale (``FastTrialRunner``, exact features), then measure it on the protocol's
held-out placements (``HELD_OUT_SEED``, ``HELD_OUT_EPISODES`` ``visible`` and as many
``anywhere``):
closed loop on exact features for every seed, with vision in the loop (rendered frames ->
perception) for the first seed, and the failure breakdown (by start view, distance and
approach angle) of the first seed's map from ``anywhere`` placements. Every build's search
steps count every period the robot moved (trials, verification, coverage checks, driving to
the starts). Trained peers (``peers_from``) are measured on the same placements beside them,
on exact features (the comparison every row has).

``memory_study(out)`` writes one map per build under ``out/maps/``, its measurements under
``out/rows/`` (both reused: an interrupted study continues with the next build, a build
resumes from its own checkpoint) and ``out/NAME_study.json``; ``memory_markdown(doc)``
renders the committed JSON.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from lfe_tools.rollouts.protocol import HELD_OUT_EPISODES, HELD_OUT_SEED
from lfe_tools.running.provenance import provenance
from lfe_vision.errors import ConfigError
from lfe_vision.evaluation import wilson_interval
from lfe_vision.jsonfile import json_default, read_json, write_json
from lfe_vision.progress import Progress

#: Builder variants: name -> (label, builder keyword arguments beyond the defaults).
#: The memory study's two run every coverage-check episode (``reuse_checks`` False), as the
#: builder did when the committed study was measured: the same maps, and the search steps it
#: reports. ``defaults`` and ``keep_states`` count search as the builder does today.
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "memoryless": ("the builder's defaults (no memory)", {"reuse_checks": False}),
    "memory": (
        "states over memory in the levels after the default's placed ones (MEMORY_SCHEDULE)",
        {"memory": True, "max_levels": 16, "reuse_checks": False},
    ),
    "defaults": ("the builder's defaults", {}),
    "keep_states": (
        "a level keeps those of its states that do not lower the closed-loop success",
        {"keep_states": True},
    ),
}
#: Trial-runner settings of a variant beyond ``FastTrialRunner``'s defaults: the memory study
#: was measured before verifications locked in a loop were cut short (``cut_cycles``).
VARIANT_RUNNERS: dict[str, dict[str, Any]] = {
    "memoryless": {"cut_cycles": False},
    "memory": {"cut_cycles": False},
}
#: Studies: name -> the variants it compares (``lfe study NAME``).
STUDIES: dict[str, tuple[str, ...]] = {
    "memory": ("memoryless", "memory"),
    "keep-states": ("defaults", "keep_states"),
}
#: The builder seeds every variant is built with.
SEEDS = (0, 1, 2)
FORMAT = "lfe-memory-study"


def _rate(successes: int, n: int) -> dict[str, Any]:
    lo, hi = wilson_interval(successes, n)
    return {"successes": successes, "episodes": n, "success_rate": successes / n, "ci95": [lo, hi]}


def memory_study(
    out: Path,
    *,
    study: str = "memory",
    seeds: tuple[int, ...] = SEEDS,
    variants: tuple[str, ...] | None = None,
    episodes: int = HELD_OUT_EPISODES,
    vision_episodes: int = HELD_OUT_EPISODES,
    peers_from: Path | None = None,
    workers: int | None = None,
    say: Progress = print,
) -> dict[str, Any]:
    """Run the study into ``out`` (module docstring); returns what it wrote.

    ``study``: a ``STUDIES`` name; its variants unless ``variants`` names others. The JSON is
    ``out/NAME_study.json`` (``study_file``).

    ``peers_from``: a folder of trained peers (``KEY/policy.json`` for the keys of Table 1's
    peer rows, ``lfe peers ... --out DIR/KEY``), measured on the same placements.
    """
    from lfe_tools.rollouts.closed_loop import run_map_fast
    from lfe_tools.rollouts.episodes import EpisodeSpec, run_episodes
    from lfe_tools.rollouts.failures import failure_breakdown
    from lfe_tools.rollouts.runners import FastTrialRunner
    from lfe_vision.control import MapPolicy
    from lfe_vision.states.builder import StateSpaceBuilder
    from lfe_vision.states.statemap import StateMap
    from sim_render import PlacementSampler, SceneConfig

    if study not in STUDIES:
        raise ConfigError(f"study must be one of {sorted(STUDIES)}, got {study!r}")
    out = Path(out)
    variants = STUDIES[study] if variants is None else variants
    (out / "maps").mkdir(parents=True, exist_ok=True)
    (out / "rows").mkdir(exist_ok=True)
    cfg = SceneConfig()
    places = {
        kind: PlacementSampler(cfg, kind).sample(episodes, seed=HELD_OUT_SEED)
        for kind in ("visible", "anywhere")
    }
    rows = []
    for variant in variants:
        for seed in seeds:
            path = out / "maps" / f"{variant}_seed{seed}.json"
            done = out / "rows" / f"{variant}_seed{seed}.json"
            if done.exists():  # measured before (an interrupted or partial study)
                rows.append(read_json(done, what="memory study row", error=ConfigError))
                continue
            t0 = time.perf_counter()
            if not path.exists():
                say(f"{variant}, seed {seed}: building")
                runner = FastTrialRunner(**VARIANT_RUNNERS.get(variant, {}))
                try:
                    builder = StateSpaceBuilder(
                        seed=seed,
                        progress=lambda s: say("    " + s),
                        **VARIANTS[variant][1],
                    ).fit(runner, checkpoint=path.with_suffix(".partial.json"))
                finally:
                    runner.close()
                builder.state_map_.metadata["wall_seconds"] = time.perf_counter() - t0
                builder.state_map_.save(path)
            smap = StateMap.load(path)
            meta = smap.metadata
            row: dict[str, Any] = {
                "variant": variant,
                "label": VARIANTS[variant][0],
                "seed": seed,
                "n_states": len(smap),
                "views": smap.view_counts(),
                "memory_states": int(sum(s.memory for s in smap.states)),
                "search_steps": int(meta["search_steps"]),
                "stopped_because": meta["stopped_because"],
                "levels_kept": [lv["level"] for lv in meta["levels"] if lv["kept"]],
                # None for a map the study did not time (built beforehand, copied in)
                "build_seconds": meta.get("wall_seconds"),
            }
            for kind, ps in places.items():
                res = run_map_fast(smap, ps, config=cfg)
                row[f"exact_{kind}"] = {
                    **_rate(int(res["successes"]), len(ps)),
                    "state_share": res["state_share"],
                    "hold_share": res["hold_share"],
                    "fallback_share": res["fallback_share"],
                }
            say(
                f"{variant}, seed {seed}: {len(smap)} states, {row['search_steps']:,} steps; "
                f"exact visible {row['exact_visible']['success_rate']:.1%}, anywhere "
                f"{row['exact_anywhere']['success_rate']:.1%}"
            )
            if seed == seeds[0]:
                if vision_episodes:
                    spec = EpisodeSpec(cfg, smap.to_dict())
                    for kind, ps in places.items():
                        res = run_episodes(
                            spec, ps[:vision_episodes], seed=HELD_OUT_SEED, workers=workers
                        )
                        row[f"vision_{kind}"] = _rate(int(res["successes"]), res["episodes"])
                        say(f"    vision, {kind}: {res['success_rate']:.1%}")
                row["failures_anywhere"] = failure_breakdown(
                    MapPolicy(smap), places["anywhere"], config=cfg
                )
            write_json(done, row, indent=1, default=json_default)
            rows.append(row)
    for key in peer_keys(peers_from):
        done = out / "rows" / f"peer_{key}.json"
        if done.exists():
            rows.append(read_json(done, what="memory study row", error=ConfigError))
            continue
        row = _measure_peer(Path(peers_from) / key / "policy.json", key, places, cfg, say)
        write_json(done, row, indent=1, default=json_default)
        rows.append(row)
    doc = {
        "format": FORMAT,
        "version": 1,
        "held_out_seed": HELD_OUT_SEED,
        "episodes": episodes,
        "vision_episodes": vision_episodes,
        "seeds": list(seeds),
        "rows": rows,
        "summary": summarize([r for r in rows if not r["variant"].startswith("peer:")]),
        "provenance": provenance(),
    }
    write_json(study_file(out, study), doc, indent=1, default=json_default)
    return doc


def study_file(out: Path, study: str) -> Path:
    """Where ``memory_study(out, study=study)`` writes its JSON."""
    return Path(out) / f"{study.replace('-', '_')}_study.json"


def peer_keys(peers_from: Path | None) -> tuple[str, ...]:
    """The Table 1 peer rows (``table1_policies.PEER_ROWS``) whose policy ``peers_from`` holds."""
    if peers_from is None:
        return ()
    from lfe_tools.experiments.table1_policies import PEER_ROWS, peers_in

    return peers_in(Path(peers_from), tuple(PEER_ROWS))


def _measure_peer(
    path: Path,
    key: str,
    places: dict[str, list],
    cfg: Any,
    say: Progress,
) -> dict[str, Any]:
    """A trained peer on the study's placements, on exact features (as every row is compared)."""
    from lfe_tools.experiments.reproduce import LABELS
    from lfe_tools.rollouts.policy_eval import run_policy_fast
    from lfe_vision.baselines.peers import PeerPolicy
    from lfe_vision.policies import load_policy_dict, rule_from_dict

    rep = PeerPolicy.load(path).report
    doc = load_policy_dict(path)
    row: dict[str, Any] = {
        "variant": f"peer:{key}",
        "label": LABELS[key],
        "seed": int((doc.get("config") or {}).get("seed", 0)),
        "policy": str(path),
        "n_states": 0,
        "views": {},
        "memory_states": 0,
        "search_steps": int(rep["search_steps"]),
        "training_steps": int(rep["steps"]),
    }
    for kind, ps in places.items():
        res = run_policy_fast(rule_from_dict(doc), ps, config=cfg)
        row[f"exact_{kind}"] = {
            **_rate(int(res["successes"]), len(ps)),
            "state_share": res["state_share"],
            "hold_share": res["hold_share"],
            "fallback_share": res["fallback_share"],
        }
    say(
        f"peer {key}: exact visible {row['exact_visible']['success_rate']:.1%}, anywhere "
        f"{row['exact_anywhere']['success_rate']:.1%}"
    )
    return row


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per variant: mean, min and max over seeds of the exact-feature success rates and steps."""
    out: dict[str, Any] = {}
    for variant in dict.fromkeys(r["variant"] for r in rows):
        mine = [r for r in rows if r["variant"] == variant]
        entry: dict[str, Any] = {"seeds": [r["seed"] for r in mine]}
        for key in ("exact_visible", "exact_anywhere"):
            v = np.array([r[key]["success_rate"] for r in mine])
            entry[key] = {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max())}
        steps = np.array([r["search_steps"] for r in mine])
        entry["search_steps"] = {"mean": float(steps.mean()), "min": int(steps.min()),
                                 "max": int(steps.max())}  # fmt: skip
        out[variant] = entry
    return out


def memory_markdown(doc: dict[str, Any]) -> str:
    """docs/results.md's memory table: every build, then the mean and range over seeds."""
    lines = [
        "| variant | seed | states (over memory) | search steps | exact, visible (95 % CI) "
        "| exact, anywhere (95 % CI) | vision, visible / anywhere |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]

    def pct(d: dict[str, Any]) -> str:
        lo, hi = d["ci95"]
        return f"{d['success_rate']:.1%} ({lo:.1%}-{hi:.1%})"

    for r in doc["rows"]:
        vision = "-"
        if "vision_visible" in r:
            vis, anyw = r["vision_visible"], r["vision_anywhere"]
            vision = f"{vis['success_rate']:.1%} / {anyw['success_rate']:.1%}"
        states = (
            "none (a network)"
            if r["variant"].startswith("peer:")
            else f"{r['n_states']} ({r['memory_states']})"
        )
        lines.append(
            f"| {r['variant']} | {r['seed']} | {states} "
            f"| {r['search_steps'] / 1e6:.2f} M | {pct(r['exact_visible'])} "
            f"| {pct(r['exact_anywhere'])} | {vision} |"
        )
    for variant, s in doc["summary"].items():

        def span(d: dict[str, float]) -> str:
            return f"{d['mean']:.1%} ({d['min']:.1%}-{d['max']:.1%})"

        lines.append(
            f"| **{variant}, mean (range) over seeds {', '.join(map(str, s['seeds']))}** | "
            f"| | {s['search_steps']['mean'] / 1e6:.2f} M | {span(s['exact_visible'])} "
            f"| {span(s['exact_anywhere'])} | |"
        )
    return "\n".join(lines) + "\n"


def memory_failures_markdown(doc: dict[str, Any]) -> str:
    """The first seed's failure breakdown from ``anywhere`` placements, variant beside variant."""
    from lfe_tools.experiments.table1 import failures_markdown

    first = {
        r["variant"]: {"anywhere": r["failures_anywhere"]}
        for r in doc["rows"]
        if "failures_anywhere" in r
    }
    return failures_markdown(first).rstrip("\n") + "\n"


def memory_findings_markdown(doc: dict[str, Any]) -> str:
    """The issue's targets for the build over memory, each met or missed by the numbers."""
    rows = {(r["variant"], r["seed"]): r for r in doc["rows"]}
    summary = doc["summary"]
    if "memory" not in summary or "memoryless" not in summary:
        return "The study has no memory and memoryless rows to compare."
    mem, base = summary["memory"], summary["memoryless"]
    seeds = mem["seeds"]
    names = ", ".join(map(str, seeds))
    built = [rows[("memory", s)] for s in seeds]
    first = built[0]
    peers = [r for r in doc["rows"] if r["variant"].startswith("peer:")]
    anywhere, visible = mem["exact_anywhere"], mem["exact_visible"]
    gain = anywhere["mean"] - base["exact_anywhere"]["mean"]
    share_vis = min(r["exact_visible"]["state_share"] for r in built)
    share_any = min(r["exact_anywhere"]["state_share"] for r in built)
    rule = max(r["exact_anywhere"]["fallback_share"] for r in built)
    kept = ", ".join(str(r["memory_states"]) for r in built)

    def verdict(ok: bool) -> str:
        return "met" if ok else "missed"

    lines = [
        f"- From `anywhere` placements, mean over builder seeds {names}: {anywhere['mean']:.1%} "
        f"(target 60 %: {verdict(anywhere['mean'] >= 0.60)}); the worst seed "
        f"{anywhere['min']:.1%} (target 50 %: {verdict(anywhere['min'] >= 0.50)}); without "
        f"memory {base['exact_anywhere']['mean']:.1%}, a difference of {100 * gain:+.1f} points "
        f"(target +10: {verdict(gain >= 0.10)}).",
        f"- From `visible` placements, mean {visible['mean']:.1%} (target 95 %: "
        f"{verdict(visible['mean'] >= 0.95)}); without memory "
        f"{base['exact_visible']['mean']:.1%}.",
        f"- Periods in a state, worst seed: {share_vis:.2f} from `visible` (target 0.90: "
        f"{verdict(share_vis >= 0.90)}), {share_any:.2f} from `anywhere` (target 0.70: "
        f"{verdict(share_any >= 0.70)}); a rule acted in {rule:.0%} of them.",
        f"- States over memory in the maps: {kept} (seeds {names}); search steps "
        f"{mem['search_steps']['mean'] / 1e6:.2f} M on average against "
        f"{base['search_steps']['mean'] / 1e6:.2f} M without memory.",
    ]
    if "vision_anywhere" in first:
        lines.append(
            f"- With vision in the loop (seed {seeds[0]}): "
            f"{first['vision_visible']['success_rate']:.1%} from `visible`, "
            f"{first['vision_anywhere']['success_rate']:.1%} from `anywhere`."
        )
    if peers:
        best = max(peers, key=lambda r: r["exact_anywhere"]["success_rate"])
        beats = all(
            first["exact_anywhere"]["ci95"][0] > p["exact_anywhere"]["ci95"][1] for p in peers
        )
        lines.append(
            f"- Against the peers from `anywhere` (exact features): the best, {best['label']}, "
            f"{best['exact_anywhere']['success_rate']:.1%}; the build over memory (seed "
            f"{seeds[0]}) beats every peer beyond the 95 % intervals: {verdict(beats)}."
        )
    return "\n".join(lines) + "\n"


def memory_summary_markdown(doc: dict[str, Any]) -> str:
    """The README's sentence on memory: the headline figures against the target."""
    mem, base = doc["summary"]["memory"], doc["summary"]["memoryless"]
    reached = mem["exact_anywhere"]["mean"] >= 0.60
    return (
        f"States over memory of what left the view (`lfe build-states --memory`) "
        f"{'reach' if reached else 'do not reach'} the 60 % target from `anywhere` placements: "
        f"{mem['exact_anywhere']['mean']:.1%} (mean over builder seeds "
        f"{', '.join(map(str, mem['seeds']))}, exact features, "
        f"{mem['exact_anywhere']['min']:.1%}-{mem['exact_anywhere']['max']:.1%}) against "
        f"{base['exact_anywhere']['mean']:.1%} without memory, and "
        f"{mem['exact_visible']['mean']:.1%} against {base['exact_visible']['mean']:.1%} from "
        "`visible` ones ([the study](docs/results.md#memory)).\n"
    )


def keep_states_summary_markdown(doc: dict[str, Any]) -> str:
    """The README's sentence on ``keep_states``: its figures against the defaults and the target."""
    keep, base = doc["summary"]["keep_states"], doc["summary"]["defaults"]
    seen = {r["variant"]: r for r in doc["rows"] if "vision_anywhere" in r}  # the first seed's
    first, base_first = seen["keep_states"], seen["defaults"]
    anywhere = keep["exact_anywhere"]
    return (
        "Keeping the states of a level that do not lower the closed-loop success "
        "(`lfe build-states --keep-states`, off by default) shoots from more `anywhere` "
        f"placements: {anywhere['mean']:.1%} (mean over builder seeds "
        f"{', '.join(map(str, keep['seeds']))}, exact features, {anywhere['min']:.1%}-"
        f"{anywhere['max']:.1%}) against {base['exact_anywhere']['mean']:.1%} with the "
        f"defaults, {first['vision_anywhere']['success_rate']:.1%} against "
        f"{base_first['vision_anywhere']['success_rate']:.1%} with vision in the loop (seed "
        f"{first['seed']}); {'meeting' if anywhere['mean'] >= 0.60 else 'still below'} the 60 % "
        f"target, with {keep['exact_visible']['mean']:.1%} against "
        f"{base['exact_visible']['mean']:.1%} from `visible` ones, for "
        f"{keep['search_steps']['mean'] / 1e6:.2f} M search steps against "
        f"{base['search_steps']['mean'] / 1e6:.2f} M ([docs/states.md](docs/states.md)).\n"
    )
