"""``lfe reproduce``: the paper's Table 1 (and our variants) in one command, plus Figure 5.

Every method builds or learns its policy, then runs with vision in the loop (rendered frames ->
perception -> controller, ``lfe_tools.rollouts.episodes.run_episodes``) from the same seeded
held-out placements (``lfe_tools.rollouts.protocol.HELD_OUT_SEED``): ``visible`` ones and
``anywhere`` ones. Rows (``METHODS``, ``lfe_tools.experiments.reproduce``):

- ``default``: **the headline**, the proposed builder with its defaults: both-in-view levels,
  then partial-view levels, closed-loop coverage stop, and a controller on which no rule of
  ours acts (``PolicyConfig(fallback="map")``);
- ``previous``: the previous work, Q-learning on the 319 hand-made states (``lfe qlearn``);
  its search steps are the steps to its plateau, validation episodes up to it included;
- ``paper`` / ``split``: the builder in paper mode / with split clusters, with the paper's
  stop (geometric coverage per view kind, ``coverage="states"``);
- ``gaussian``: paper mode with the Gaussian boundary (``states/boundary.py``);
- ``kd``: a kd-tree partition of the paper-mode build's kept both-in-view vectors
  (``baselines/kdtree.py``; the same trials, so the same search steps);
- ``lean``: the default with ``Scale.lean_starts`` start placements per level;
- ``rule`` (ablation): an empty map with the hand-written ``line_up`` rule, which drives alone,
  with no search at all: the best rule that needs no learning;
- ``default_rule`` (ablation): the default map with the ``line_up`` rule acting in no state;
- ``ppo`` / ``dqn``: Stable-Baselines3 PPO and DQN on the feature observations (``lfe peers``),
  the Q-learning baseline's protocol; a network has no states; ``ppo_memory`` / ``dqn_memory``
  on the features and the memory of what left the view, ``ppo_stack`` on 4 stacked
  observations, ``recurrent_ppo`` (sb3-contrib's LSTM) on the features. They need the
  ``[peers]`` extra: without it the other rows run and one line says how to add these.

The headline, Q-learning and the strongest peer (from ``anywhere`` placements) also run with
seeds 1 and 2 (``lfe_tools.experiments.table1_seeds``: mean and range over the seeds; with
``--q-table Q.json`` seed S reuses ``Q_seedS.json`` beside it, else trains it; with
``--peers-from DIR`` it reuses ``DIR/KEY_seedS/`` and leaves out a seed DIR lacks). Every
learned row's snapshots (builder levels, validation points) are measured on one report set no
method sees (``lfe_tools.experiments.report_set``): the learning-curve plot and the
steps-to-reach table come from it. The headline map and the peers also run with vision on the
``randomized`` look.

Only the two ablation rows use a rule (the ``rule`` column says so); every other row drives on
what it learned. Each row reports which share of control periods a state, a map-derived hold
or a rule chose the action (``state_share``, ``hold_share``, ``fallback_share``), per kind of
placement, and the builder rows their per-state precision (``states`` in the JSON).

Writes under DIR: ``table1.md``, ``table1.json``, ``figure5_level1.png``,
``figure5_level2.png``, ``figure5.json``, ``figure5.rrd`` (Figure 5 of the paper-mode map, with
what level 2's backward trials did), the policies (``policies/``) and one cache file per
finished step (``rows/``): an interrupted run continues where it stopped when started again
with the same DIR and scale.

Scales: ``tiny`` (seconds: tests), ``small`` (minutes: ``make demo``), ``full`` (the builder's
defaults, Q-learning over its grid; see the docs for the time it took).

Examples::

    lfe reproduce --out out/reproduce                    # small scale
    lfe reproduce --full --out out/reproduce_full         # the complete run
    lfe reproduce --full --q-table out/q.json --out out/reproduce_full   # reuse a trained Q table
    lfe reproduce --full --out out/reproduce_full --backend ray --address 10.0.0.1:6379

``--backend ray`` runs every row's learning step (build, Q-learning, peer training) and every
evaluation as Ray tasks, side by side (``docs/cluster.md``); this process writes their results
into DIR, and the cache in DIR does not depend on the backend.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lfe_tools.cli.arguments import default_of, positive_int
from lfe_tools.experiments.reproduce import SCALES, reproduce
from lfe_tools.experiments.table1 import curves_from_json, markdown_from_json
from lfe_tools.running.execution import BACKENDS, make_backend
from lfe_vision.jsonfile import json_default
from lfe_vision.progress import cli_progress


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``reproduce`` subcommand."""
    p = sub.add_parser(
        "reproduce",
        help="Table 1 (previous work, proposed, variants) and Figure 5",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--out", type=Path, default=Path("out/reproduce"), help="output folder DIR")
    p.add_argument("--scale", choices=tuple(SCALES), default=default_of(reproduce, "scale"))
    p.add_argument("--full", action="store_true", help="the complete run (same as --scale full)")
    p.add_argument("--q-table", type=Path, help="reuse a trained lfe-q-table file (lfe qlearn)")
    p.add_argument(
        "--peers-from",
        type=Path,
        metavar="DIR",
        help="reuse trained peers: DIR/KEY/policy.json for KEY ppo, dqn, ppo_memory, dqn_memory, "
        "ppo_stack, recurrent_ppo (lfe peers; rows it lacks are left out)",
    )
    p.add_argument("--no-peers", action="store_true", help="leave out the peers' rows")
    p.add_argument("--workers", type=positive_int, help="rendering processes (default: all cores)")
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default=default_of(make_backend, "name"),
        help="where the steps run: docs/cluster.md",
    )
    p.add_argument("--address", help="ray: join this cluster (default $RAY_ADDRESS; else local)")
    p.add_argument(
        "--restart", action="store_true", help="discard a cached run of other settings in DIR"
    )
    p.add_argument("--json", action="store_true", help="print table1.json at the end")
    p.add_argument(
        "--from-json",
        type=Path,
        metavar="TABLE1_JSON",
        help="run nothing: print the Markdown tables of a table1.json (as the docs show them)",
    )
    p.add_argument(
        "--curves",
        type=Path,
        metavar="PNG",
        help="with --from-json: also draw its learning curves into PNG",
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Run and print the table."""
    if args.from_json:
        print(markdown_from_json(args.from_json), end="")
        if args.curves:
            print(f"wrote {curves_from_json(args.from_json, args.curves)}")
        return 0
    table = reproduce(
        args.out,
        scale="full" if args.full else args.scale,
        q_table=args.q_table,
        workers=args.workers,
        backend=make_backend(args.backend, args.address, args.workers),
        restart=args.restart,
        peers=False if args.no_peers else None,
        peers_from=args.peers_from,
        say=cli_progress(),
    )
    print(table["markdown"])
    print(
        f"wrote {args.out / 'table1.md'}, {args.out / 'table1.json'}, "
        f"{args.out / 'learning_curves.png'}, Figure 5 in {args.out}"
    )
    if args.json:
        table.pop("markdown")
        print(json.dumps(table, indent=1, default=json_default))
    return 0
