"""Q-learning on the hand-made states (the previous work's baseline): one setting or the grid.

Trains with batched worlds on exact features and the LEM schedule, validates on the protocol's
validation placements (``protocol.VALIDATION_SEED``), keeps the best setting, tests it on the
held-out ones and saves the greedy policy as an ``lfe-q-table`` file. The greedy policy of
every validation point is kept beside it (``OUT.snapshots/STEPS.json``, ``snapshot_dir``), so
that the curve can be measured again on other placements (Table 1's report set).
``run_qlearn`` takes ``lfe qlearn``'s settings (options left out keep ``QLearningConfig``'s
defaults; the evaluation interval defaults to a twelfth of the steps) and ``format_qlearn``
prints its report.

Not a fan-out (``docs/cluster.md``): the grid's settings run one after another in this
process, each on batched physics (many worlds stepped together by NumPy), so there are no
independent jobs for ``lfe_tools.running.execution.run_jobs`` to spread. A single training
run: to use several nodes, run several ``lfe qlearn`` commands (one setting each) on them.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from lfe_tools.rollouts.protocol import (
    HELD_OUT_EPISODES,
    HELD_OUT_SEED,
    VALIDATION_EPISODES,
    VALIDATION_SEED,
)
from lfe_vision.outputs import locks_outputs


def snapshot_dir(out: Path, setting: int | None = None) -> Path:
    """Where the greedy policies of a run's validation points go: ``OUT.snapshots[I]/``."""
    out = Path(out)
    return out.with_name(out.stem + ".snapshots" + ("" if setting is None else str(setting)))


class KeepingEvaluator:
    """A validation evaluator that also saves the greedy policy it was shown (a snapshot).

    ``learner`` is read for the point's training steps and the validation periods before it.
    """

    def __init__(self, evaluate, folder: Path, thresholds, config) -> None:
        self.evaluate, self.folder = evaluate, Path(folder)
        self.thresholds, self.config = thresholds, config
        self.learner = None

    def __call__(self, q, persist: int) -> tuple[float, int]:
        """Validate ``q`` (success, periods) and save it as the point's snapshot."""
        from lfe_vision.baselines.qpolicy import QTablePolicy

        success, periods = self.evaluate(q, persist)
        steps = int(self.learner.steps)
        point = {
            "training_steps": steps,
            "success": float(success),
            "validation_periods": int(self.learner.eval_periods) + int(periods),
        }
        self.folder.mkdir(parents=True, exist_ok=True)
        QTablePolicy(
            q=q, thresholds=self.thresholds, persist=persist, config=self.config.to_dict(),
            report={"point": point},
        ).save(self.folder / f"{steps:010d}.json")  # fmt: skip
        return success, periods


@locks_outputs(out="file")
def qlearn(
    out: Path,
    config,
    *,
    grid: bool = False,
    resume: bool = False,
    eval_episodes: int = VALIDATION_EPISODES,
    test_episodes: int = HELD_OUT_EPISODES,
    threads: int | None = None,
    progress=None,
) -> dict:
    """Train (one setting or the grid), save the best policy to ``out``, return the report."""
    from lfe_tools.training.qlearning_env import BatchQEnv, QEvaluator, run_q_fast
    from lfe_vision.baselines import handmade
    from lfe_vision.baselines.qlearning import QLearner, best_of, grid_configs
    from lfe_vision.baselines.qpolicy import QTablePolicy
    from lfe_vision.errors import ConfigError
    from sim_render import PlacementSampler, SceneConfig

    for what, n in (("eval_episodes", eval_episodes), ("test_episodes", test_episodes)):
        if n < 1:  # checked before training, which could take hours
            raise ConfigError(f"{what} must be >= 1, got {n!r}")
    scene = SceneConfig()
    thresholds = handmade.Thresholds()
    configs = grid_configs(config) if grid else [config]
    val = PlacementSampler(scene, "visible").sample(eval_episodes, seed=VALIDATION_SEED)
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
                keeping = KeepingEvaluator(
                    evaluator, snapshot_dir(out, i if grid else None), thresholds, cfg
                )
                keeping.learner = learner
                res = learner.fit(env, keeping, checkpoint=ckpt, resume=resume).result_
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
    if grid:  # the best setting's snapshots are the policy's; the others go
        import shutil

        shutil.rmtree(snapshot_dir(out), ignore_errors=True)
        for i in range(len(configs)):
            if i == best:
                snapshot_dir(out, i).rename(snapshot_dir(out))
            else:
                shutil.rmtree(snapshot_dir(out, i), ignore_errors=True)
    return report


#: Search steps of ``--full`` (the paper's previous work needed about 500M).
FULL_STEPS = 300_000_000


def qlearning_config(steps: int, seed: int = 0, **overrides):
    """``QLearningConfig`` for ``steps`` search steps; None ``overrides`` keep the defaults."""
    from lfe_vision.baselines.qlearning import QLearningConfig

    cfg = QLearningConfig(total_steps=steps, seed=seed, eval_interval=max(1, steps // 12))
    return replace(cfg, **{k: v for k, v in overrides.items() if v is not None})


def run_qlearn(
    out: Path,
    *,
    steps: int = 2_000_000,
    full: bool = False,
    seed: int = 0,
    grid: bool = False,
    resume: bool = False,
    learning_rate: float | None = None,
    discount: float | None = None,
    epsilon: float | None = None,
    persist: int | None = None,
    batch: int | None = None,
    eval_interval: int | None = None,
    eval_episodes: int = VALIDATION_EPISODES,
    test_episodes: int = HELD_OUT_EPISODES,
    threads: int | None = None,
    progress=None,
) -> dict:
    """Train (``FULL_STEPS`` if ``full``), save the greedy policy to ``out``, return the report."""
    config = qlearning_config(
        FULL_STEPS if full else steps,
        seed,
        learning_rate=learning_rate,
        discount=discount,
        epsilon=epsilon,
        persist=persist,
        batch_size=batch,
        eval_interval=eval_interval,
    )
    return qlearn(
        out,
        config,
        grid=grid,
        resume=resume,
        eval_episodes=eval_episodes,
        test_episodes=test_episodes,
        threads=threads,
        progress=progress,
    )


def format_qlearn(report: dict) -> str:
    """The summary ``lfe qlearn`` prints: the best setting, then one line per grid setting."""
    ho = report["held_out"]
    lo, hi = ho["ci95"]
    b = report["best"]
    lines = [
        f"best: learning rate {b['learning_rate']}, discount {b['discount']}, epsilon "
        f"{b['epsilon']}; {report['states_visited']}/{report['n_states']} states visited; "
        f"plateau {report['plateau']:.1%} after {report['search_steps']:,} search steps "
        f"({report['steps']:,} run, {report['steps_per_second']:,.0f} steps/s); held-out "
        f"(exact features): {ho['successes']}/{ho['episodes']} = {ho['success_rate']:.1%} "
        f"(95% CI {lo:.1%}-{hi:.1%}) -> {report['path']}"
    ]
    if len(report["grid"]) > 1:
        for g in report["grid"]:
            lines.append(
                f"  lr {g['learning_rate']:<5} discount {g['discount']:<6} eps {g['epsilon']:<4} "
                f"plateau {g['plateau']:6.1%}  search {g['search_steps']:>12,}  "
                f"states {g['states_visited']}"
            )
    return "\n".join(lines)
