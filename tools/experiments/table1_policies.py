"""How each row of Table 1 gets its policy: builds, the kd variant, the rule alone, trainings.

The steps ``lfe_tools.experiments.reproduce`` caches one by one. Each trains or builds through the
project's one resume mechanism (``lfe_vision.checkpoint``): the builder checkpoints after every
level (``POLICY.partial.json``), Q-learning (``POLICY.ckpt.npz``) and the peers
(``LEARNER/checkpoint/``) after every learning-curve point, so an interrupted run resumes inside
the step it was in.
"""

from __future__ import annotations

import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from lfe_tools.experiments.table1_scales import Scale
from lfe_vision.curves import learner_curve
from lfe_vision.errors import ConfigError
from lfe_vision.jsonfile import atomic_path


def build_map(
    runner: Any,
    scale: Scale,
    mode: str,
    boundary: str,
    policy_path: Path,
    say,
    coverage: str = "states",
    seed: int = 0,
) -> tuple[dict, Any]:
    """Run the ellipsoid builder on ``runner``, save its map; return (row info, builder).

    ``seed``: the builder's seed (its starts, trials and coverage starts).

    The build checkpoints after every level (``POLICY.partial.json``), so an interrupted
    ``lfe reproduce`` resumes inside the build as well as between steps.
    """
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
        seed=seed,
        progress=lambda s: say("    " + s),
    ).fit(runner, checkpoint=policy_path.with_suffix(".partial.json"))
    # A build resumed from its checkpoint ran its first levels in an earlier process: its wall
    # time is the levels' own (each report's seconds) plus this process's set-up.
    wall = max(time.perf_counter() - t0, sum(r.seconds for r in builder.report_))
    builder.state_map_.save(policy_path)
    smap = builder.state_map_
    info = {
        "policy": str(policy_path),
        "n_states": len(smap),
        "views": smap.view_counts(),
        "search_steps": builder.search_steps_,
        "coverage": builder.coverage_,
        "coverage_measure": coverage,
        "state_coverage": builder.state_coverage_,
        "view_coverage": builder.view_coverage_,
        "coverage_steps": builder.coverage_steps_,
        "stopped_because": builder.stopped_because_,
        "levels": len(builder.report_),
        "level_reports": [asdict(r) for r in builder.report_],
        "states": [
            {"key": k, "action": st["action"], "level": st["level"], **st["stats"]}
            for k, st in zip(_key_names(smap), smap.to_dict()["states"], strict=True)
        ],
        "wall_seconds": wall,
        "seed": seed,
    }
    return info, builder


def _key_names(smap: Any) -> list[str]:
    from lfe_vision.states.views import KEY_NAMES

    return [KEY_NAMES[s.key] for s in smap.states]


def build_paper(runner: Any, scale: Scale, out: Path, say) -> dict:
    """Paper mode with the paper's stop; keeps its positives for the kd variant."""
    import numpy as np

    path = out / "policies" / "paper.json"
    info, builder = build_map(runner, scale, "paper", "concentration", path, say)
    pos = builder.positives_
    with atomic_path(out / "policies" / "paper.positives.npz") as tmp, tmp.open("wb") as f:
        np.savez(f, **asdict(pos))
    info["positives"] = int(len(pos.actions))
    return info


def build_kd(scale: Scale, out: Path, paper: dict, say) -> dict:
    """kd-tree leaves over paper mode's kept vectors (the same trials, no search of its own)."""
    import numpy as np

    from lfe_vision.baselines.kdtree import KdConfig, KdLearner

    t0 = time.perf_counter()
    with np.load(out / "policies" / "paper.positives.npz") as pos:
        both = pos["keys"] == 0  # kd leaves partition the both-in-view vectors
        kd = (
            KdLearner(KdConfig(min_leaf=scale.min_points))
            .fit(pos["vectors"][both], pos["actions"][both], pos["levels"][both])
            .states_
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


def rule_alone(out: Path) -> dict:
    """The ``rule`` ablation's policy: a state map with no states, so the rule drives alone."""
    from lfe_vision.states.statemap import StateMap

    path = StateMap([], {"note": "empty map: the line_up rule alone (ablation)"}).save(
        out / "policies" / "rule.json"
    )
    return {"policy": str(path), "n_states": 0, "search_steps": 0, "wall_seconds": 0.0}


def seeded_path(path: Path, seed: int) -> Path:
    """``DIR/NAME_seedS.EXT`` beside ``path`` (seed 0: ``path`` itself)."""
    path = Path(path)
    return path if seed == 0 else path.with_name(f"{path.stem}_seed{seed}{path.suffix}")


def train_previous_work(
    scale: Scale, out: Path, say, q_table: Path | None = None, seed: int = 0
) -> dict:
    """Q-learning on the 319 hand-made states (``lfe qlearn``), or a given trained table.

    ``seed`` > 0 with ``q_table``: the table ``Q_seedS.json`` beside it when there is one, else
    a run of ``q_table``'s own settings with that seed, trained into ``out/policies``.
    """
    from lfe_vision.baselines.qlearning import QLearningConfig
    from lfe_vision.baselines.qpolicy import QTablePolicy

    if q_table is not None and seed:
        if seeded_path(q_table, seed).is_file():
            q_table = seeded_path(q_table, seed)
        else:
            cfg = replace(QLearningConfig.from_dict(QTablePolicy.load(q_table).config), seed=seed)
            return _qlearn_row(cfg, out / "policies" / f"previous_seed{seed}.json", scale, say,
                               grid=False)  # fmt: skip
    if q_table is not None:
        pol = QTablePolicy.load(q_table)
        rep = pol.report
        if "search_steps" not in rep:
            raise ConfigError(f"{q_table} has no training report (search_steps); train it again")
        say(f"    reusing {q_table}: {rep['search_steps']:,} search steps to the plateau")
        return {
            "policy": str(q_table),
            "n_states": int(rep.get("n_states", 319)),
            "search_steps": int(rep["search_steps"]),
            "wall_seconds": float(rep.get("wall_seconds", float("nan"))),
            "reused": True,
            "report": {k: v for k, v in rep.items() if k != "curve"},
            "curve": learner_curve(rep.get("curve") or []),
            "seed": seed,
        }
    cfg = QLearningConfig(
        total_steps=scale.q_steps,
        batch_size=scale.q_batch,
        eval_interval=max(scale.q_batch, scale.q_steps // scale.q_evals),
        seed=seed,
    )
    name = "previous.json" if seed == 0 else f"previous_seed{seed}.json"
    return _qlearn_row(cfg, out / "policies" / name, scale, say, grid=scale.q_grid)


def _qlearn_row(cfg: Any, path: Path, scale: Scale, say, *, grid: bool) -> dict:
    """Train one Q-learning row into ``path`` (resumable); its row info."""
    from lfe_tools.training.qlearn import qlearn

    t0 = time.perf_counter()
    rep = qlearn(
        path,
        cfg,
        grid=grid,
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
        "curve": learner_curve(rep["curve"]),
        "seed": cfg.seed,
    }


#: The peers' rows: key -> what ``lfe peers`` trains for it (``peer_config``'s arguments). The
#: row trains into ``out/policies/KEY/``; ``--peers-from DIR`` reuses ``DIR/KEY/policy.json``.
#: ``anywhere_share``: each peer's share of ``anywhere`` starts, chosen on development
#: placements (docs/peers.md, "The share of anywhere starts"); absent = the protocol's 10 %.
#: ``settings``: the learner's named network settings (``peer_config.SETTINGS``), the ones
#: ``lfe tune-peers`` chose at full scale (docs/peers.md, "Tuning"); absent = ``default``.
PEER_ROWS: dict[str, dict[str, Any]] = {
    "ppo": {"learner": "ppo", "settings": "default"},
    "dqn": {"learner": "dqn", "settings": "default"},
    "ppo_memory": {"learner": "ppo", "observation": "memory"},
    "dqn_memory": {"learner": "dqn", "observation": "memory"},
    "ppo_stack": {"learner": "ppo", "observation": "stack"},
    "recurrent_ppo": {"learner": "recurrent_ppo"},
}


def peers_available() -> str | None:
    """None when the ``[peers]`` extra is installed, else the one line saying how to add it."""
    from lfe_vision.baselines.peers import PeerPolicyError, require_sb3

    try:
        require_sb3()
    except PeerPolicyError:
        from lfe_vision.baselines.peers import INSTALL_HINT

        return f"The peers' rows left out: Stable-Baselines3 is not installed; {INSTALL_HINT}"
    return None


def peers_in(peers_from: Path, keys: tuple[str, ...]) -> tuple[str, ...]:
    """The peer rows of ``keys`` that ``peers_from`` holds (``KEY/policy.json``).

    ConfigError when it holds none of them (a wrong folder, not a partial one).
    """
    from lfe_vision.errors import ConfigError

    found = tuple(k for k in keys if (Path(peers_from) / k / "policy.json").is_file())
    if keys and not found:
        raise ConfigError(
            f"--peers-from {peers_from} holds none of {', '.join(f'{k}/policy.json' for k in keys)}"
        )
    return found


def train_peer_row(
    key: str, scale: Scale, out: Path, say, peers_from: Path | None = None, seed: int = 0
) -> dict:
    """One peer row (``PEER_ROWS``) at the scale's budget, or a trained one (``peers_from``).

    Trains into ``out/policies/KEY/`` (seed S > 0: ``KEY_seedS/``) and resumes from its
    checkpoint after an interrupt. With ``peers_from``, seed S > 0 reuses ``DIR/KEY_seedS/``,
    checked to have the row's settings; a ``tuning.json`` beside it (``lfe tune-peers``) puts
    the tuning's choice and cost into the row.
    """
    from lfe_vision.baselines.peers import PeerPolicy

    name = key if seed == 0 else f"{key}_seed{seed}"
    row = dict(PEER_ROWS[key])
    settings = row.pop("settings", "default")
    tuning = None
    if peers_from is not None:
        path = Path(peers_from) / name / "policy.json"
        policy = PeerPolicy.load(path)
        rep = policy.report
        check_settings(path, policy.config, row["learner"], settings)
        say(f"    reusing {path}: {rep['search_steps']:,} search steps to the plateau")
        reused = True
        if (path.parent / "tuning.json").is_file():
            from lfe_tools.training.peer_tuning import read_tuning

            tuning = read_tuning(path.parent / "tuning.json")
    else:
        from lfe_tools.training.peer_training import train_peer
        from lfe_vision.baselines.peer_config import peer_config

        cfg = peer_config(
            row.pop("learner"),
            **row,
            settings=settings,
            steps=scale.peer_steps,
            eval_episodes=scale.peer_eval_episodes,
            eval_interval=max(1, scale.peer_steps // 12),
            seed=seed,
        )
        folder = out / "policies" / name
        rep = train_peer(
            cfg,
            folder,
            resume=True,  # from its checkpoint when an earlier run was interrupted
            test_episodes=0,  # Table 1 measures every row on the same held-out placements
            progress=lambda line: say("    " + line.strip()),
        )
        path, reused = folder / "policy.json", False
    return {
        "policy": str(path),
        "n_states": 0,
        "states_note": "none (a network)",
        "search_steps": int(rep["search_steps"]),
        "wall_seconds": float(rep["wall_seconds"]),
        "reused": reused,
        "training_steps": int(rep["steps"]),
        "plateau": rep["plateau"],
        "curve": learner_curve(rep["curve"]),
        "seed": seed,
        "settings": settings,
        "tuning": tuning,
    }


def check_settings(path: Path, config: dict, learner: str, name: str) -> None:
    """ConfigError unless the trained ``config`` has the row's named settings ``name``.

    Every field some named settings of ``learner`` set must have this one's value (its own or
    ``PeerConfig``'s default), so a run of other settings is never shown under this name.
    """
    from lfe_vision.baselines.peer_config import SETTINGS, PeerConfig, settings_of

    have = PeerConfig.from_dict(config)
    want = PeerConfig(learner=learner, **settings_of(learner, name))
    touched = sorted({k for named in SETTINGS.get(learner, {}).values() for k in named})
    differ = [k for k in touched if getattr(have, k) != getattr(want, k)]
    if differ:
        raise ConfigError(
            f"{path} was trained with other settings than its row's ({name}: "
            + ", ".join(f"{k} {getattr(have, k)!r}, row {getattr(want, k)!r}" for k in differ)
            + ")"
        )
