"""``lfe tune-peers``: train a peer's named settings on the protocol and choose the best.

Trains every candidate of the learner's settings (today's ``default`` and rl-baselines3-zoo's
entries for small discrete tasks, docs/peers.md "Tuning") as ``lfe peers`` would, at the same
budget and seed, into ``OUT/NAME/``; chooses on the validation curve (highest plateau, then
fewest search steps) and writes ``OUT/tuning.json`` with each candidate's plateau, search steps
and the tuning's own cost in steps. Run it again to resume. ``--reuse NAME=PATH`` takes a
finished run of exactly that candidate (its ``policy.json``) instead of training it again.
The work: ``lfe_tools.training.peer_tuning.tune_peer``.

Examples::

    lfe tune-peers ppo --steps 1500000 --out out/tune/ppo --reuse default=out/peers/ppo/policy.json
    lfe tune-peers dqn --steps 1500000 --out out/tune/dqn
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lfe_tools.cli.arguments import add_learning_run, positive_int
from lfe_tools.training.peer_tuning import format_tuning, tune_peer
from lfe_vision.errors import ConfigError
from lfe_vision.progress import cli_progress


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``tune-peers`` subcommand."""
    p = sub.add_parser(
        "tune-peers",
        help="train a peer's named settings (today's, rl-baselines3-zoo's) and choose the best",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("learner", help="ppo or dqn")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    add_learning_run(p, tune_peer)  # of every candidate
    p.add_argument(
        "--candidates", help="comma-separated settings names (default: all of the learner's)"
    )
    p.add_argument(
        "--reuse",
        action="append",
        metavar="NAME=PATH",
        help="a finished run of candidate NAME (its policy.json), not trained again",
    )
    p.add_argument("--threads", type=positive_int, help="physics threads (default: all)")
    p.set_defaults(func=main)


def reuse_map(items: list[str] | None) -> dict[str, Path]:
    """``["NAME=PATH", ...]`` as a dict (ConfigError naming a malformed item)."""
    out = {}
    for item in items or ():
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise ConfigError(f"--reuse must be NAME=PATH, got {item!r}")
        out[name] = Path(path)
    return out


def main(args: argparse.Namespace) -> int:
    """Tune and print one line per candidate and the choice."""
    candidates = tuple(n for n in (args.candidates or "").split(",") if n) or None
    tuning = tune_peer(
        args.learner,
        args.out,
        steps=args.steps,
        seed=args.seed,
        eval_interval=args.eval_interval,
        eval_episodes=args.eval_episodes,
        candidates=candidates,
        reuse=reuse_map(args.reuse),
        threads=args.threads,
        progress=cli_progress(),
    )
    print(format_tuning(tuning))
    print(f"-> {Path(args.out) / 'tuning.json'}")
    return 0
