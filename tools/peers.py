"""``lfe peers``: today's learners, Stable-Baselines3 PPO and DQN, on the shooting task.

Trains PPO or DQN (``MlpPolicy`` on the feature observations over the native vector environment;
``--observation pixels``: PPO with ``CnnPolicy`` on 84x84 onboard frames) with the sparse reward,
the Q-learning baseline's LEM start schedule and its learning-curve protocol (greedy success on
the same validation placements every ``--eval-interval`` steps, the same plateau rule, validation
periods counted as search). Progress goes to stderr. Writes ``OUT/policy.json`` (format
``lfe-sb3-policy``, loads where every saved policy loads), ``OUT/report.json`` and
``OUT/checkpoint/``; ``--resume`` continues from that checkpoint (after Ctrl-C, or with a larger
``--steps`` while the curve still rises). Needs the ``[peers]`` extra (``make peers``).
Vision in the loop: ``lfe replay --state-map OUT/policy.json``. See docs/peers.md.

Examples::

    lfe peers ppo --steps 1500000 --out out/peers/ppo
    lfe peers dqn --steps 1500000 --out out/peers/dqn --seed 1
    lfe peers ppo --steps 3000000 --out out/peers/ppo --resume     # continue, more steps
    lfe peers ppo --observation pixels --steps 20000 --out out/peers/ppo-pixels
    lfe replay --state-map out/peers/ppo/policy.json --episodes 300 --json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lfe_vision.errors import ConfigError

LEARNERS = ("ppo", "dqn")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``peers`` subcommand."""
    p = sub.add_parser(
        "peers",
        help="Stable-Baselines3 PPO / DQN on the task, measured like the Q-learning baseline",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("learner", help="ppo or dqn")
    p.add_argument("--steps", type=int, default=1_500_000, help="training steps (periods)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint/")
    p.add_argument("--observation", default="features", help="features (default) or pixels")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--envs", type=int, default=0, help="worlds (default 16; pixels 4)")
    p.add_argument("--action-repeat", type=int, default=None, help="periods per decision (4)")
    p.add_argument("--eval-interval", type=int, default=0, help="default: steps / 12")
    p.add_argument("--eval-episodes", type=int, default=100, help="validation placements")
    p.add_argument("--test-episodes", type=int, default=300, help="held-out placements")
    p.add_argument("--threads", type=int, default=None, help="physics threads (default: all)")
    p.add_argument("--json", action="store_true", help="print the report as JSON at the end")
    p.set_defaults(func=main)


def peer_config(
    learner: str,
    *,
    steps: int,
    observation: str = "features",
    seed: int = 0,
    envs: int = 0,
    action_repeat: int | None = None,
    eval_interval: int = 0,
    eval_episodes: int = 100,
):
    """The run's ``PeerConfig`` from the command's values (ConfigError naming a bad one)."""
    from lfe_vision.baselines.peer_config import PeerConfig

    if learner not in LEARNERS:
        raise ConfigError(f"unknown learner {learner!r}; expected one of {LEARNERS}")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ConfigError(f"--steps must be a positive number of training steps, got {steps!r}")
    extra = {} if action_repeat is None else {"action_repeat": action_repeat}
    return PeerConfig(
        learner=learner,
        observation=observation,
        total_steps=steps,
        n_envs=envs,
        seed=seed,
        eval_interval=eval_interval,
        eval_episodes=eval_episodes,
        **extra,
    )


def peers(
    config,
    out: Path,
    *,
    resume: bool = False,
    test_episodes: int = 300,
    threads: int | None = None,
    progress=None,
) -> dict:
    """Train one peer into ``out`` on Q-learning's validation placements; return the report."""
    from lfe_vision.baselines.peers import require_sb3

    require_sb3()  # a clear error before MuJoCo is loaded when the extra is missing
    if test_episodes < 0:
        raise ConfigError(f"--test-episodes must be >= 0, got {test_episodes}")
    from lfe_vision.tools.qlearn import EVAL_SEED

    from sim_render.harness.peer_training import train_peer

    return train_peer(
        config,
        out,
        resume=resume,
        validation_seed=EVAL_SEED,
        test_episodes=test_episodes,
        threads=threads,
        progress=progress,
    )


def main(args: argparse.Namespace) -> int:
    """Train and print a summary line (and the report with ``--json``)."""
    config = peer_config(
        args.learner,
        steps=args.steps,
        observation=args.observation,
        seed=args.seed,
        envs=args.envs,
        action_repeat=args.action_repeat,
        eval_interval=args.eval_interval,
        eval_episodes=args.eval_episodes,
    )
    report = peers(
        config,
        args.out,
        resume=args.resume,
        test_episodes=args.test_episodes,
        threads=args.threads,
        progress=lambda line: print(line, file=sys.stderr, flush=True),
    )
    held = report.get("held_out", {})
    parts = []
    for kind, h in held.items():
        lo, hi = h["ci95"]
        parts.append(
            f"{kind} {h['successes']}/{h['episodes']} = {h['success_rate']:.1%} "
            f"(95% CI {lo:.1%}-{hi:.1%})"
        )
    feats = "rendered pixels" if report["observation"] == "pixels" else "exact features"
    print(
        f"{report['learner']} ({report['policy']}, {report['observation']}): plateau "
        f"{report['plateau']:.1%} after {report['search_steps']:,} search steps "
        f"({report['steps']:,} run, {report['train_steps_per_second'] or 0:,.0f} training "
        f"steps/s, {report['wall_seconds']:.0f} s); held-out ({feats}): "
        f"{'; '.join(parts) or 'not run'} -> {report['path']}"
    )
    if args.json:
        print(json.dumps(report, indent=2))
    return 0
