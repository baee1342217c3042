"""Build a state map by the paper's algorithm and save it (``lfe build-states``).

The trial runner (fast or rendered, optional perception-like feature noise), the builder's
settings by their CLI names (any left out take ``builder_defaults()``), checkpointing after
every level to ``OUT.partial.json``, and the summary the command prints.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from lfe_vision.outputs import locks_outputs
from lfe_vision.vocabulary import START_KINDS as KINDS  # what a schedule entry may name

#: ``build`` keyword -> ``StateSpaceBuilder`` hyperparameter.
PARAMS = {
    "mode": "mode",
    "seed": "seed",
    "starts": "starts_per_level",
    "max_levels": "max_levels",
    "precision": "precision_target",
    "partial_precision": "partial_precision",
    "max_split": "max_split",
    "difficulty": "difficulty_schedule",
    "coverage": "coverage",
    "coverage_target": "coverage_target",
    "coverage_samples": "coverage_samples",
    "memory": "memory",
    "pilot": "pilot_share",
    "reuse_checks": "reuse_checks",
    "reuse_trials": "reuse_trials",
    "keep_states": "keep_states",
}

#: On/off switches of how the search is spent (docs/states.md has each one's measurement).
SEARCH_SWITCHES = (
    (
        "--reuse-checks",
        "coverage checks rerun only the episodes the new states change (default: on; the map "
        "and its figures are the same either way)",
    ),
    (
        "--reuse-trials",
        "a stored trial of a start where every action failed becomes a success once it "
        "enters a state found later, fitted without running it again (default: off)",
    ),
    (
        "--keep-states",
        "a level whose states together lower the closed-loop success keeps those that, added "
        "one at a time, do not (default: off)",
    ),
)


def parse_difficulty(text: str) -> tuple[tuple[str, float, float], ...]:
    """``"0-0.4,orbit:0-1"`` -> ``(("visible", 0.0, 0.4), ("orbit", 0.0, 1.0))``.

    Raises ``argparse.ArgumentTypeError`` naming a bad entry.
    """
    schedule = []
    for part in text.split(","):
        kind, _, rng = part.strip().rpartition(":")
        kind = kind or "visible"
        lo, sep, hi = rng.partition("-")
        try:
            lo_hi = (float(lo), float(hi))
        except ValueError:
            lo_hi = None
        if kind not in KINDS or not sep or lo_hi is None or not 0.0 <= lo_hi[0] <= lo_hi[1] <= 1:
            raise argparse.ArgumentTypeError(
                f"schedule entry {part.strip()!r} is not [KIND:]LO-HI with KIND in {KINDS} "
                "and 0 <= LO <= HI <= 1"
            )
        schedule.append((kind, *lo_hi))
    return tuple(schedule)


def checkpoint_path(out: Path) -> Path:
    """Where an interrupted build of ``out`` keeps its progress."""
    out = Path(out)
    return out.with_name(out.stem + ".partial.json")


@locks_outputs(out="file")
def build(
    out: Path,
    *,
    runner: str = "fast",
    policy: Path | dict | None = None,
    perception: Path | None = None,
    noise_from: Path | None = None,
    progress=None,
    resume: bool = False,
    **params: Any,
) -> dict:
    """Build, save and return a summary (path, states, search steps, coverage, levels).

    ``params``: builder settings by their CLI names (``starts``, ``max_levels``, ``precision``,
    ``difficulty``, ...; see ``PARAMS``); a missing or None one takes the builder's default.
    """
    from lfe_tools.rollouts.feature_noise import FeatureNoise
    from lfe_tools.rollouts.runners import FastTrialRunner, RenderedTrialRunner
    from lfe_vision.control import PolicyConfig
    from lfe_vision.errors import ConfigError, check_keys
    from lfe_vision.jsonfile import read_json
    from lfe_vision.states.builder import StateSpaceBuilder

    check_keys(params, PARAMS, what="build")
    kwargs = {PARAMS[k]: v for k, v in params.items() if v is not None}
    if isinstance(policy, Path):
        policy = read_json(policy, what="PolicyConfig file", error=ConfigError)
    policy_config = PolicyConfig.from_dict(policy, "--policy") if policy else PolicyConfig()
    noise = None
    if noise_from is not None:
        if runner != "fast":
            raise ConfigError("--noise-from is for the fast runner (rendered trials perceive)")
        from lfe_vision.perception import Perception, PerceptionConfig

        p = Perception(PerceptionConfig.load(perception) if perception else None)
        noise = FeatureNoise.from_dataset(noise_from, frames=None, perception=p)
    if runner == "rendered":
        from lfe_vision.perception import Perception, PerceptionConfig

        p = Perception(PerceptionConfig.load(perception) if perception else None)
        trial_runner = RenderedTrialRunner(perception=p, policy=policy_config)
    else:
        trial_runner = FastTrialRunner(noise=noise, policy=policy_config)
    t0 = time.perf_counter()
    try:
        builder = StateSpaceBuilder(progress=progress, **kwargs).fit(
            trial_runner, checkpoint=checkpoint_path(out), resume=resume
        )
    finally:
        trial_runner.close()
    smap = builder.state_map_
    smap.metadata.update({"runner": runner, "wall_seconds": time.perf_counter() - t0})
    if noise is not None:
        smap.metadata["feature_noise"] = noise.to_dict()
    smap.save(out)
    return {
        "path": str(out),
        "n_states": len(smap),
        "views": smap.view_counts(),
        "search_steps": builder.search_steps_,
        "coverage": builder.coverage_,
        "coverage_measure": builder.coverage,
        "state_coverage": builder.state_coverage_,
        "view_coverage": builder.view_coverage_,
        "coverage_steps": builder.coverage_steps_,
        "stopped_because": builder.stopped_because_,
        "policy_config": policy_config.to_dict(),
        "wall_seconds": smap.metadata["wall_seconds"],
        "levels": smap.metadata["levels"],
    }


def format_build(summary: dict) -> str:
    """The report ``lfe build-states`` prints: the totals, then one line per level."""
    views = ", ".join(f"{k} {v}" for k, v in summary["views"].items())
    geo = ", ".join(f"{k} {v:.0%}" for k, v in summary["view_coverage"].items())
    lines = [
        f"{summary['n_states']} states ({views}), {summary['search_steps']:,} search steps "
        f"(coverage checks {summary['coverage_steps']:,}), coverage {summary['coverage']:.1%} "
        f"({summary['coverage_measure']}; views {geo}), stopped: {summary['stopped_because']}, "
        f"{summary['wall_seconds']:.0f} s -> {summary['path']}"
    ]
    for lv in summary["levels"]:
        acts = ", ".join(
            f"{s['action']}@{s['key']} (prec {s['precision']:.2f}, recall {s['recall']:.2f})"
            for s in lv["states"]
        )
        lines.append(
            f"  S{lv['level']} ({lv['kind']}): {len(lv['states'])} states [{acts or '-'}] "
            f"coverage {lv['coverage']:.1%}, {lv['successes']}/{lv['trials']} trials ok, "
            f"{lv['search_steps']:,} steps (trials {lv.get('trial_steps', 0):,}, verification "
            f"{lv.get('verify_steps', 0):,}"
            + (f", {lv['cycled_trials']} ended in a loop" if lv.get("cycled_trials") else "")
            + (f", {lv['lost_trials']} lost the ball" if lv.get("lost_trials") else "")
            + f", checks {lv['coverage_steps']:,}, driving "
            f"{lv.get('drive_steps', 0):,})"
            + (" abandoned after its pilot" if lv.get("abandoned") else "")
            + ("" if lv.get("kept", True) else " not kept")
        )
    return "\n".join(lines)
