"""``lfe reproduce``: the paper's Table 1 (and our variants) in one command, plus Figure 5.

Every method builds or learns its policy, then runs with vision in the loop (rendered frames ->
perception -> controller, ``sim_render.episodes.run_episodes``) from the same seeded held-out
placements (``replay.HELD_OUT_SEED``): ``visible`` ones and ``anywhere`` ones. Methods:

- ``previous``: the previous work, Q-learning on the 319 hand-made states (``lfe qlearn``);
  its search steps are the steps to its plateau (``qlearning.search_time``);
- ``paper`` / ``split``: the proposed builder, one ellipsoid per action / split clusters,
  with the paper's stop ("the state space is almost covered": geometric coverage,
  ``StateSpaceBuilder(coverage="states")``), so they grow several levels;
- ``gaussian``: the same with the Gaussian boundary (``states/boundary.py``);
- ``kd``: a kd-tree partition of the paper-mode build's kept vectors (``baselines/kdtree.py``;
  the same trials, so the same search steps);
- ``default``: the builder's defaults: paper mode, stopped by closed-loop coverage (the map
  shoots from 95 % of the feasible starts of its coverage check);
- ``lean``: the same with ``Scale.lean_starts`` start placements per level (40 at full scale);
- ``fallback``: a reference, not a method: an empty state map, so the controller's documented
  fallback rule (``lfe_vision.control``) drives alone, with no search at all. What a learned
  policy adds is its distance above this row.

Writes under DIR: ``table1.md``, ``table1.json``, ``figure5_level1.png``,
``figure5_level2.png``, ``figure5.json``, ``figure5.rrd`` (Figure 5 of the paper-mode map), the
policies (``policies/``) and one cache file per finished step (``rows/``): an interrupted run
continues where it stopped when started again with the same DIR and scale.

Scales: ``tiny`` (seconds: tests), ``small`` (minutes: ``make demo``), ``full`` (hours: the
builder's defaults, Q-learning over its grid; see the README for the time it took).

Examples::

    lfe reproduce --out out/reproduce                    # small scale
    lfe reproduce --full --out out/reproduce_full         # the complete run (hours)
    lfe reproduce --full --q-table out/q.json --out out/reproduce_full   # reuse a trained Q table
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from lfe_vision.tools.replay import HELD_OUT_SEED

#: Method keys in table order, and their row labels.
METHODS = ("previous", "paper", "split", "gaussian", "kd", "default", "lean", "fallback")
LABELS = {
    "previous": "Previous work: Q-learning, 319 hand-made states",
    "paper": "Proposed, paper mode (one ellipsoid per action), the paper's stop",
    "split": "Proposed, split mode, the paper's stop",
    "gaussian": "Variant: Gaussian boundary (chi2(5) 0.9 quantile), the paper's stop",
    "kd": "Variant: kd-tree leaves (same trials as paper mode)",
    "default": "Proposed, paper mode, closed-loop coverage stop (the default)",
    "lean": "Proposed, the default with fewer starts per level (lean)",
    "fallback": "Reference: the fallback rule alone (empty map, no search)",
}
#: The paper's Table 1 (states, search steps, success rate %).
PAPER = {"previous": (243, 500e6, 77.4), "paper": (33, 41e6, 83.3)}


@dataclass(frozen=True)
class Scale:
    """How much work each method gets (see the module docstring)."""

    name: str
    starts: int  # builder start placements per level (paper, gaussian)
    split_starts: int  # the same for split mode
    max_levels: int
    min_points: int  # builder minimum points per state (and kd minimum leaf size)
    min_trials: int
    max_trial_steps: int  # builder trial step limit (its default: 150)
    q_steps: int  # Q-learning search steps (per grid setting)
    q_grid: bool
    q_batch: int
    q_eval_episodes: int  # validation placements of the Q-learning curve
    q_evals: int  # evaluations over the run (the learning curve's points)
    episodes: int  # rendered held-out episodes per method from visible placements
    episodes_anywhere: int  # ... and from anywhere placements
    fast_episodes: int  # exact-feature episodes (visible) per method, 0 = skip
    episode_limit: int | None = None  # step limit of evaluation episodes (None: the scene's)
    workers: int | None = None  # rendering processes (None: all cores)
    lean_starts: int = 40  # start placements per level of the ``lean`` row
    coverage_samples: int = 500  # feasible starts of the builder's closed-loop coverage check
    figure_grid: int = 36  # Figure 5 grid points per axis


SCALES = {
    "tiny": Scale(
        "tiny", starts=16, split_starts=16, max_levels=2, min_points=10, min_trials=2,
        max_trial_steps=150, q_steps=4_096, q_grid=False, q_batch=32, q_eval_episodes=4,
        q_evals=2, episodes=1, episodes_anywhere=1, fast_episodes=4, episode_limit=30,
        workers=1, figure_grid=12, lean_starts=12, coverage_samples=60,
    ),
    "small": Scale(
        "small", starts=60, split_starts=60, max_levels=3, min_points=40, min_trials=5,
        max_trial_steps=150, q_steps=150_000, q_grid=False, q_batch=128, q_eval_episodes=40,
        q_evals=6, episodes=10, episodes_anywhere=5, fast_episodes=100, lean_starts=20,
        coverage_samples=200,
    ),
    "full": Scale(
        "full", starts=300, split_starts=600, max_levels=8, min_points=40, min_trials=5,
        max_trial_steps=150, q_steps=5_000_000, q_grid=True, q_batch=128, q_eval_episodes=100,
        q_evals=20, episodes=300, episodes_anywhere=100, fast_episodes=300,
    ),
}  # fmt: skip


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``reproduce`` subcommand."""
    p = sub.add_parser(
        "reproduce",
        help="Table 1 (previous work, proposed, variants) and Figure 5",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--out", type=Path, default=Path("out/reproduce"), help="output folder DIR")
    p.add_argument("--scale", choices=tuple(SCALES), default="small")
    p.add_argument("--full", action="store_true", help="the complete run (same as --scale full)")
    p.add_argument("--q-table", type=Path, help="reuse a trained lfe-q-table file (lfe qlearn)")
    p.add_argument("--workers", type=int, help="rendering processes (default: all cores)")
    p.add_argument(
        "--restart", action="store_true", help="discard a cached run of other settings in DIR"
    )
    p.add_argument("--json", action="store_true", help="print table1.json at the end")
    p.set_defaults(func=main)


# -- caching -----------------------------------------------------------------------------------
class _Cache:
    """One JSON file per finished step under ``DIR/rows``; a run continues from them."""

    def __init__(
        self, out: Path, scale: Scale, say: Callable[[str], None], restart: bool = False
    ) -> None:
        import shutil

        from lfe_vision.errors import ConfigError

        self.out, self.say = out, say
        run = {"scale": asdict(scale), "held_out_seed": HELD_OUT_SEED}
        path = out / "run.json"
        if path.exists() and json.loads(path.read_text()) != run:
            if not restart:
                raise ConfigError(
                    f"{out} holds a run at another scale or seed "
                    f"({json.loads(path.read_text())['scale']['name']}); use another --out, "
                    "or --restart to discard it"
                )
            say(f"  {out} holds a run with other settings: starting again")
            for sub in ("rows", "policies"):  # only what reproduce wrote
                shutil.rmtree(out / sub, ignore_errors=True)
        (out / "rows").mkdir(parents=True, exist_ok=True)
        (out / "policies").mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(run, indent=1))

    def get(self, key: str, make: Callable[[], dict]) -> dict:
        path = self.out / "rows" / f"{key}.json"
        if path.exists():
            self.say(f"  {key}: cached ({path})")
            return json.loads(path.read_text())
        value = make()
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(value, indent=1, default=_json_default))
        tmp.replace(path)
        return value


def _json_default(x: Any) -> Any:
    import numpy as np

    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


# -- building / learning -------------------------------------------------------------------------
def _build(
    runner: Any,
    scale: Scale,
    mode: str,
    boundary: str,
    policy_path: Path,
    say,
    coverage: str = "states",
) -> tuple[dict, Any]:
    """Run the ellipsoid builder on ``runner``, save its map; return (row info, builder)."""
    from lfe_vision.states.builder import StateSpaceBuilder

    t0 = time.perf_counter()
    builder = StateSpaceBuilder(
        mode=mode,
        boundary=boundary,
        starts_per_level=scale.split_starts if mode == "split" else scale.starts,
        max_levels=scale.max_levels,
        min_points=scale.min_points,
        min_trials=scale.min_trials,
        max_trial_steps=scale.max_trial_steps,
        coverage=coverage,
        coverage_samples=scale.coverage_samples,
        seed=0,
        progress=lambda s: say("    " + s),
    ).fit(runner)
    wall = time.perf_counter() - t0
    builder.state_map_.save(policy_path)
    info = {
        "policy": str(policy_path),
        "n_states": len(builder.state_map_),
        "search_steps": builder.search_steps_,
        "coverage": builder.coverage_,
        "coverage_measure": coverage,
        "state_coverage": builder.state_coverage_,
        "coverage_steps": builder.coverage_steps_,
        "stopped_because": builder.stopped_because_,
        "levels": len(builder.report_),
        "wall_seconds": wall,
    }
    return info, builder


def _build_paper(runner: Any, scale: Scale, out: Path, say) -> dict:
    import numpy as np

    path = out / "policies" / "paper.json"
    info, builder = _build(runner, scale, "paper", "concentration", path, say)
    pos = builder.positives_
    np.savez(out / "policies" / "paper.positives.npz", **asdict(pos))
    info["positives"] = int(len(pos.actions))
    return info


def _build_kd(scale: Scale, out: Path, paper: dict, say) -> dict:
    import numpy as np

    from lfe_vision.baselines.kdtree import KdConfig, KdStates

    t0 = time.perf_counter()
    with np.load(out / "policies" / "paper.positives.npz") as pos:
        kd = KdStates.fit(
            pos["vectors"], pos["actions"], pos["levels"], KdConfig(min_leaf=scale.min_points)
        )
    fit = time.perf_counter() - t0
    kd.metadata.update({"search_steps": paper["search_steps"], "source": paper["policy"]})
    path = kd.save(out / "policies" / "kd.json")
    say(f"    {len(kd)} leaves from {kd.metadata['points']:,} kept vectors in {fit:.1f} s")
    return {
        "policy": str(path),
        "n_states": len(kd),
        "search_steps": paper["search_steps"],
        "wall_seconds": paper["wall_seconds"] + fit,
        "fit_seconds": fit,
        "points": kd.metadata["points"],
    }


def _empty_map(out: Path) -> dict:
    """The ``fallback`` reference row's policy: a state map with no states."""
    from lfe_vision.states.statemap import StateMap

    path = StateMap([], {"note": "empty map: the fallback rule alone"}).save(
        out / "policies" / "fallback.json"
    )
    return {"policy": str(path), "n_states": 0, "search_steps": 0, "wall_seconds": 0.0}


def train_previous_work(scale: Scale, out: Path, say, q_table: Path | None = None) -> dict:
    """Q-learning on the 319 hand-made states (``lfe qlearn``), or a given trained table."""
    from lfe_vision.tools.qlearn import qlearn

    from lfe_vision.baselines.qpolicy import QTablePolicy

    if q_table is not None:
        pol = QTablePolicy.load(q_table)
        rep = pol.report
        if "search_steps" not in rep:
            from lfe_vision.errors import ConfigError

            raise ConfigError(f"{q_table} has no training report (search_steps); train it again")
        say(f"    reusing {q_table}: {rep['search_steps']:,} search steps to the plateau")
        return {
            "policy": str(q_table),
            "n_states": int(rep.get("n_states", 319)),
            "search_steps": int(rep["search_steps"]),
            "wall_seconds": float(rep.get("wall_seconds", float("nan"))),
            "reused": True,
            "report": {k: v for k, v in rep.items() if k != "curve"},
        }
    from lfe_vision.baselines.qlearning import QLearningConfig

    cfg = QLearningConfig(
        total_steps=scale.q_steps,
        batch_size=scale.q_batch,
        eval_interval=max(scale.q_batch, scale.q_steps // scale.q_evals),
        seed=0,
    )
    path = out / "policies" / "previous.json"
    t0 = time.perf_counter()
    rep = qlearn(
        path,
        cfg,
        grid=scale.q_grid,
        resume=True,
        eval_episodes=scale.q_eval_episodes,
        test_episodes=max(1, scale.fast_episodes),
        progress=lambda s: say("    " + s),
    )
    return {
        "policy": str(path),
        "n_states": int(rep["n_states"]),
        "search_steps": int(rep["search_steps"]),
        "wall_seconds": time.perf_counter() - t0,
        "states_visited": rep["states_visited"],
        "plateau": rep["plateau"],
        "best": rep["best"],
        "grid": rep["grid"],
        "curve": rep["curve"],
    }


# -- evaluation ----------------------------------------------------------------------------------
def _scene(scale: Scale):
    from sim_render import SceneConfig

    cfg = SceneConfig()
    return replace(cfg, max_steps=scale.episode_limit) if scale.episode_limit else cfg


def _evaluate_rendered(policy_path: str, scale: Scale, say) -> dict:
    """Rendered episodes from the held-out visible and anywhere placements (one worker pool).

    Returns ``{"visible": summary, "anywhere": summary, "wall_seconds": ...}``; the episodes
    are seeded by their index in the joined list (visible first), as ``run_episodes`` does.
    """
    import numpy as np

    from lfe_vision.evaluation import summarize_episodes
    from lfe_vision.policies import load_policy_dict
    from sim_render import PlacementSampler
    from sim_render.episodes import EpisodeSpec, run_episodes

    cfg = _scene(scale)
    sets = {
        "visible": PlacementSampler(cfg, "visible").sample(scale.episodes, seed=HELD_OUT_SEED),
        "anywhere": PlacementSampler(cfg, "anywhere").sample(
            scale.episodes_anywhere, seed=HELD_OUT_SEED
        ),
    }
    places = sets["visible"] + sets["anywhere"]
    spec = EpisodeSpec(cfg, load_policy_dict(policy_path))
    t0 = time.perf_counter()
    res = run_episodes(
        spec,
        places,
        seed=HELD_OUT_SEED,
        workers=scale.workers,
        progress=lambda d, t: say(f"    {d}/{t} episodes"),
    )
    detail = res["episodes_detail"]
    out: dict[str, Any] = {"wall_seconds": time.perf_counter() - t0}
    lo = 0
    for kind, ps in sets.items():
        part = detail[lo : lo + len(ps)]
        lo += len(ps)
        summary = summarize_episodes([d["outcome"] for d in part], [d["steps"] for d in part])
        summary["mean_unknown_share"] = (
            float(np.mean([d["unknown_share"] for d in part])) if part else float("nan")
        )
        summary["placements"] = kind
        out[kind] = summary
    out["episodes_detail"] = detail
    return out


def vector_policy(d: dict) -> Any:
    """The vectorised decision rule (``reset(n)``, ``act(vectors, sides)``) of a saved policy."""
    from lfe_vision.errors import StateMapError

    fmt = d.get("format")
    if fmt == "lfe-state-map":
        from lfe_vision.control import MapPolicy
        from lfe_vision.states.statemap import StateMap

        return MapPolicy(StateMap.from_dict(d))
    if fmt == "lfe-kd-states":
        from lfe_vision.baselines.kdtree import KdPolicy, KdStates

        return KdPolicy(KdStates.from_dict(d))
    if fmt == "lfe-q-table":
        from lfe_vision.baselines.qpolicy import QPolicy, QTablePolicy

        return QPolicy(QTablePolicy.from_dict(d))
    raise StateMapError(f"no vectorised rule for policy format {fmt!r}")


def _evaluate_fast(policy_path: str, n: int, scale: Scale) -> dict:
    from lfe_vision.policies import load_policy_dict
    from sim_render import PlacementSampler
    from sim_render.policy_eval import run_policy_fast

    cfg = _scene(scale)
    places = PlacementSampler(cfg, "visible").sample(n, seed=HELD_OUT_SEED)
    t0 = time.perf_counter()
    res = run_policy_fast(
        vector_policy(load_policy_dict(policy_path)), places, config=cfg, seed=HELD_OUT_SEED
    )
    res["wall_seconds"] = time.perf_counter() - t0
    return res


# -- the run -------------------------------------------------------------------------------------
def reproduce(
    out: Path,
    *,
    scale: str | Scale = "small",
    q_table: Path | None = None,
    workers: int | None = None,
    restart: bool = False,
    say: Callable[[str], None] = print,
) -> dict:
    """Run every method into ``out`` (resumable); write and return Table 1 and Figure 5.

    Finished steps cached in ``out`` are reused when ``out`` holds a run of the same scale;
    a run of other settings there raises ConfigError, or with ``restart`` is discarded.
    """
    from lfe_vision.errors import ConfigError
    from lfe_vision.figures import SliceGrid, log_figure5, write_figure5
    from lfe_vision.states.statemap import StateMap

    if isinstance(scale, str):
        if scale not in SCALES:
            raise ConfigError(f"scale must be one of {tuple(SCALES)}, got {scale!r}")
        scale = SCALES[scale]
    if workers is not None:
        scale = replace(scale, workers=workers)
    out = Path(out)
    t_run = time.perf_counter()
    cache = _Cache(out, replace(scale, workers=None), say, restart)
    built: dict[str, dict] = {}

    runners: list[Any] = []  # one trial runner for every build, made when first needed

    def runner() -> Any:
        if not runners:
            from sim_render.runners import FastTrialRunner

            runners.append(FastTrialRunner())
        return runners[0]

    def make(key: str) -> dict:
        if key == "previous":
            return train_previous_work(scale, out, say, q_table)
        if key == "paper":
            return _build_paper(runner(), scale, out, say)
        if key == "kd":
            return _build_kd(scale, out, built["paper"], say)
        if key == "fallback":
            return _empty_map(out)
        if key in ("default", "lean"):
            sc = replace(scale, starts=scale.lean_starts) if key == "lean" else scale
            path = out / "policies" / f"{key}.json"
            return _build(runner(), sc, "paper", "concentration", path, say, "closed_loop")[0]
        mode, boundary = ("split", "concentration") if key == "split" else ("paper", "gaussian")
        return _build(runner(), scale, mode, boundary, out / "policies" / f"{key}.json", say)[0]

    # The paper-mode build comes before kd, which partitions its trials.
    try:
        for i, key in enumerate(METHODS, 1):
            say(f"[{i}/{len(METHODS)}] {LABELS[key]}: building")
            built[key] = cache.get(f"{key}.build", lambda key=key: make(key))
            b = built[key]
            say(
                f"  {key}: {b['n_states']} states, {b['search_steps']:,} search steps, "
                f"{b['wall_seconds']:.0f} s"
            )
    finally:
        for r in runners:
            r.close()
    rows = []
    for i, key in enumerate(METHODS, 1):
        b = built[key]
        say(f"[{i}/{len(METHODS)}] {LABELS[key]}: evaluating")
        seen = cache.get(f"{key}.vision", lambda b=b: _evaluate_rendered(b["policy"], scale, say))
        vis, anyw = seen["visible"], seen["anywhere"]
        fast = None
        if scale.fast_episodes:
            fast = cache.get(
                f"{key}.fast", lambda b=b: _evaluate_fast(b["policy"], scale.fast_episodes, scale)
            )
        say(
            f"  {key}: vision, visible {vis['successes']}/{vis['episodes']}, anywhere "
            f"{anyw['successes']}/{anyw['episodes']}"
            + (f"; exact features {fast['successes']}/{fast['episodes']}" if fast else "")
        )
        rows.append(_row(key, b, vis, anyw, fast))
    say("Figure 5 (paper-mode map, levels 1 and 2)")
    smap = StateMap.load(built["paper"]["policy"])
    fig = write_figure5(smap, out, grid=SliceGrid(n=scale.figure_grid))
    fig["rrd"] = str(log_figure5(smap, out / "figure5.rrd"))
    table = {
        "format": "lfe-table1",
        "version": 1,
        "scale": asdict(scale),
        "held_out_seed": HELD_OUT_SEED,
        "episode_limit": _scene(scale).max_steps,
        "rows": rows,
        "paper": [
            {"method": k, "n_states": s, "search_steps": st, "success_rate": r / 100}
            for k, (s, st, r) in PAPER.items()
        ],
        "figure5": fig,
        "wall_seconds": time.perf_counter() - t_run,
    }
    (out / "table1.json").write_text(json.dumps(table, indent=1, default=_json_default))
    md = table_markdown(table)
    (out / "table1.md").write_text(md)
    table["markdown"] = md
    return table


def _row(key: str, b: dict, vis: dict, anyw: dict, fast: dict | None) -> dict:
    def rate(r: dict | None) -> dict | None:
        if r is None:
            return None
        return {k: r[k] for k in ("episodes", "successes", "success_rate", "ci95")} | {
            "failure_causes": r["failure_causes"]
        }

    return {
        "method": key,
        "label": LABELS[key],
        "n_states": int(b["n_states"]),
        "search_steps": int(b["search_steps"]),
        "wall_seconds": float(b["wall_seconds"]),
        "stop": _stop(b),
        "vision_visible": rate(vis),
        "vision_anywhere": rate(anyw),
        "exact_visible": rate(fast),
        "policy": b["policy"],
    }


def _stop(b: dict) -> dict | None:
    """How a builder row's build ended (levels, reason, both coverages); None for the others."""
    if "stopped_because" not in b:
        return None
    return {
        k: b[k]
        for k in (
            "levels",
            "stopped_because",
            "coverage_measure",
            "coverage",
            "state_coverage",
            "coverage_steps",
        )
    }


def _stop_text(stop: dict | None) -> str:
    if stop is None:
        return "-"
    text = f"S{stop['levels']}, {stop['stopped_because']}; "
    if stop["coverage_measure"] == "states":
        return text + f"states {stop['state_coverage']:.0%}"
    return text + f"closed loop {stop['coverage']:.0%}, states {stop['state_coverage']:.0%}"


def _pct(r: dict | None) -> str:
    if r is None or not r["episodes"]:
        return "-"
    lo, hi = r["ci95"]
    return f"{r['success_rate']:.1%} ({lo:.1%}-{hi:.1%}, n={r['episodes']})"


def _steps(n: float) -> str:
    return f"{n / 1e6:.2f} M" if n >= 1e5 else f"{int(n):,}"


def table_markdown(table: dict) -> str:
    """Table 1 as a markdown table with the paper's numbers beside it."""
    lines = [
        "| method | states | search steps | success, vision, visible (95 % CI) | "
        "success, vision, anywhere (95 % CI) | exact features, visible | wall time | "
        "build stopped (coverage) | paper: states / search / success |",
        "|---|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    for r in table["rows"]:
        paper = PAPER.get(r["method"])
        ref = f"{paper[0]} / {paper[1] / 1e6:.0f} M / {paper[2]:.1f} %" if paper else "-"
        lines.append(
            f"| {r['label']} | {r['n_states']} | {_steps(r['search_steps'])} | "
            f"{_pct(r['vision_visible'])} | {_pct(r['vision_anywhere'])} | "
            f"{_pct(r['exact_visible'])} | {r['wall_seconds']:.0f} s | "
            f"{_stop_text(r.get('stop'))} | {ref} |"
        )
    s = table["scale"]
    lines += [
        "",
        f"Scale `{s['name']}`: held-out placements seed {table['held_out_seed']}, "
        f"episode limit {table['episode_limit']} periods; search steps in control periods "
        "(33 ms), the builder's verification included, Q-learning's to its plateau; the kd "
        "variant partitions the paper-mode build's trials (same search steps, wall time "
        "includes that build).",
    ]
    return "\n".join(lines) + "\n"


def main(args: argparse.Namespace) -> int:
    """Run and print the table."""
    table = reproduce(
        args.out,
        scale="full" if args.full else args.scale,
        q_table=args.q_table,
        workers=args.workers,
        restart=args.restart,
        say=lambda s: print(s, file=sys.stderr, flush=True),
    )
    print(table["markdown"])
    print(f"wrote {args.out / 'table1.md'}, {args.out / 'table1.json'}, Figure 5 in {args.out}")
    if args.json:
        table.pop("markdown")
        print(json.dumps(table, indent=1, default=_json_default))
    return 0
