"""``lfe tune-peers``: a peer's named settings trained on the protocol, the best one chosen.

Each candidate of ``peer_config.SETTINGS`` (today's ``default`` and rl-baselines3-zoo's
entries) is one full ``lfe peers`` run (``peer_training.train_peer``) at the same budget and
seed into ``OUT/NAME/``, resumable after an interrupt. The choice uses only what every run
measures anyway, its learning curve on the validation placements (``VALIDATION_SEED``, a
development set; Table 1's held-out and report placements are never seen):

- the highest plateau wins; plateaus within the plateau rule's tolerance of the best count as
  equal, and of those the one with the fewest search steps wins (it got there first).

The tuning's own cost is every period a robot acted while tuning: each candidate's training
steps and validation periods, summed (``cost_steps``); Table 1 shows it beside the tuned row.
Writes ``OUT/tuning.json`` (format ``lfe-peer-tuning``) and copies the chosen run's
``policy.json`` and ``report.json`` into ``OUT/``, so that ``OUT`` is a peer folder Table 1's
``--peers-from DIR`` reads as ``DIR/KEY/`` (its row then shows the tuning beside it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lfe_tools.rollouts.protocol import VALIDATION_SEED
from lfe_tools.running.provenance import provenance
from lfe_vision.baselines.peer_config import SETTINGS, PeerConfig, peer_config
from lfe_vision.baselines.peers import PeerPolicy
from lfe_vision.errors import ConfigError
from lfe_vision.fileformat import check_header
from lfe_vision.jsonfile import read_json, write_bytes_atomic, write_json
from lfe_vision.outputs import locks_outputs
from lfe_vision.progress import Progress

TUNING_FORMAT, TUNING_VERSION = "lfe-peer-tuning", 1


def candidates_of(learner: str) -> tuple[str, ...]:
    """The named settings ``lfe tune-peers`` tries for ``learner`` (ConfigError: none)."""
    names = tuple(SETTINGS.get(learner.replace("-", "_"), {}))
    if len(names) < 2:
        raise ConfigError(
            f"no settings to tune for {learner!r}; tunable learners: {', '.join(SETTINGS)}"
        )
    return names


def read_tuning(path: Path) -> dict:
    """The summary Table 1 keeps of a ``tuning.json``: choice, candidates, cost and rule.

    ConfigError naming the file when it is not a readable ``lfe-peer-tuning`` file.
    """
    doc = read_json(path, what="peer tuning", error=ConfigError)
    check_header(doc, TUNING_FORMAT, TUNING_VERSION, what="peer tuning", error=ConfigError,
                 source=path)  # fmt: skip
    try:
        return {
            "best": str(doc["best"]),
            "candidates": list(doc["candidates"]),
            "cost_steps": int(doc["cost_steps"]),
            "rule": str(doc["rule"]),
        }
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"peer tuning {path} is incomplete or damaged ({exc!r})") from None


def choose(results: dict[str, dict], tolerance: float) -> str:
    """The best candidate: highest plateau; within ``tolerance`` of it, fewest search steps."""
    top = max(r["plateau"] for r in results.values())
    near = [n for n, r in results.items() if r["plateau"] >= top - tolerance]
    return min(near, key=lambda n: (results[n]["search_steps"], -results[n]["plateau"]))


def reused_report(path: Path, config: PeerConfig) -> dict:
    """The report of the trained ``path`` (a ``policy.json``), checked to be ``config``'s run."""
    policy = PeerPolicy.load(path)
    theirs = PeerConfig.from_dict(policy.config).to_dict()
    ours = config.to_dict()
    differ = [k for k in ours if ours[k] != theirs.get(k)]
    if differ:
        raise ConfigError(
            f"{path} was trained with other settings than the candidate's "
            f"({', '.join(f'{k}: {theirs.get(k)!r}, candidate {ours[k]!r}' for k in differ)})"
        )
    return policy.report


@locks_outputs(out="dir")
def tune_peer(
    learner: str,
    out: str | Path,
    *,
    steps: int = PeerConfig.total_steps,
    seed: int = PeerConfig.seed,
    eval_interval: int | None = None,
    eval_episodes: int = PeerConfig.eval_episodes,
    candidates: tuple[str, ...] | None = None,
    reuse: dict[str, Path] | None = None,
    threads: int | None = None,
    progress: Progress | None = None,
) -> dict:
    """Train every candidate of ``learner`` into ``out/NAME/``, choose one; the tuning report.

    ``candidates``: the settings tried (default all of ``SETTINGS[learner]``); ``eval_interval``:
    training steps between validations (default ``steps / 12``); ``reuse``: candidate ->
    a finished run's ``policy.json`` with exactly the candidate's config (checked), not trained
    again. Also written to ``out/tuning.json``.
    """
    from lfe_tools.training.peer_training import train_peer

    out = Path(out)
    learner = learner.replace("-", "_")
    known = candidates_of(learner)
    names = tuple(candidates) if candidates else known
    bad = [n for n in names if n not in known]
    if bad:
        raise ConfigError(
            f"unknown settings {', '.join(map(repr, bad))} for {learner}; "
            f"expected some of {', '.join(known)}"
        )
    reuse = dict(reuse or {})
    unknown = sorted(set(reuse) - set(names))
    if unknown:
        raise ConfigError(f"--reuse names no candidate: {', '.join(unknown)}")
    results: dict[str, dict[str, Any]] = {}
    config = None
    for i, name in enumerate(names, 1):
        config = peer_config(
            learner,
            steps=steps,
            seed=seed,
            eval_interval=eval_interval or 0,  # 0: steps / 12
            eval_episodes=eval_episodes,
            settings=name,
        )
        if progress:
            progress(f"[{i}/{len(names)}] {learner}, settings {name}")
        if name in reuse:
            path = Path(reuse[name])
            report = reused_report(path, config)
            if progress:
                progress(f"  reusing {path}")
        else:
            path = out / name / "policy.json"
            report = train_peer(
                config,
                out / name,
                resume=True,  # a tuning run interrupted part-way continues its candidates
                test_episodes=0,  # held-out placements are Table 1's, never the tuning's
                threads=threads,
                progress=progress,
            )
        results[name] = {
            "settings": settings_fields(learner, name),
            "policy": str(path),
            "plateau": float(report["plateau"]),
            "search_steps": int(report["search_steps"]),
            "training_steps": int(report["steps"]),
            "validation_periods": int(report["validation_periods"]),
            "cost_steps": int(report["steps"]) + int(report["validation_periods"]),
            "curve": report["curve"],
            "wall_seconds": float(report["wall_seconds"]),
        }
        if progress:
            r = results[name]
            progress(
                f"  {name}: plateau {r['plateau']:.1%} after {r['search_steps']:,} search steps"
            )
    assert config is not None
    best = choose(results, config.plateau_tolerance)
    tuning = {
        "format": TUNING_FORMAT,
        "version": TUNING_VERSION,
        "learner": learner,
        "observation": config.observation,
        "steps": steps,
        "seed": seed,
        "validation_seed": VALIDATION_SEED,
        "rule": "highest plateau; within the plateau tolerance "
        f"({config.plateau_tolerance}), fewest search steps",
        "candidates": results,
        "best": best,
        "cost_steps": sum(r["cost_steps"] for r in results.values()),
        "provenance": provenance(),
    }
    out.mkdir(parents=True, exist_ok=True)
    # OUT is itself a peer folder holding the chosen run (what ``--peers-from`` reads).
    chosen = Path(results[best]["policy"])
    write_bytes_atomic(out / "policy.json", chosen.read_bytes())
    write_json(out / "report.json", PeerPolicy.load(chosen).report, indent=2)
    write_json(out / "tuning.json", tuning, indent=1)
    return tuning


def settings_fields(learner: str, name: str) -> dict[str, Any]:
    """The fields the named settings change, JSON-ready (tuples as lists)."""
    return {
        k: list(v) if isinstance(v, tuple) else v for k, v in SETTINGS[learner][name].items()
    }


def format_tuning(tuning: dict) -> str:
    """One line per candidate and the choice, as ``lfe tune-peers`` prints them."""
    lines = [
        f"{name}: plateau {r['plateau']:.1%}, {r['search_steps']:,} search steps, "
        f"{r['cost_steps']:,} steps run"
        for name, r in tuning["candidates"].items()
    ]
    lines.append(
        f"best: {tuning['best']} ({tuning['rule']}); the tuning ran {tuning['cost_steps']:,} "
        f"steps"
    )
    return "\n".join(lines)


def tuning_markdown(tuning: dict) -> str:
    """docs/peers.md's tuning table of one learner, from its committed ``tuning.json``."""
    lines = [
        "| settings | what they change | plateau (validation) | search steps | steps run |",
        "|---|---|---:|---:|---:|",
    ]
    for name, r in tuning["candidates"].items():
        changed = ", ".join(f"{k} {v}" for k, v in r["settings"].items()) or "today's settings"
        mark = " (chosen)" if name == tuning["best"] else ""
        lines.append(
            f"| `{name}`{mark} | {changed} | {r['plateau']:.1%} | {r['search_steps']:,} | "
            f"{r['cost_steps']:,} |"
        )
    lines += [
        "",
        f"{tuning['learner'].upper()}, {tuning['steps']:,} steps per candidate, seed "
        f"{tuning['seed']}, validation placements seed {tuning['validation_seed']}. Chosen: "
        f"`{tuning['best']}` ({tuning['rule']}). The tuning's cost, every period run: "
        f"{tuning['cost_steps']:,} steps.",
    ]
    return "\n".join(lines) + "\n"
