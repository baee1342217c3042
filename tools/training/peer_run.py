"""``lfe peers`` settings -> ``PeerConfig`` -> ``peer_training.train_peer``; and its report.

``run_peer``'s defaults are ``PeerConfig``'s (the library's) and the protocol's held-out count.
"""

from __future__ import annotations

from pathlib import Path

from lfe_tools.rollouts.protocol import HELD_OUT_EPISODES
from lfe_vision.baselines.peer_config import PeerConfig


def run_peer(
    learner: str,
    out: Path,
    *,
    steps: int = PeerConfig.total_steps,
    observation: str = PeerConfig.observation,
    seed: int = PeerConfig.seed,
    envs: int | None = None,
    action_repeat: int | None = None,
    frame_stack: int | None = None,
    anywhere_share: float | None = None,
    settings: str = "default",
    eval_interval: int | None = None,
    eval_episodes: int = PeerConfig.eval_episodes,
    resume: bool = False,
    test_episodes: int = HELD_OUT_EPISODES,
    threads: int | None = None,
    progress=None,
) -> dict:
    """Train a peer into ``out`` and return the report (also in ``out/report.json``).

    ``None`` keeps ``PeerConfig``'s default of a field.
    """
    from lfe_tools.training.peer_training import train_peer
    from lfe_vision.baselines.peer_config import peer_config

    config = peer_config(
        learner,
        steps=steps,
        observation=observation,
        seed=seed,
        envs=envs if envs is not None else 0,  # 0: PeerConfig's default
        action_repeat=action_repeat,
        frame_stack=frame_stack,
        anywhere_share=anywhere_share,
        settings=settings,
        eval_interval=eval_interval if eval_interval is not None else 0,  # 0: steps / 12
        eval_episodes=eval_episodes,
    )
    return train_peer(
        config,
        out,
        resume=resume,
        test_episodes=test_episodes,
        threads=threads,
        progress=progress,
    )


def format_peer(report: dict) -> str:
    """The summary line ``lfe peers`` prints: plateau, search steps and held-out successes."""
    parts = []
    for kind, h in report.get("held_out", {}).items():
        lo, hi = h["ci95"]
        parts.append(
            f"{kind} {h['successes']}/{h['episodes']} = {h['success_rate']:.1%} "
            f"(95% CI {lo:.1%}-{hi:.1%})"
        )
    feats = "rendered pixels" if report["observation"] == "pixels" else "exact features"
    return (
        f"{report['learner']} ({report['policy']}, {report['observation']}): plateau "
        f"{report['plateau']:.1%} after {report['search_steps']:,} search steps "
        f"({report['steps']:,} run, {report['train_steps_per_second'] or 0:,.0f} training "
        f"steps/s, {report['wall_seconds']:.0f} s); held-out ({feats}): "
        f"{'; '.join(parts) or 'not run'} -> {report['path']}"
    )
