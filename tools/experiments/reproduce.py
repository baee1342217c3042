"""Table 1 of the paper (and our variants) and Figure 5: the run behind ``lfe reproduce``.

Every method of ``METHODS`` builds or learns its policy, then runs with vision in the loop
(rendered frames -> perception -> controller, ``lfe_tools.rollouts.episodes.run_episodes``) and
on exact features, from the same seeded held-out placements
(``lfe_tools.rollouts.protocol.HELD_OUT_SEED``): ``visible`` ones and ``anywhere`` ones. The
rows, scales and output files are described in ``lfe reproduce --help`` and docs/results.md.

``reproduce(out, scale=...)`` runs every step into ``out`` through the project's one
cache/resume mechanism (``lfe_vision.checkpoint.RunCache``): one file per finished build and
evaluation under ``out/rows/``, the policies under ``out/policies/``; an interrupted run
continues where it stopped, inside a build or a training too (their checkpoints). The scales
are ``lfe_tools.experiments.table1_scales``, the steps that make each row's policy
``lfe_tools.experiments.table1_policies``, the Markdown rendering ``lfe_tools.experiments.table1``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from lfe_tools.experiments.table1 import (
    PAPER,
    failures_markdown,
    markdown_from_json,
    table_markdown,
)
from lfe_tools.experiments.table1_freshness import drop_stale_rows, records_policy_digest
from lfe_tools.experiments.table1_jobs import DERIVED
from lfe_tools.experiments.table1_policies import (
    PEER_ROWS,
    build_kd,
    build_map,
    build_paper,
    peers_available,
    peers_in,
    rule_alone,
    train_peer_row,
    train_previous_work,
)
from lfe_tools.experiments.table1_scales import SCALES, Scale, scale_scene
from lfe_tools.experiments.table1_seeds import (
    SEEDS,
    seed_entry,
    seed_name,
    seed_spread,
    seeded_methods,
)
from lfe_tools.rollouts.protocol import HELD_OUT_SEED
from lfe_tools.running.provenance import provenance
from lfe_vision.checkpoint import RunCache
from lfe_vision.curves import builder_curve
from lfe_vision.jsonfile import json_default, write_json, write_text_atomic
from lfe_vision.outputs import locks_outputs
from lfe_vision.policies import load_policy_dict, rule_from_dict
from lfe_vision.progress import Progress

__all__ = [
    "LABELS",
    "METHODS",
    "PAPER",
    "PEER_METHODS",
    "RULE_ROWS",
    "SCALES",
    "Scale",
    "failures_markdown",
    "markdown_from_json",
    "peers_available",
    "reproduce",
    "table_markdown",
    "train_peer_row",
    "train_previous_work",
]

#: Method keys in table order, and their row labels.
METHODS = (
    "default",
    "previous",
    "paper",
    "split",
    "gaussian",
    "kd",
    "lean",
    "rule",
    "default_rule",
    "ppo",
    "dqn",
    "ppo_memory",
    "dqn_memory",
    "ppo_stack",
    "recurrent_ppo",
)
#: The rows that need the ``[peers]`` extra (Stable-Baselines3, sb3-contrib and torch).
PEER_METHODS = tuple(PEER_ROWS)
LABELS = {
    "default": "Proposed: the builder's defaults, no rule (headline)",
    "previous": "Previous work: Q-learning, 319 hand-made states",
    "paper": "Proposed, paper mode, the paper's stop",
    "split": "Proposed, split mode, the paper's stop",
    "gaussian": "Variant: Gaussian boundary (chi2 0.9 quantile), the paper's stop",
    "kd": "Variant: kd-tree leaves (same trials as paper mode)",
    "lean": "Proposed, the default with fewer starts per level (lean)",
    "rule": "Ablation: the line_up rule alone (empty map, no search)",
    "default_rule": "Ablation: default map + line_up rule",
    "ppo": "PPO (Stable-Baselines3), features",
    "dqn": "DQN (Stable-Baselines3), features",
    "ppo_memory": "PPO, features + memory",
    "dqn_memory": "DQN, features + memory",
    "ppo_stack": "PPO, 4 stacked frames",
    "recurrent_ppo": "RecurrentPPO (LSTM)",
}
#: The look of Table 1's appearance column (the headline map and the peers, ``visible``).
RANDOMIZED = "randomized"
#: Rows whose controller a hand-written rule helps (PolicyConfig fields they run with).
RULE_ROWS = {"rule": {"fallback": "line_up"}, "default_rule": {"fallback": "line_up"}}


# -- evaluation ----------------------------------------------------------------------------------
def _evaluate_rendered(
    policy_path: str,
    scale: Scale,
    say,
    policy: dict | None = None,
    backend: Any = None,
    appearance: str = "studio",
    kinds: tuple[str, ...] = ("visible", "anywhere"),
) -> dict:
    """Rendered episodes from the held-out visible and anywhere placements (one worker pool).

    Returns ``{"visible": summary, "anywhere": summary, "wall_seconds": ...}``; the episodes
    are seeded by their index in the joined list (visible first), as ``run_episodes`` does.
    ``policy``: PolicyConfig fields overriding the map's own (the rule ablations).
    ``backend``: where the episodes run (``execution.Backend``; None: local processes); the
    results do not depend on it. ``appearance``: the scene's look (``sim_render.presets``);
    ``kinds``: which of the two placement sets run.
    """
    from lfe_tools.rollouts.episodes import run_episodes

    spec, sets = rendered_plan(load_policy_dict(policy_path), scale, policy, appearance, kinds)
    t0 = time.perf_counter()
    res = run_episodes(
        spec,
        [p for ps in sets.values() for p in ps],
        seed=HELD_OUT_SEED,
        workers=scale.workers,
        progress=lambda line: say("    " + line),
        backend=backend,
    )
    return rendered_summary(sets, res["episodes_detail"], time.perf_counter() - t0)


def rendered_plan(
    policy_dict: dict,
    scale: Scale,
    policy: dict | None = None,
    appearance: str = "studio",
    kinds: tuple[str, ...] = ("visible", "anywhere"),
) -> tuple[Any, dict]:
    """A row's rendered evaluation: its ``EpisodeSpec`` and held-out placements by kind.

    The episodes are the visible placements then the anywhere ones, seeded by ``HELD_OUT_SEED``
    and their index in that list (``episodes.episode_chunks``).
    """
    from lfe_tools.rollouts.episodes import EpisodeSpec
    from sim_render import PlacementSampler

    cfg = scale_scene(scale)
    count = {"visible": scale.episodes, "anywhere": scale.episodes_anywhere}
    sets = {
        kind: PlacementSampler(cfg, kind).sample(count[kind], seed=HELD_OUT_SEED) for kind in kinds
    }
    return EpisodeSpec(cfg, policy_dict, policy=policy, appearance=appearance), sets


def rendered_summary(sets: dict, detail: list[dict], wall_seconds: float) -> dict:
    """The cached ``KEY.vision`` step from the episodes' records (in index order)."""
    import numpy as np

    from lfe_vision.evaluation import reason_shares, summarize_episodes

    out: dict[str, Any] = {"wall_seconds": wall_seconds}
    lo = 0
    for kind, ps in sets.items():
        part = detail[lo : lo + len(ps)]
        lo += len(ps)
        summary = summarize_episodes([d["outcome"] for d in part], [d["steps"] for d in part])
        summary["mean_unknown_share"] = (
            float(np.mean([d["unknown_share"] for d in part])) if part else float("nan")
        )
        summary.update(reason_shares(np.sum([d["reasons"] for d in part], axis=0)))
        summary["placements"] = kind
        out[kind] = summary
    out["episodes_detail"] = detail
    return out


def _evaluate_fast(
    policy_path: str | dict, n: int, scale: Scale, policy: dict | None = None
) -> dict:
    """Exact-feature episodes from ``n`` held-out visible and ``n`` anywhere placements.

    ``policy_path``: the saved policy's path, or its content (a job that runs elsewhere).
    """
    from lfe_tools.rollouts.policy_eval import run_policy_fast
    from sim_render import PlacementSampler

    cfg = scale_scene(scale)
    out: dict[str, Any] = {}
    source = policy_path if isinstance(policy_path, dict) else load_policy_dict(policy_path)
    t0 = time.perf_counter()
    for kind in ("visible", "anywhere"):
        places = PlacementSampler(cfg, kind).sample(n, seed=HELD_OUT_SEED)
        res = run_policy_fast(
            rule_from_dict(source, policy),
            places,
            config=cfg,
            seed=HELD_OUT_SEED,
        )
        out[kind] = {k: v for k, v in res.items() if k not in ("outcome", "steps")}
    out["wall_seconds"] = time.perf_counter() - t0
    return out


# -- the run -------------------------------------------------------------------------------------
@locks_outputs(out="dir")
def reproduce(
    out: Path,
    *,
    scale: str | Scale = "small",
    q_table: Path | None = None,
    workers: int | None = None,
    restart: bool = False,
    peers: bool | None = None,
    peers_from: Path | None = None,
    say: Progress = print,
    backend: Any = None,
) -> dict:
    """Run every method into ``out`` (resumable); write and return Table 1 and Figure 5.

    Finished steps cached in ``out`` are reused when ``out`` holds a run of the same scale;
    a run of other settings there raises ConfigError, or with ``restart`` is discarded.
    ``peers``: run the PPO and DQN rows (None: when the ``[peers]`` extra is installed;
    without it one line says how to add them); ``peers_from``: reuse trained ones.
    ``backend``: an ``execution.Backend`` (None: local processes); like ``workers`` it is not
    part of the cached settings (the results do not depend on it). Locally the builds, the
    Q-learning and the peers' training run in this process and the rendered episodes on local
    workers; on ``ray`` every learning step and evaluation is a Ray task
    (``lfe_tools.experiments.table1_jobs``), whose results this process writes into the cache.
    """
    from lfe_vision.curves import plot_learning_curves, steps_to_reach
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
    settings = {"scale": asdict(replace(scale, workers=None)), "held_out_seed": HELD_OUT_SEED}
    cache = RunCache(out, settings, say, restart, owned=("policies",))
    drop_stale_rows(cache, DERIVED, say)
    built: dict[str, dict] = {}
    peers_note = None
    if peers is None or peers:
        peers_note = peers_available()
        if peers_note and peers:
            raise ConfigError(peers_note.replace("left out", "asked for"))
        if peers_note:
            say(peers_note)
    methods = tuple(
        k for k in METHODS if k not in PEER_METHODS or (peers is not False and not peers_note)
    )
    if peers_from is not None and peers is not False and not peers_note:
        held = peers_in(peers_from, tuple(k for k in PEER_METHODS if k in methods))
        absent = [k for k in PEER_METHODS if k in methods and k not in held]
        if absent:
            peers_note = f"included; left out (no KEY/policy.json in {peers_from}): " + ", ".join(
                absent
            )
            say(f"peer rows {peers_note}")
            methods = tuple(k for k in methods if k not in absent)

    runners: list[Any] = []  # one trial runner for every build, made when first needed

    def runner() -> Any:
        if not runners:
            from lfe_tools.rollouts.runners import FastTrialRunner

            runners.append(FastTrialRunner())
        return runners[0]

    def make(key: str) -> dict:
        return make_row(key, scale, out, say, built, runner, q_table, peers_from)

    if backend is not None and backend.name == "ray":
        # Every learning step and evaluation as a job on the backend, side by side; the
        # results land in the cache, which the steps below then read (table1_jobs).
        from lfe_tools.experiments.table1_jobs import RowSteps, run_steps

        steps = RowSteps(
            make_row, _evaluate_fast, rendered_plan, rendered_summary, RULE_ROWS, PEER_METHODS
        )
        run_steps(
            cache, methods, scale, out, say, backend, steps, q_table=q_table, peers_from=peers_from
        )

    # The paper-mode build comes before kd, which partitions its trials.
    try:
        for i, key in enumerate(methods, 1):
            say(f"[{i}/{len(methods)}] {LABELS[key]}: building")
            built[key] = cache.get(f"{key}.build", lambda key=key: make(key))
            b = built[key]
            say(
                f"  {key}: {b['n_states']} states, {b['search_steps']:,} search steps, "
                f"{b['wall_seconds']:.0f} s"
            )
    finally:
        for r in runners:
            r.close()
        runners.clear()
    rows = []
    for i, key in enumerate(methods, 1):
        say(f"[{i}/{len(methods)}] {LABELS[key]}: evaluating")
        rows.append(evaluate_row(cache, key, built[key], scale, say, backend))
    by_key = {r["method"]: r for r in rows}
    # Seeds: the headline, Q-learning and the strongest peer, each with every seed of SEEDS.
    seeded = seeded_methods(rows, PEER_METHODS)
    seeds_note = None
    try:
        for key in seeded:
            entries = [seed_entry(0, by_key[key])]
            for seed in SEEDS[1:]:
                name = seed_name(key, seed)
                if key in PEER_METHODS and peers_from is not None and not (
                    Path(peers_from) / name / "policy.json"
                ).is_file():
                    # --peers-from reuses trained peers and trains none, as for the rows.
                    seeds_note = (seeds_note or f"the strongest peer ({key}): ") + (
                        f"seed {seed} left out (no {name}/policy.json in {peers_from}); "
                    )
                    say(f"{LABELS[key]}, seed {seed}: left out (no {name}/policy.json)")
                    continue
                say(f"{LABELS[key]}, seed {seed}: building")
                b = cache.get(
                    f"{name}.build",
                    lambda key=key, seed=seed: make_row(
                        key, scale, out, say, built, runner, q_table, peers_from, seed=seed
                    ),
                )
                entries.append(seed_entry(seed, evaluate_row(cache, key, b, scale, say, backend,
                                                             name=name)))  # fmt: skip
            if len(entries) > 1:
                by_key[key]["seeds"] = entries
                by_key[key]["seed_spread"] = seed_spread(entries)
    finally:
        for r in runners:
            r.close()
        runners.clear()
    # The headline map and the peers with vision on the randomized look (visible placements).
    for key in ("default", *PEER_METHODS):
        if key in by_key:
            say(f"{LABELS[key]}: vision on `{RANDOMIZED}`")
            seen = cache.get(
                f"{key}.{RANDOMIZED}",
                lambda key=key: _evaluate_rendered(
                    built[key]["policy"], scale, say, None, backend, RANDOMIZED, ("visible",)
                ),
            )
            by_key[key][f"vision_{RANDOMIZED}"] = _rate(seen["visible"])
    failures = cache.get("failures", lambda: _failures(built, scale))
    say("Figure 5 (paper-mode map, levels 1 and 2)")
    smap = StateMap.load(built["paper"]["policy"])
    fig = write_figure5(smap, out, grid=SliceGrid(n=scale.figure_grid))
    fig["rrd"] = str(log_figure5(smap, out / "figure5.rrd"))
    fig["level2_trials"] = _level2_trials(built["paper"])
    table = {
        "format": "lfe-table1",
        "version": 1,
        "scale": asdict(scale),
        "held_out_seed": HELD_OUT_SEED,
        "episode_limit": scale_scene(scale).max_steps,
        "rows": rows,
        "paper": [
            {"method": k, "n_states": s, "search_steps": st, "success_rate": r / 100}
            for k, (s, st, r) in PAPER.items()
        ],
        "figure5": fig,
        "failures": failures,
        "peers": peers_note or ("left out (--no-peers)" if peers is False else "included"),
        "seeds_note": seeds_note.rstrip("; ") if seeds_note else None,
        "wall_seconds": time.perf_counter() - t_run,
        "provenance": provenance(),
    }
    write_json(out / "table1.json", table, indent=1, default=json_default)
    table["reach"] = steps_to_reach(table)
    plot_learning_curves(table, out / "learning_curves.png")
    md = table_markdown(table)
    write_text_atomic(out / "table1.md", md)
    write_text_atomic(out / "failures.md", failures_markdown(failures))
    table["markdown"] = md
    return table


@records_policy_digest
def make_row(
    key: str,
    scale: Scale,
    out: Path,
    say: Progress,
    built: dict[str, dict],
    runner: Callable[[], Any],
    q_table: Path | None = None,
    peers_from: Path | None = None,
    seed: int = 0,
) -> dict:
    """Row ``key``'s learning step (its build or training) into ``out/policies``; its info.

    ``seed``: the builder's or learner's seed (rows of ``table1_seeds.SEEDS``).

    ``built``: the rows made so far (kd needs paper's, default_rule default's); ``runner()``:
    the trial runner of the builds. Module level, so that a job on another node can run it
    (``lfe_tools.experiments.table1_jobs``). The row records its policy file's SHA-256
    (``table1_freshness``), so a later run notices a policy replaced since.
    """
    if key == "previous":
        return train_previous_work(scale, out, say, q_table, seed)
    if key == "paper":
        return build_paper(runner(), scale, out, say)
    if key == "kd":
        return build_kd(scale, out, built["paper"], say)
    if key == "rule":
        return rule_alone(out)
    if key == "default_rule":
        return {**built["default"], "wall_seconds": built["default"]["wall_seconds"]}
    if key in PEER_METHODS:
        return train_peer_row(key, scale, out, say, peers_from, seed)
    if key in ("default", "lean"):
        sc = replace(scale, starts=scale.lean_starts) if key == "lean" else scale
        path = out / "policies" / f"{seed_name(key, seed)}.json"
        return build_map(
            runner(), sc, "paper", "concentration", path, say, "closed_loop", seed=seed
        )[0]
    mode, boundary = ("split", "concentration") if key == "split" else ("paper", "gaussian")
    return build_map(runner(), scale, mode, boundary, out / "policies" / f"{key}.json", say)[0]


def _failures(built: dict, scale: Scale) -> dict:
    """Where the headline map, the committed memory map and the rule alone fail.

    Exact features, held-out placements; the memory map is ``datasets/maps/memory.json``
    (``lfe build-states --memory``, ``lfe_tools.experiments.demo.COMMITTED``).
    """
    from lfe_tools.experiments.demo import COMMITTED
    from lfe_tools.rollouts.failures import failure_breakdown
    from sim_render import PlacementSampler

    cfg = scale_scene(scale)
    n = max(scale.fast_episodes, 1)
    sources = {
        "default": built["default"]["policy"],
        "memory map": str(COMMITTED["memory"]),
        "rule": built["rule"]["policy"],
    }
    out: dict[str, Any] = {}
    for key, path in sources.items():
        d = load_policy_dict(path)
        out[key] = {
            kind: failure_breakdown(
                rule_from_dict(d, RULE_ROWS.get(key)),
                PlacementSampler(cfg, kind).sample(n, seed=HELD_OUT_SEED),
                config=cfg,
                seed=HELD_OUT_SEED,
            )
            for kind in ("visible", "anywhere")
        }
    return out


def _level2_trials(paper: dict) -> dict | None:
    """What level 2 of the paper-mode build did per action (why Figure 5(b) looks as it does).

    Trials per action from level 2's starts, how many reached level 1's states and scored from
    there, and which actions became states.
    """
    reps = paper.get("level_reports") or []
    if len(reps) < 2:
        return None
    rep = reps[1]
    return {
        "trials": rep["trials_by_action"],
        "successes": rep["successes_by_action"],
        "states": [s["action"] for s in rep["states"]],
        "rejected": {r["action"]: r["why"] for r in rep["rejected"] if r["key"] == "both"},
    }


def evaluate_row(
    cache: RunCache,
    key: str,
    b: dict,
    scale: Scale,
    say: Progress,
    backend: Any = None,
    name: str | None = None,
) -> dict:
    """Row ``key`` of build ``b``: vision, exact features and the report set (each cached).

    ``name``: the cache name (a seed's ``KEY_seedS``; default ``key``).
    """
    from lfe_tools.experiments.report_set import report_curve

    name = name or key
    pol = RULE_ROWS.get(key)
    seen = cache.get(
        f"{name}.vision",
        lambda: _evaluate_rendered(b["policy"], scale, say, pol, backend),
    )
    vis, anyw = seen["visible"], seen["anywhere"]
    fast = None
    if scale.fast_episodes:
        fast = cache.get(
            f"{name}.fast",
            lambda: _evaluate_fast(b["policy"], scale.fast_episodes, scale, pol),
        )
    report = None
    if key not in RULE_ROWS:
        report = cache.get(
            f"{name}.report", lambda: report_curve(b, scale_scene(scale), say)
        ) or None
    say(
        f"  {name}: vision, visible {vis['successes']}/{vis['episodes']}, anywhere "
        f"{anyw['successes']}/{anyw['episodes']}"
        + (
            f"; exact features {fast['visible']['successes']}/{fast['visible']['episodes']}"
            if fast
            else ""
        )
    )
    row = _row(key, b, vis, anyw, fast)
    row["report_curve"] = report
    return row


def _rate(r: dict | None) -> dict | None:
    """The figures Table 1 keeps of an evaluation summary."""
    if r is None:
        return None
    keys = ("episodes", "successes", "success_rate", "ci95", "failure_causes")
    shares = ("state_share", "hold_share", "fallback_share")
    return {k: r[k] for k in keys} | {k: r.get(k) for k in shares}


def _row(key: str, b: dict, vis: dict, anyw: dict, fast: dict | None) -> dict:
    return {
        "method": key,
        "label": LABELS[key],
        "uses_rule": key in RULE_ROWS,
        "policy_config": RULE_ROWS.get(key),
        "n_states": int(b["n_states"]),
        "views": b.get("views"),
        "search_steps": int(b["search_steps"]),
        "wall_seconds": float(b["wall_seconds"]),
        "stop": _stop(b),
        "states": b.get("states"),
        "states_note": b.get("states_note"),
        "curve": _curve(key, b, fast),
        "ledger": _ledger(b),
        "vision_visible": _rate(vis),
        "vision_anywhere": _rate(anyw),
        "exact_visible": _rate(fast["visible"]) if fast else None,
        "exact_anywhere": _rate(fast["anywhere"]) if fast else None,
        "policy": b["policy"],
        "seed": b.get("seed", 0),
        "settings": b.get("settings"),  # a peer's named network settings
        "tuning": b.get("tuning"),  # how they were chosen (lfe tune-peers), if they were
    }


def _curve(key: str, b: dict, fast: dict | None = None) -> list[dict] | None:
    """A row's learning curve: builder levels, or the learner's validation points.

    Builds with the closed-loop stop measured their success after every level: one point per
    level. Builds with the paper's geometric stop did not (their level coverage is geometric):
    one point, their final held-out success on exact features (``final``). None for rows that
    learn nothing of their own (the rule ablations, the kd re-partition).
    """
    if key in RULE_ROWS:
        return None
    if b.get("level_reports") and b.get("coverage_measure") == "closed_loop":
        return builder_curve(b["level_reports"])
    if b.get("level_reports"):
        if not fast:
            return None
        return [
            {
                "search_steps": int(b["search_steps"]),
                "success": float(fast["visible"]["success_rate"]),
                "level": len(b["level_reports"]),
                "kept": True,
                "final": True,
            }
        ]
    return b.get("curve")


def _ledger(b: dict) -> list[dict] | None:
    """A builder row's per-level ledger (``LevelReport.ledger``); None for the other rows."""
    from lfe_vision.states.levels import LevelReport

    if not b.get("level_reports"):
        return None
    return [LevelReport(**rep).ledger() for rep in b["level_reports"]]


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
            "view_coverage",
            "coverage_steps",
        )
    }
