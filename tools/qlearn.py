"""``lfe qlearn``: the previous work's baseline, Q-learning on the hand-made 319 states.

Trains (batched worlds, exact features, LEM schedule), prints the learning curve as it goes,
saves the greedy policy as an ``lfe-q-table`` file and reports the best setting, the states
visited, the search steps to the plateau and the greedy success rate on the held-out
placements (exact features). ``--grid`` runs the small grid over learning rate, discount and
exploration (each setting ``--steps`` long) and keeps the best. ``--resume`` continues an
interrupted run from its checkpoint (``OUT.ckpt.npz``, one per grid setting), with the same
result as an uninterrupted run. Vision in the loop: ``lfe replay --state-map OUT``.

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
import sys
from dataclasses import replace
from pathlib import Path

from sim_render.harness.protocol import HELD_OUT_SEED

#: Search steps of ``--full`` (the paper's previous work needed about 500M).
FULL_STEPS = 300_000_000
#: Seed of the validation placements of the learning curve (not the held-out test set).
EVAL_SEED = 777


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``qlearn`` subcommand."""
    p = sub.add_parser(
        "qlearn",
        help="Q-learning on the hand-made state space (the previous work's baseline)",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--out", type=Path, required=True, help="where to write the policy (JSON)")
    p.add_argument("--steps", type=int, default=2_000_000, help="search steps (per grid setting)")
    p.add_argument("--full", action="store_true", help=f"train {FULL_STEPS:,} steps")
    p.add_argument("--grid", action="store_true", help="grid over learning rate, discount, eps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resume", action="store_true", help="continue from OUT.ckpt.npz")
    p.add_argument("--learning-rate", type=float, default=None)
    p.add_argument("--discount", type=float, default=None, help="per control period")
    p.add_argument("--epsilon", type=float, default=None, help="initial exploration")
    p.add_argument("--persist", type=int, default=None, help="hysteresis periods")
    p.add_argument("--batch", type=int, default=None, help="worlds stepped together")
    p.add_argument("--eval-interval", type=int, default=None, help="steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=100, help="validation placements")
    p.add_argument("--test-episodes", type=int, default=300, help="held-out placements")
    p.add_argument("--threads", type=int, default=None, help="physics threads (default: all)")
    p.add_argument("--json", action="store_true", help="print the report as JSON at the end")
    p.set_defaults(func=main)


def _config(args: argparse.Namespace, steps: int):
    from lfe_vision.baselines.qlearning import QLearningConfig

    over = {
        "learning_rate": args.learning_rate,
        "discount": args.discount,
        "epsilon": args.epsilon,
        "persist": args.persist,
        "batch_size": args.batch,
        "eval_interval": args.eval_interval,
    }
    cfg = QLearningConfig(total_steps=steps, seed=args.seed, eval_interval=max(1, steps // 12))
    return replace(cfg, **{k: v for k, v in over.items() if v is not None})


def qlearn(
    out: Path,
    config,
    *,
    grid: bool = False,
    resume: bool = False,
    eval_episodes: int = 100,
    test_episodes: int = 300,
    threads: int | None = None,
    progress=None,
) -> dict:
    """Train (one setting or the grid), save the best policy to ``out``, return the report."""
    from lfe_vision.baselines import handmade
    from lfe_vision.baselines.qlearning import QLearner, best_of, grid_configs
    from lfe_vision.baselines.qpolicy import QTablePolicy
    from sim_render import PlacementSampler, SceneConfig
    from sim_render.harness.qlearning_env import BatchQEnv, QEvaluator, run_q_fast

    scene = SceneConfig()
    thresholds = handmade.Thresholds()
    configs = grid_configs(config) if grid else [config]
    val = PlacementSampler(scene, "visible").sample(eval_episodes, seed=EVAL_SEED)
    evaluator = QEvaluator(val, scene, thresholds=thresholds, threads=threads)
    results = []
    try:
        for i, cfg in enumerate(configs):
            if progress:
                progress(
                    f"setting {i + 1}/{len(configs)}: learning rate {cfg.learning_rate}, "
                    f"discount {cfg.discount}, epsilon {cfg.epsilon}, persist {cfg.persist}, "
                    f"{cfg.total_steps:,} steps"
                )
            ckpt = out.with_name(out.stem + (f".ckpt{i}" if grid else ".ckpt") + ".npz")
            env = BatchQEnv(cfg.batch_size, scene, seed=cfg.seed, threads=threads)
            try:
                learner = QLearner(cfg, thresholds=thresholds, progress=progress)
                res = learner.fit(env, evaluator, checkpoint=ckpt, resume=resume)
            finally:
                env.close()
            results.append(res)
            if progress:
                progress(
                    f"  plateau {res.plateau:.1%} after {res.search_steps:,} search steps "
                    f"({res.wall_seconds:.0f} s, {res.report()['steps_per_second']:,.0f} steps/s)"
                )
    finally:
        evaluator.close()
    best = best_of(results)
    res = results[best]
    policy = QTablePolicy(
        q=res.q,
        thresholds=thresholds,
        persist=res.config.persist,
        visits=res.visits,
        config=res.config.to_dict(),
    )
    test = PlacementSampler(scene, "visible").sample(test_episodes, seed=HELD_OUT_SEED)
    fast = run_q_fast(policy, test, config=scene, seed=HELD_OUT_SEED)
    report = {
        "path": str(out),
        "n_states": handmade.N_STATES,
        "best": {k: getattr(res.config, k) for k in ("learning_rate", "discount", "epsilon")},
        "states_visited": res.states_visited,
        "search_steps": res.search_steps,
        "plateau": res.plateau,
        "steps": res.steps,
        "wall_seconds": res.wall_seconds,
        "steps_per_second": res.report()["steps_per_second"],
        "curve": res.report()["curve"],
        "held_out": {
            "placements": "visible",
            "seed": HELD_OUT_SEED,
            "features": "exact",
            **{k: fast[k] for k in ("episodes", "successes", "success_rate", "ci95")},
            "mean_steps": fast["mean_steps"],
            "failure_causes": fast["failure_causes"],
        },
        "grid": [
            {
                "learning_rate": r.config.learning_rate,
                "discount": r.config.discount,
                "epsilon": r.config.epsilon,
                "plateau": r.plateau,
                "search_steps": r.search_steps,
                "states_visited": r.states_visited,
            }
            for r in results
        ],
    }
    policy.report = report
    policy.save(out)
    for i in range(len(configs)):  # a finished run needs no checkpoint
        out.with_name(out.stem + (f".ckpt{i}" if grid else ".ckpt") + ".npz").unlink(
            missing_ok=True
        )
    return report


def main(args: argparse.Namespace) -> int:
    """Train and print the report."""
    steps = FULL_STEPS if args.full else args.steps
    report = qlearn(
        args.out,
        _config(args, steps),
        grid=args.grid,
        resume=args.resume,
        eval_episodes=args.eval_episodes,
        test_episodes=args.test_episodes,
        threads=args.threads,
        progress=lambda line: print(line, file=sys.stderr, flush=True),
    )
    ho = report["held_out"]
    lo, hi = ho["ci95"]
    b = report["best"]
    print(
        f"best: learning rate {b['learning_rate']}, discount {b['discount']}, epsilon "
        f"{b['epsilon']}; {report['states_visited']}/{report['n_states']} states visited; "
        f"plateau {report['plateau']:.1%} after {report['search_steps']:,} search steps "
        f"({report['steps']:,} run, {report['steps_per_second']:,.0f} steps/s); held-out "
        f"(exact features): {ho['successes']}/{ho['episodes']} = {ho['success_rate']:.1%} "
        f"(95% CI {lo:.1%}-{hi:.1%}) -> {report['path']}"
    )
    if len(report["grid"]) > 1:
        for g in report["grid"]:
            print(
                f"  lr {g['learning_rate']:<5} discount {g['discount']:<6} eps {g['epsilon']:<4} "
                f"plateau {g['plateau']:6.1%}  search {g['search_steps']:>12,}  "
                f"states {g['states_visited']}"
            )
    if args.json:
        print(json.dumps(report, indent=2, default=float))
    return 0
