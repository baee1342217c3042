"""``lfe peers``: today's learners, Stable-Baselines3 PPO, DQN and RecurrentPPO, on the task.

Trains PPO or DQN (``MlpPolicy`` on the feature observations over the native vector environment;
``--observation memory``: the features and the memory of what left the view; ``stack``: the
last ``--frame-stack`` observations; ``pixels``: PPO with ``CnnPolicy`` on 84x84 onboard
frames) or ``recurrent-ppo`` (sb3-contrib's LSTM on the features) with the sparse reward,
the Q-learning baseline's LEM start schedule and its learning-curve protocol (greedy success on
the same validation placements every ``--eval-interval`` steps, the same plateau rule, validation
periods counted as search). Progress goes to stderr. Writes ``OUT/policy.json`` (format
``lfe-sb3-policy``, loads where every saved policy loads), ``OUT/report.json`` and
``OUT/checkpoint/``; ``--resume`` continues from that checkpoint (after Ctrl-C, or with a larger
``--steps`` while the curve still rises). Needs the ``[peers]`` extra (``make peers``).
Vision in the loop: ``lfe replay --state-map OUT/policy.json``. See docs/peers.md. The work:
``lfe_tools.training.peer_run.run_peer``.

Examples::

    lfe peers ppo --steps 1500000 --out out/peers/ppo
    lfe peers dqn --steps 1500000 --out out/peers/dqn --seed 1
    lfe peers ppo --steps 3000000 --out out/peers/ppo --resume     # continue, more steps
    lfe peers ppo --observation memory --steps 1500000 --out out/peers/ppo_memory
    lfe peers ppo --observation stack --frame-stack 4 --steps 1500000 --out out/peers/ppo_stack
    lfe peers recurrent-ppo --steps 1500000 --out out/peers/recurrent_ppo
    lfe peers dqn --settings zoo_lunarlander --steps 1500000 --out out/peers/dqn_zoo
    lfe peers ppo --observation pixels --steps 20000 --out out/peers/ppo-pixels
    lfe replay --state-map out/peers/ppo/policy.json --episodes 300 --json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lfe_tools.cli.arguments import (
    add_learning_run,
    default_of,
    nonnegative_int,
    positive_int,
    probability,
)
from lfe_tools.training.peer_run import format_peer, run_peer
from lfe_vision.baselines.peer_config import DEFAULT_ENVS, PeerConfig
from lfe_vision.progress import cli_progress


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``peers`` subcommand."""
    p = sub.add_parser(
        "peers",
        help="Stable-Baselines3 PPO / DQN / RecurrentPPO, measured like the Q-learning baseline",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("learner", help="ppo, dqn or recurrent-ppo")
    add_learning_run(p, run_peer)
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint/")
    p.add_argument(
        "--observation",
        default=default_of(run_peer, "observation"),
        help="%(default)s (default), memory, stack or pixels",
    )
    p.add_argument(
        "--frame-stack",
        type=positive_int,
        help=f"observations stacked with stack ({default_of(PeerConfig, 'frame_stack')})",
    )
    p.add_argument(
        "--anywhere-share",
        type=probability,
        help=f"share of anywhere starts from the last LEM stage on "
        f"({default_of(PeerConfig, 'anywhere_share')})",
    )
    p.add_argument(
        "--settings",
        default=default_of(run_peer, "settings"),
        help="the learner's named network settings: %(default)s (default) or one of "
        "rl-baselines3-zoo's (zoo_lunarlander, zoo_mountaincar; docs/peers.md)",
    )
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
        frame_stack=args.frame_stack,
        anywhere_share=args.anywhere_share,
        settings=args.settings,
        eval_interval=args.eval_interval,
        eval_episodes=args.eval_episodes,
        resume=args.resume,
        test_episodes=args.test_episodes,
        threads=args.threads,
        progress=cli_progress(),
    )
    print(format_peer(report))
    if args.json:
        print(json.dumps(report, indent=2))
    return 0
