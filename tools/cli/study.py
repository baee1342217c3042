"""``lfe study memory|keep-states``: studies of builder variants behind the docs.

``memory``: does memory of what left the view help the learned map? ``keep-states``: does a
level that keeps those of its states that do not lower the closed-loop success
(``--keep-states``) shoot from more starts than the defaults, and at what search cost?

Builds the study's variants (``memory``: ``memoryless``, the defaults, and ``memory``, states
over memory; ``keep-states``: ``defaults`` and ``keep_states``; ``--variants`` picks others)
for every builder seed at full scale, measures each on the protocol's held-out placements
(exact features for every seed, vision in the loop for the first), the first seed's failure
breakdown from ``anywhere`` placements, and trained peers beside them (``--peers-from``).
Writes ``OUT/NAME_study.json`` (docs/results.md's "Memory" section and docs/states.md's
keep-states table are generated from the committed copies); an interrupted study continues
where it stopped when run again. The work: ``lfe_tools.experiments.memory_study.memory_study``.

Examples::

    lfe study memory --out out/memory_study
    lfe study memory --out out/memory_study --peers-from out/peers_mem --seeds 0,1,2
    lfe study memory --out out/quick --seeds 0 --episodes 100 --vision-episodes 0
    lfe study keep-states --out out/keep_study
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lfe_tools.cli.arguments import default_of, nonnegative_int, positive_int
from lfe_vision.progress import cli_progress


def _seeds(text: str) -> tuple[int, ...]:
    try:
        seeds = tuple(int(v) for v in text.split(","))
    except ValueError:
        seeds = ()
    if not seeds or any(v < 0 for v in seeds):
        raise argparse.ArgumentTypeError(
            f"seeds must be ints >= 0 separated by commas, got {text!r}"
        )
    return seeds


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``study`` subcommand."""
    from lfe_tools.experiments import memory_study as study

    p = sub.add_parser(
        "study",
        help="studies of builder variants behind the docs",
        description=__doc__.splitlines()[0],
    )
    p.add_argument(
        "name",
        choices=tuple(study.STUDIES),
        help="memory: states over memory against none; keep-states: a level keeps the states "
        "that do not lower the success, against the defaults",
    )
    p.add_argument("--out", type=Path, required=True, help="folder for maps, rows and the JSON")
    p.add_argument(
        "--seeds",
        type=_seeds,
        default=default_of(study.memory_study, "seeds"),
        help="builder seeds, e.g. 0,1,2",
    )
    p.add_argument(
        "--variants",
        nargs="+",
        choices=tuple(study.VARIANTS),
        help="builder variants (default: the study's own)",
    )
    p.add_argument(
        "--episodes",
        type=positive_int,
        default=default_of(study.memory_study, "episodes"),
        help="held-out placements of each kind (exact features)",
    )
    p.add_argument(
        "--vision-episodes",
        type=nonnegative_int,
        default=default_of(study.memory_study, "vision_episodes"),
        help="of those, rendered with vision in the loop (first seed; 0: none)",
    )
    p.add_argument("--peers-from", type=Path, help="trained peers, DIR/KEY/policy.json")
    p.add_argument("--workers", type=positive_int, help="rendering processes (default: all cores)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Run the study and print its table."""
    from lfe_tools.experiments.memory_study import memory_markdown, memory_study, study_file

    doc = memory_study(
        args.out,
        study=args.name,
        seeds=args.seeds,
        variants=None if args.variants is None else tuple(args.variants),
        episodes=args.episodes,
        vision_episodes=args.vision_episodes,
        peers_from=args.peers_from,
        workers=args.workers,
        say=cli_progress(),
    )
    print(memory_markdown(doc))
    print(f"-> {study_file(args.out, args.name)}")
    return 0
