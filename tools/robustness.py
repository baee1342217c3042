"""``lfe robustness``: closed-loop success under the paper's disturbances, per strength and method.

For each disturbance of ``sim_render.harness.disturbances.SWEEPS`` and each of its strengths (the other
disturbances at the base level, by default the paper's real robot: 33 ms delay, 100 ms motor
lag, mild noise), every method runs rendered episodes with vision in the loop from the same
seeded held-out placements, once without and once with Kalman smoothing. Writes under ``--out``:

- ``robustness.json``: every cell (success rate, 95 % Wilson interval, failure causes);
- ``robustness.md``: a summary table and one table per disturbance;
- ``<disturbance>.png``: success rate against strength, one line per method x smoothing.

Each finished cell is cached in ``DIR/cells/`` (keyed by everything that determines it), so an
interrupted run continues where it stopped; cells shared by several sweeps (the base level) run
once. Progress lines go to stderr.

Examples::

    lfe robustness --state-map out/map_default.json --out out/robustness
    lfe robustness --state-map out/map_default.json --methods qlearn=out/q.json --out out/rob
    lfe robustness --state-map out/map.json --disturbances sensor_delay frame_drop --episodes 100
    lfe robustness --state-map out/map.json --quick --out /tmp/rob      # a small end-to-end run
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: Variants of every method: perception without and with Kalman smoothing.
VARIANTS = ("raw", "kalman")
#: ``--quick``: few episodes and a short step limit (an end-to-end check, not a measurement).
QUICK_EPISODES, QUICK_MAX_STEPS = 3, 120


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


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``robustness`` subcommand."""
    from sim_render.harness.disturbances import SWEEPS

    p = sub.add_parser(
        "robustness",
        help="closed-loop success under delay, motor lag, noise, light, frame drops",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--state-map", type=Path, required=True, help="the proposed method's map")
    p.add_argument(
        "--methods",
        nargs="+",
        type=parse_method,
        default=[],
        metavar="NAME=PATH",
        help="further saved policies to compare (e.g. qlearn=out/q.json)",
    )
    p.add_argument(
        "--disturbances",
        nargs="+",
        choices=sorted(SWEEPS),
        metavar="NAME",
        help=f"sweeps to run (default: all of {', '.join(SWEEPS)})",
    )
    p.add_argument("--episodes", type=int, help="episodes per cell (default 30; quick: 3)")
    p.add_argument(
        "--base-episodes",
        type=int,
        help="episodes of the base-level cell, which every sweep shares (default 200; quick: 3)",
    )
    p.add_argument(
        "--base", choices=("default", "clean"), default="default", help="level of the others"
    )
    p.add_argument("--out", type=Path, default=Path("out/robustness"))
    p.add_argument("--seed", type=int, help="placement and noise seed (default: held out)")
    p.add_argument("--max-steps", type=int, help="step limit per episode (default: the scene's)")
    p.add_argument("--perception", type=Path, help="PerceptionConfig JSON (smoothing is set here)")
    p.add_argument("--kalman", type=Path, help="JSON of SmoothingConfig fields for 'kalman'")
    p.add_argument(
        "--policy", type=Path, help="JSON of PolicyConfig fields overriding each map's own"
    )
    p.add_argument("--workers", type=int, help="worker processes (default: all cores)")
    p.add_argument(
        "--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS), help="smoothing off/on"
    )
    p.add_argument("--base-only", action="store_true", help="only the base level, no sweeps")
    p.add_argument("--quick", action="store_true", help="two strengths, 3 short episodes a cell")
    p.add_argument("--json", action="store_true", help="print the results JSON")
    p.set_defaults(func=main)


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
) -> dict:
    """Rendered episodes of one policy under one ``Disturbances`` from ``placements``.

    Returns the episodes' summary with per-episode outcomes and steps. Episode ``i`` is seeded
    by ``seed`` and ``i`` alone, so a prefix of the placements gives a prefix of the episodes.
    """
    from sim_render import SceneConfig
    from sim_render.harness.episodes import EpisodeSpec, run_episodes

    scene = SceneConfig() if max_steps is None else SceneConfig(max_steps=max_steps)
    spec = EpisodeSpec(
        disturbances.scene(scene),
        policy,
        perception,
        policy=policy_config,
        frame_hook="sim_render.harness.disturbances:FrameDisturber.from_dict"
        if disturbances.affects_frames
        else None,
        frame_hook_config=disturbances.to_dict() if disturbances.affects_frames else None,
    )
    summary = run_episodes(spec, placements, seed=seed, workers=workers)
    detail = summary.pop("episodes_detail")
    summary["outcomes"] = [d["outcome"] for d in detail]
    summary["steps"] = [d["steps"] for d in detail]
    return summary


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
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Run (or resume) the sweep, write the table, JSON and plots under ``out``; return the JSON."""
    from lfe_vision.errors import ConfigError
    from lfe_vision.perception import PerceptionConfig
    from lfe_vision.policies import load_policy_dict
    from sim_render import PlacementSampler, SceneConfig
    from sim_render.harness.disturbances import CLEAN, DEFAULT, SWEEPS
    from sim_render.harness.protocol import HELD_OUT_SEED

    say = progress or (lambda line: None)
    names = list(disturbances or (list(SWEEPS) if not quick else ["sensor_delay", "frame_drop"]))
    names = [] if base_only else names
    variants = list(variants or VARIANTS)
    if not variants or set(variants) - set(VARIANTS):
        raise ConfigError(f"variants must be some of {VARIANTS}, got {variants!r}")
    for name in names:
        if name not in SWEEPS:
            raise ConfigError(f"unknown disturbance {name!r}; known: {sorted(SWEEPS)}")
    episodes = episodes or (QUICK_EPISODES if quick else 30)
    base_episodes = base_episodes or (QUICK_EPISODES if quick else 200)
    base_episodes = max(base_episodes, episodes)
    if episodes < 1:
        raise ConfigError(f"episodes must be >= 1, got {episodes!r}")
    max_steps = max_steps or (QUICK_MAX_STEPS if quick else None)
    seed = HELD_OUT_SEED if seed is None else seed
    base_d = DEFAULT if base == "default" else CLEAN
    all_methods = [Method("proposed", Path(state_map)), *(methods or [])]
    if len({m.name for m in all_methods}) != len(all_methods):
        raise ConfigError(f"method names must be unique, got {[m.name for m in all_methods]}")
    policies = {m.name: load_policy_dict(m.path) for m in all_methods}
    pcfg = PerceptionConfig.load(perception).to_dict() if perception else None
    kal = json.loads(Path(kalman).read_text()) if kalman else None
    pol = json.loads(Path(policy).read_text()) if policy else None
    if kal is not None:
        _perception_dict(pcfg, "kalman", kal)  # validate early
    # One placement list; a cell of n episodes takes its first n (the same starts everywhere).
    placements = PlacementSampler(SceneConfig(), "visible").sample(base_episodes, seed=seed)
    out = Path(out)
    cells_dir = out / "cells"
    cells_dir.mkdir(parents=True, exist_ok=True)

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
    jobs = [(m, v, k) for k in order for m in all_methods for v in variants]
    t0 = time.perf_counter()
    results: dict[tuple[str, str, str], dict] = {}
    for i, (m, variant, key) in enumerate(jobs, 1):
        d = unique[key]
        n = base_episodes if d == base_d else episodes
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
        path = cells_dir / f"{m.name}__{variant}__{_digest(ident)}.json"
        label = _label(d, base_d)
        if path.exists():
            results[(m.name, variant, key)] = json.loads(path.read_text())["summary"]
            say(f"[{i}/{len(jobs)}] {m.name}/{variant} {label}: cached")
            continue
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
        )
        summary["seconds"] = time.perf_counter() - t
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"cell": ident, "summary": summary}, default=float))
        os.replace(tmp, path)  # atomic: an interrupted run leaves whole cells only
        results[(m.name, variant, key)] = summary
        say(
            f"[{i}/{len(jobs)}] {m.name}/{variant} {label}: {summary['successes']}/{n} scored "
            f"({_pct(summary)}) in {time.perf_counter() - t:.0f} s"
        )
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
    report["wall_seconds"] = time.perf_counter() - t0  # this invocation
    report["policy_config"] = pol  # None: each map drives with the config it records
    # Time the cells took when they ran (a resumed run's total, pool start-up included).
    timed = [r["seconds"] for r in results.values() if "seconds" in r]
    report["cell_seconds"] = sum(timed) if len(timed) == len(results) else None
    report["max_steps"] = max_steps
    (out / "robustness.json").write_text(json.dumps(report, indent=2, default=float))
    (out / "robustness.md").write_text(markdown(report))
    report["plots"] = plot(report, out)
    (out / "robustness.json").write_text(json.dumps(report, indent=2, default=float))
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
    from sim_render.harness.disturbances import SWEEPS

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
def _pct(cell: dict) -> str:
    lo, hi = cell["ci95"]
    return f"{100 * cell['success_rate']:.1f} % ({100 * lo:.1f}-{100 * hi:.1f})"


def _shares(cell: dict) -> str:
    if cell.get("state_share") is None:
        return "-"
    return f"{cell['state_share']:.2f} / {cell['hold_share']:.2f} / {cell['fallback_share']:.2f}"


def markdown(report: dict) -> str:
    """The Markdown tables of a ``robustness`` report."""
    lines = report["lines"]
    out = [
        "# Robustness: closed-loop success with vision in the loop",
        "",
        f"Success rate (95 % Wilson interval) from the same seeded held-out `visible` placements "
        f"(seed {report['seed']}); {report['episodes']} episodes per cell, "
        f"{report['base_episodes']} at the base level. Base level (the other disturbances): "
        + ", ".join(f"{k}={v}" for k, v in report["base"].items())
        + ".",
        "",
        "## Summary",
        "",
        "| disturbance | strengths | " + " | ".join(f"{ln}: base / worst" for ln in lines) + " |",
        "|---|---|" + "---:|" * len(lines),
    ]
    base = report["base_level"]
    for sw in report["sweeps"]:
        cells = []
        for ln in lines:
            worst = min(sw["results"][ln], key=lambda c: c["success_rate"])
            cells.append(
                f"{100 * base[ln]['success_rate']:.0f} / {100 * worst['success_rate']:.0f} %"
            )
        strengths = ", ".join(f"{s:g}" for s in sw["strengths"])
        out.append(f"| {sw['name']} | {strengths} | " + " | ".join(cells) + " |")
    out += ["", "Base level: " + "; ".join(f"{ln} {_pct(base[ln])}" for ln in lines), ""]
    out += [
        "Periods at the base level by what chose the action (state / map-derived hold / "
        "hand-written rule): "
        + "; ".join(f"{ln} {_shares(base[ln])}" for ln in lines)
        + (f". Policy config: {report['policy_config']}." if report.get("policy_config") else "."),
        "",
    ]
    for sw in report["sweeps"]:
        out += [
            f"## {sw['name']}: {sw['label']}",
            "",
            "| strength | " + " | ".join(lines) + " |",
            "|---:|" + "---:|" * len(lines),
        ]
        for j, s in enumerate(sw["strengths"]):
            mark = " (base)" if s == sw["base_strength"] else ""
            row = " | ".join(_pct(sw["results"][ln][j]) for ln in lines)
            out.append(f"| {s:g}{mark} | {row} |")
        out.append("")
    return "\n".join(out)


def plot(report: dict, out: Path) -> list[str]:
    """One PNG per disturbance: success rate against strength, one line per method x variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for sw in report["sweeps"]:
        fig, ax = plt.subplots(figsize=(5.5, 3.6), dpi=100)
        xs = sw["strengths"]
        for k, ln in enumerate(report["lines"]):
            cells = sw["results"][ln]
            y = [c["success_rate"] for c in cells]
            err = [
                [c["success_rate"] - c["ci95"][0] for c in cells],
                [c["ci95"][1] - c["success_rate"] for c in cells],
            ]
            dx = (k - (len(report["lines"]) - 1) / 2) * 0.008 * (max(xs) - min(xs) or 1)
            ax.errorbar(
                [x + dx for x in xs],
                y,
                yerr=err,
                marker="o",
                capsize=3,
                linestyle="--" if ln.endswith("/kalman") else "-",
                label=ln,
            )
        ax.axvline(sw["base_strength"], color="0.7", linewidth=1, zorder=0)
        ax.set_ylim(0, 1.02)
        ax.set_xlabel(sw["label"])
        ax.set_ylabel("success rate")
        ax.set_title(f"{sw['name']} (vision in the loop)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
        fig.tight_layout()
        path = out / f"{sw['name']}.png"
        fig.savefig(path)
        plt.close(fig)
        paths.append(str(path))
    return paths


def main(args: argparse.Namespace) -> int:
    """Run the sweep and print where it wrote."""
    report = robustness(
        args.state_map,
        methods=args.methods,
        disturbances=args.disturbances,
        episodes=args.episodes,
        base_episodes=args.base_episodes,
        base=args.base,
        out=args.out,
        seed=args.seed,
        max_steps=args.max_steps,
        perception=args.perception,
        kalman=args.kalman,
        policy=args.policy,
        workers=args.workers,
        quick=args.quick,
        variants=args.variants,
        base_only=args.base_only,
        progress=lambda line: print(line, file=sys.stderr, flush=True),
    )
    if args.json:
        print(json.dumps(report, indent=2, default=float))
    else:
        base = report["base_level"]
        print(
            f"wrote {args.out / 'robustness.md'}, robustness.json and {len(report['plots'])} plots "
            f"in {report['wall_seconds']:.0f} s; base level: "
            + "; ".join(f"{ln} {_pct(c)}" for ln, c in base.items())
        )
    return 0
