"""Closed-loop success under the paper's disturbances, per strength and method: ``lfe robustness``.

For each disturbance of ``lfe_tools.rollouts.disturbances.SWEEPS`` and each of its strengths
(the other disturbances at the base level), every method runs rendered episodes with vision in
the loop from the same seeded held-out placements, once without and once with Kalman
smoothing. With ``appearances`` (``--appearance``), the base level also runs under each of
those appearance presets (``sim_render.presets``; the base level itself is ``studio``), the
same starts and disturbances. ``robustness(state_map, ...)`` writes ``robustness.json``,
``robustness.md`` and one ``<disturbance>.png`` per sweep under ``out``.

Every (method, variant, disturbances) cell is de-duplicated (the base level, which every sweep
shares, runs once) and cached through the one ``RunCache`` (``lfe_vision.checkpoint``) in
``out/cells/``, keyed by everything that determines it: an interrupted run continues where it
stopped, and runs of other settings share the cells they have in common.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lfe_tools.experiments.robustness_report import format_rate, markdown, plot
from lfe_tools.running.provenance import provenance
from lfe_vision.checkpoint import RunCache
from lfe_vision.jsonfile import (
    json_default,
    write_json,
    write_text_atomic,
)
from lfe_vision.outputs import locks_outputs
from lfe_vision.progress import Progress

#: Variants of every method: perception without and with Kalman smoothing.
VARIANTS = ("raw", "kalman")
#: ``--quick``: few episodes and a short step limit (an end-to-end check, not a measurement).
QUICK_EPISODES, QUICK_MAX_STEPS = 3, 120
CELL_EPISODES, BASE_EPISODES = 30, 200  # episodes per sweep cell; of the shared base-level cell


@dataclass(frozen=True)
class Method:
    """A saved policy (any ``lfe_vision.policies`` format) under a short name."""

    name: str
    path: Path


def parse_method(text: str) -> Method:
    """``name=path`` -> ``Method``; raises ``argparse.ArgumentTypeError`` on a bad spec."""
    name, sep, path = text.partition("=")
    if not sep or not name or not path or "/" in name:
        raise argparse.ArgumentTypeError(
            f"expected NAME=PATH (e.g. qlearn=out/q.json), got {text!r}"
        )
    return Method(name, Path(path))


# -- cells ----------------------------------------------------------------------------------
def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _changes(values: dict, defaults: dict) -> dict:
    """The entries of ``values`` that differ from ``defaults`` (nested dicts too).

    Cells are keyed by these, so a field added later with its default keeps old cells valid.
    """
    out = {}
    for k, v in values.items():
        if isinstance(v, dict) and isinstance(defaults.get(k), dict):
            sub = _changes(v, defaults[k])
            if sub:
                out[k] = sub
        elif k not in defaults or defaults[k] != v:
            out[k] = v
    return out


def _perception_dict(base: dict | None, variant: str, kalman: dict | None) -> dict:
    from lfe_vision.perception import PerceptionConfig

    cfg = PerceptionConfig.from_dict(base) if base else PerceptionConfig()
    smooth = dataclasses.replace(
        cfg.smoothing, enabled=variant == "kalman", **(kalman or {} if variant == "kalman" else {})
    )
    return dataclasses.replace(cfg, smoothing=smooth).to_dict()


def run_cell(
    policy: dict,
    disturbances: Any,
    placements: list,
    *,
    perception: dict,
    policy_config: dict | None,
    seed: int,
    max_steps: int | None,
    workers: int | None,
    backend: Any = None,
    appearance: str = "studio",
) -> dict:
    """Rendered episodes of one policy under one ``Disturbances`` from ``placements``.

    Returns the episodes' summary with per-episode outcomes and steps. Episode ``i`` is seeded
    by ``seed`` and ``i`` alone, so a prefix of the placements gives a prefix of the episodes,
    whatever ``backend`` (an ``execution.Backend``; None: local processes) runs them.
    """
    from lfe_tools.rollouts.episodes import EpisodeSpec, run_episodes
    from sim_render import SceneConfig

    scene = SceneConfig() if max_steps is None else SceneConfig(max_steps=max_steps)
    spec = EpisodeSpec(
        disturbances.scene(scene),
        policy,
        perception,
        policy=policy_config,
        frame_hook="lfe_tools.rollouts.disturbances:FrameDisturber.from_dict"
        if disturbances.affects_frames
        else None,
        frame_hook_config=disturbances.to_dict() if disturbances.affects_frames else None,
        appearance=appearance,
    )
    summary = run_episodes(spec, placements, seed=seed, workers=workers, backend=backend)
    detail = summary.pop("episodes_detail")
    summary["outcomes"] = [d["outcome"] for d in detail]
    summary["steps"] = [d["steps"] for d in detail]
    return summary


@locks_outputs(out="dir")
def robustness(
    state_map: Path,
    *,
    methods: list[Method] | None = None,
    disturbances: list[str] | None = None,
    episodes: int | None = None,
    base_episodes: int | None = None,
    base: str = "default",
    out: Path = Path("out/robustness"),
    seed: int | None = None,
    max_steps: int | None = None,
    perception: Path | None = None,
    kalman: Path | None = None,
    policy: Path | None = None,
    workers: int | None = None,
    quick: bool = False,
    variants: list[str] | None = None,
    base_only: bool = False,
    progress: Progress | None = None,
    backend: Any = None,
    appearances: list[str] | None = None,
) -> dict:
    """Run (or resume) the sweep, write the table, JSON and plots under ``out``; return the JSON.

    ``appearances``: presets the base level also runs under (``episodes`` each; ``studio`` is
    the base level's own).

    ``backend``: an ``execution.Backend`` for each cell's rendered episodes (None: local
    processes); like ``workers`` it is not part of a cell's cache key.
    """
    from lfe_tools.rollouts.disturbances import CLEAN, DEFAULT, SWEEPS
    from lfe_tools.rollouts.protocol import HELD_OUT_SEED
    from lfe_vision.errors import ConfigError
    from lfe_vision.jsonfile import read_json
    from lfe_vision.perception import PerceptionConfig
    from lfe_vision.policies import load_policy
    from sim_render import PlacementSampler, SceneConfig
    from sim_render.presets import preset as resolve_preset

    say = progress or (lambda line: None)
    names = list(disturbances or (list(SWEEPS) if not quick else ["sensor_delay", "frame_drop"]))
    names = [] if base_only else names
    looks = [resolve_preset(a).name for a in appearances or []]  # unknown: a ConfigError
    looks = [a for a in dict.fromkeys(looks) if a != "studio"]
    variants = list(variants or VARIANTS)
    if not variants or set(variants) - set(VARIANTS):
        raise ConfigError(f"variants must be some of {VARIANTS}, got {variants!r}")
    for name in names:
        if name not in SWEEPS:
            raise ConfigError(f"unknown disturbance {name!r}; known: {sorted(SWEEPS)}")
    episodes = episodes if episodes is not None else (QUICK_EPISODES if quick else CELL_EPISODES)
    if base_episodes is None:
        base_episodes = QUICK_EPISODES if quick else BASE_EPISODES
    for what, v in (("episodes", episodes), ("base_episodes", base_episodes)):
        if v < 1:
            raise ConfigError(f"{what} must be >= 1, got {v!r}")
    base_episodes = max(base_episodes, episodes)
    max_steps = max_steps if max_steps is not None else (QUICK_MAX_STEPS if quick else None)
    if max_steps is not None and max_steps < 1:
        raise ConfigError(f"max_steps must be >= 1, got {max_steps!r}")
    seed = HELD_OUT_SEED if seed is None else seed
    base_d = DEFAULT if base == "default" else CLEAN
    all_methods = [Method("proposed", Path(state_map)), *(methods or [])]
    if len({m.name for m in all_methods}) != len(all_methods):
        raise ConfigError(f"method names must be unique, got {[m.name for m in all_methods]}")
    pol = read_json(policy, what="PolicyConfig file", error=ConfigError) if policy else None
    if pol is not None:
        from lfe_vision.control import PolicyConfig

        PolicyConfig.from_dict(pol, f"PolicyConfig file {policy}")  # checked, naming the file
    policies = {m.name: load_policy(m.path, pol) for m in all_methods}  # errors name the file
    pcfg = PerceptionConfig.load(perception).to_dict() if perception else None
    from lfe_vision.perception.config import load_smoothing

    kal = load_smoothing(kalman) if kalman else None
    if kal is not None:
        _perception_dict(pcfg, "kalman", kal)  # validate early
    # One placement list; a cell of n episodes takes its first n (the same starts everywhere).
    placements = PlacementSampler(SceneConfig(), "visible").sample(base_episodes, seed=seed)
    out = Path(out)
    cache = RunCache(out, None, say, folder="cells", indent=None)

    # Every (method, variant, disturbances) cell, deduplicated.
    grid: list[tuple[str, float, Any]] = []  # (sweep, strength, Disturbances)
    for name in names:
        sweep = SWEEPS[name]
        for s in sweep.quick if quick else sweep.strengths:
            grid.append((name, s, sweep.at(base_d, s)))
    unique = {}
    for _, _, d in grid:
        unique.setdefault(_digest(d.to_dict()), d)
    if _digest(base_d.to_dict()) not in unique:
        unique[_digest(base_d.to_dict())] = base_d
    # The base level first (every sweep shares it), then sweep by sweep, all lines of a strength
    # together: a partial run already compares the methods.
    base_key = _digest(base_d.to_dict())
    order = [base_key] + [k for k in unique if k != base_key]
    jobs = [(m, v, k, "studio") for k in order for m in all_methods for v in variants]
    jobs += [(m, v, base_key, a) for a in looks for m in all_methods for v in variants]
    t0 = time.perf_counter()
    results: dict[tuple[str, str, str], dict] = {}
    for i, (m, variant, key, look) in enumerate(jobs, 1):
        d = unique[key]
        n = base_episodes if d == base_d and look == "studio" else episodes
        percept = _perception_dict(pcfg, variant, kal)
        ident = {
            "policy": _digest(policies[m.name]),
            "disturbances": d.to_dict(),
            "perception": _changes(percept, PerceptionConfig().to_dict()),
            "policy_config": pol,
            "episodes": n,
            "seed": seed,
            "max_steps": max_steps,
            "version": 3,
        }
        head = f"[{i}/{len(jobs)}] {m.name}/{variant} {_label(d, base_d)}"
        if look != "studio":  # studio cells keep the keys they had before appearances
            ident["appearance"] = look
            head += f" on {look}"

        def make(m=m, d=d, n=n, percept=percept, ident=ident, head=head, look=look) -> dict:
            t = time.perf_counter()
            summary = run_cell(
                policies[m.name],
                d,
                placements[:n],
                perception=percept,
                policy_config=pol,
                seed=seed,
                max_steps=max_steps,
                workers=workers,
                backend=backend,
                appearance=look,
            )
            summary["seconds"] = time.perf_counter() - t
            say(
                f"{head}: {summary['successes']}/{n} scored "
                f"({format_rate(summary)}) in {time.perf_counter() - t:.0f} s"
            )
            return {"cell": ident, "summary": summary}

        cell = cache.get(f"{m.name}__{variant}__{_digest(ident)}", make, note=f"{head}: cached")
        results[(m.name, variant, key if look == "studio" else f"{key}@{look}")] = cell["summary"]
    report = _report(
        names,
        grid,
        unique,
        results,
        all_methods,
        variants,
        base_d,
        episodes,
        base_episodes,
        seed,
        quick,
    )
    if looks:
        report["appearances"] = {
            "presets": looks,
            "episodes": episodes,
            "results": {
                f"{m.name}/{v}": [_cell(results[(m.name, v, f"{base_key}@{a}")]) for a in looks]
                for m in all_methods
                for v in variants
            },
        }
    report["wall_seconds"] = time.perf_counter() - t0  # this invocation
    report["policy_config"] = pol  # None: each map drives with the config it records
    # Time the cells took when they ran (a resumed run's total, pool start-up included).
    timed = [r["seconds"] for r in results.values() if "seconds" in r]
    report["cell_seconds"] = sum(timed) if len(timed) == len(results) else None
    report["max_steps"] = max_steps
    write_json(out / "robustness.json", report, indent=2, default=json_default)
    write_text_atomic(out / "robustness.md", markdown(report))
    report["plots"] = plot(report, out)
    write_json(out / "robustness.json", report, indent=2, default=json_default)
    return report


def _label(d: Any, base: Any) -> str:
    diff = {k: v for k, v in d.to_dict().items() if base.to_dict()[k] != v}
    return "base" if not diff else ", ".join(f"{k}={v}" for k, v in diff.items())


def _cell(summary: dict) -> dict:
    cell = {
        k: summary[k]
        for k in ("episodes", "successes", "success_rate", "ci95", "mean_steps", "failure_causes")
    }
    # What chose the actions (shares of control periods; cells from before had none).
    for k in ("state_share", "hold_share", "fallback_share"):
        cell[k] = summary.get(k)
    if not cell["successes"]:
        cell["mean_steps"] = None  # no goal scored (JSON has no NaN)
    return cell


def _report(
    names, grid, unique, results, methods, variants, base_d, episodes, base_episodes, seed, quick
):
    from lfe_tools.rollouts.disturbances import SWEEPS

    lines = [f"{m.name}/{v}" for m in methods for v in variants]
    base_key = _digest(base_d.to_dict())
    sweeps = []
    for name in names:
        sweep = SWEEPS[name]
        rows = [(s, d) for n, s, d in grid if n == name]
        sweeps.append(
            {
                "name": name,
                "field": sweep.field,
                "label": sweep.label,
                "strengths": [s for s, _ in rows],
                "base_strength": getattr(base_d, sweep.field),
                "results": {
                    f"{m.name}/{v}": [
                        _cell(results[(m.name, v, _digest(d.to_dict()))]) for _, d in rows
                    ]
                    for m in methods
                    for v in variants
                },
            }
        )
    return {
        "format": "lfe-robustness",
        "version": 1,
        "provenance": provenance(),
        "base": base_d.to_dict(),
        "methods": {m.name: str(m.path) for m in methods},
        "lines": lines,
        "episodes": episodes,
        "base_episodes": base_episodes,
        "seed": seed,
        "quick": quick,
        "base_level": {
            f"{m.name}/{v}": _cell(results[(m.name, v, base_key)])
            for m in methods
            for v in variants
        },
        "sweeps": sweeps,
    }


# -- output ---------------------------------------------------------------------------------
