"""``lfe peers``: today's learners, Stable-Baselines3 PPO and DQN, on the shooting task.

Trains PPO or DQN (``MlpPolicy`` on the feature observations over the native vector environment;
``--observation pixels``: PPO with ``CnnPolicy`` on 84x84 onboard frames) with the sparse reward,
the Q-learning baseline's LEM start schedule and its learning-curve protocol (greedy success on
the same validation placements every ``--eval-interval`` steps, the same plateau rule, validation
periods counted as search). Progress goes to stderr. Writes ``OUT/policy.json`` (format
``lfe-sb3-policy``, loads where every saved policy loads), ``OUT/report.json`` and
``OUT/checkpoint/``; ``--resume`` continues from that checkpoint (after Ctrl-C, or with a larger
``--steps`` while the curve still rises). Needs the ``[peers]`` extra (``make peers``).
Vision in the loop: ``lfe replay --state-map OUT/policy.json``. See docs/peers.md. The work:
``sim_render.harness.peer_run.run_peer``.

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

from lfe_vision.baselines.peer_config import DEFAULT_ENVS, PeerConfig
from sim_render.harness.arguments import default_of, nonnegative_int, positive_int
from sim_render.harness.peer_run import format_peer, run_peer


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``peers`` subcommand."""
    p = sub.add_parser(
        "peers",
        help="Stable-Baselines3 PPO / DQN on the task, measured like the Q-learning baseline",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("learner", help="ppo or dqn")
    p.add_argument(
        "--steps",
        type=positive_int,
        default=default_of(run_peer, "steps"),
        help="training steps (periods)",
    )
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint/")
    p.add_argument(
        "--observation",
        default=default_of(run_peer, "observation"),
        help="%(default)s (default) or pixels",
    )
    p.add_argument("--seed", type=nonnegative_int, default=default_of(run_peer, "seed"))
    p.add_argument(
        "--envs",
        type=positive_int,
        help="worlds (default " + "; ".join(f"{k} {v}" for k, v in DEFAULT_ENVS.items()) + ")",
    )
    p.add_argument(
        "--action-repeat",
        type=positive_int,
        help=f"periods per decision ({default_of(PeerConfig, 'action_repeat')})",
    )
    p.add_argument("--eval-interval", type=positive_int, help="default: steps / 12")
    p.add_argument(
        "--eval-episodes",
        type=positive_int,
        default=default_of(run_peer, "eval_episodes"),
        help="validation placements",
    )
    p.add_argument(
        "--test-episodes",
        type=nonnegative_int,
        default=default_of(run_peer, "test_episodes"),
        help="held-out placements",
    )
    p.add_argument("--threads", type=positive_int, help="physics threads (default: all)")
    p.add_argument("--json", action="store_true", help="print the report as JSON at the end")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Train and print a summary line (and the report with ``--json``)."""
    report = run_peer(
        args.learner,
        args.out,
        steps=args.steps,
        observation=args.observation,
        seed=args.seed,
        envs=args.envs,
        action_repeat=args.action_repeat,
        eval_interval=args.eval_interval,
        eval_episodes=args.eval_episodes,
        resume=args.resume,
        test_episodes=args.test_episodes,
        threads=args.threads,
        progress=lambda line: print(line, file=sys.stderr, flush=True),
    )
    print(format_peer(report))
    if args.json:
        print(json.dumps(report, indent=2))
    return 0
