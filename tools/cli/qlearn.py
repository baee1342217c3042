"""``lfe qlearn``: the previous work's baseline, Q-learning on the hand-made 319 states.

Trains (batched worlds, exact features, LEM schedule), prints the learning curve as it goes,
saves the greedy policy as an ``lfe-q-table`` file and reports the best setting, the states
visited, the search steps to the plateau and the greedy success rate on the held-out
placements (exact features). ``--grid`` runs the small grid over learning rate, discount and
exploration (each setting ``--steps`` long) and keeps the best. ``--resume`` continues an
interrupted run from its checkpoint (``OUT.ckpt.npz``, one per grid setting), with the same
result as an uninterrupted run. Vision in the loop: ``lfe replay --state-map OUT``. The work:
``lfe_tools.training.qlearn.run_qlearn``.

Examples::

    lfe qlearn --out out/q.json --steps 2000000
    lfe qlearn --out out/q.json --grid --steps 500000 --json
    lfe qlearn --out out/q.json --steps 20000000 --resume      # after Ctrl-C, same command
    lfe qlearn --out out/q.json --full                         # 300M steps (many hours)
    lfe replay --state-map out/q.json --episodes 300 --json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lfe_tools.cli.arguments import (
    default_of,
    nonnegative_int,
    positive_int,
    positive_probability,
    probability,
)
from lfe_tools.training.qlearn import FULL_STEPS, format_qlearn, run_qlearn
from lfe_vision.jsonfile import json_default
from lfe_vision.progress import cli_progress


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``qlearn`` subcommand."""
    p = sub.add_parser(
        "qlearn",
        help="Q-learning on the hand-made state space (the previous work's baseline)",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--out", type=Path, required=True, help="where to write the policy (JSON)")
    p.add_argument(
        "--steps",
        type=positive_int,
        default=default_of(run_qlearn, "steps"),
        help="search steps (per grid setting)",
    )
    p.add_argument("--full", action="store_true", help=f"train {FULL_STEPS:,} steps")
    p.add_argument("--grid", action="store_true", help="grid over learning rate, discount, eps")
    p.add_argument("--seed", type=nonnegative_int, default=default_of(run_qlearn, "seed"))
    p.add_argument("--resume", action="store_true", help="continue from OUT.ckpt.npz")
    p.add_argument("--learning-rate", type=positive_probability)
    p.add_argument("--discount", type=positive_probability, help="per control period")
    p.add_argument("--epsilon", type=probability, help="initial exploration")
    p.add_argument("--persist", type=positive_int, help="hysteresis periods")
    p.add_argument("--batch", type=positive_int, help="worlds stepped together")
    p.add_argument("--eval-interval", type=positive_int, help="steps between evaluations")
    p.add_argument(
        "--eval-episodes",
        type=positive_int,
        default=default_of(run_qlearn, "eval_episodes"),
        help="validation placements",
    )
    p.add_argument(
        "--test-episodes",
        type=positive_int,
        default=default_of(run_qlearn, "test_episodes"),
        help="held-out placements",
    )
    p.add_argument("--threads", type=positive_int, help="physics threads (default: all)")
    p.add_argument("--json", action="store_true", help="print the report as JSON at the end")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Train and print the report."""
    report = run_qlearn(
        args.out,
        steps=args.steps,
        full=args.full,
        seed=args.seed,
        grid=args.grid,
        resume=args.resume,
        learning_rate=args.learning_rate,
        discount=args.discount,
        epsilon=args.epsilon,
        persist=args.persist,
        batch=args.batch,
        eval_interval=args.eval_interval,
        eval_episodes=args.eval_episodes,
        test_episodes=args.test_episodes,
        threads=args.threads,
        progress=cli_progress(),
    )
    print(format_qlearn(report))
    if args.json:
        print(json.dumps(report, indent=2, default=json_default))
    return 0
