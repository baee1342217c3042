"""Q-learning on BatchSim at tiny scale: per-world reset, determinism, learning, resume."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from lfe_tools.training.qlearning_env import BatchQEnv, QEvaluator, run_q_fast
from lfe_vision.baselines.qlearning import QLearner, QLearningConfig
from lfe_vision.baselines.qpolicy import QTablePolicy
from lfe_vision.errors import ConfigError
from sim_render import PlacementSampler
from sim_render.batch import BatchSim

EASY = ((0.0, 0.0, 0.1),)


@pytest.fixture(scope="module")
def tiny(config):
    # Short episodes keep the test fast; the step limit is a truncation for the learner.
    return replace(config, max_steps=120)


def test_reset_worlds_equals_a_fresh_reset(config):
    places = PlacementSampler(config, "visible").sample(4, seed=8)
    with BatchSim(config, threads=1) as sim, BatchSim(config, threads=1) as fresh:
        sim.reset(places[:3], seeds=[1, 2, 3])
        for _ in range(5):
            sim.step(np.array([0, 2, 6]))
        sim.reset_worlds([1], [places[3]], [9])
        fresh.reset([places[3]], seeds=[9])
        np.testing.assert_array_equal(sim.states[1], fresh.states[0])
        assert sim.steps.tolist() == [5, 0, 5]
        for a in (0, 1, 3, 0):
            sim.step(np.array([a, a, a]))
            fresh.step(np.array([a]))
        np.testing.assert_array_equal(sim.states[1], fresh.states[0])


def test_batch_snapshot_restores_exactly(config):
    noisy = replace(config, wheel_speed_noise=0.1, command_drop_prob=0.1)
    places = PlacementSampler(noisy, "visible").sample(3, seed=2)
    with BatchSim(noisy, threads=1) as sim:
        sim.reset(places, seeds=[4, 5, 6])
        sim.step(np.array([0, 1, 2]))
        snap = sim.get_state()
        for _ in range(6):
            sim.step(np.array([0, 3, 6]))
        after = sim.states.copy()
        sim.set_state(snap)
        for _ in range(6):
            sim.step(np.array([0, 3, 6]))
        np.testing.assert_array_equal(sim.states, after)


def train(cfg, scene, evaluate, **kw):
    env = BatchQEnv(cfg.batch_size, scene, seed=cfg.seed, threads=1, pool_size=64)
    try:
        return QLearner(cfg, **kw).fit(env, evaluate).result_
    finally:
        env.close()


@pytest.mark.slow
def test_training_is_deterministic_and_beats_a_random_policy(tiny):
    cfg = QLearningConfig(
        batch_size=16,
        total_steps=6_000,
        eval_interval=3_000,
        lem_stages=EASY,
        seed=3,
        epsilon=0.3,
        learning_rate=0.2,
    )
    easy = PlacementSampler(tiny, "visible", difficulty=(0.0, 0.1)).sample(24, seed=99)
    evaluate = QEvaluator(easy, tiny, threads=1)
    try:
        a = train(cfg, tiny, evaluate)
        b = train(cfg, tiny, evaluate)
        np.testing.assert_array_equal(a.q, b.q)
        assert a.curve == b.curve and a.steps == b.steps >= cfg.total_steps
        assert a.scored > 0 and a.states_visited > 1
        # Greedy ties go to FF, which alone scores from easy starts; so that the comparison
        # measures what was learned, untrained entries break ties at random here (1e-9 noise,
        # far below any learned value), and the yardstick is a random table.
        rng = np.random.default_rng(0)
        random_rate = np.mean([evaluate(rng.random(a.q.shape), cfg.persist)[0] for _ in range(2)])
        trained_rate = np.mean(
            [evaluate(a.q + 1e-9 * rng.random(a.q.shape), cfg.persist)[0] for _ in range(2)]
        )
        assert trained_rate >= random_rate + 0.4, (trained_rate, random_rate)
    finally:
        evaluate.close()


def test_interrupted_run_resumes_to_the_same_result(tiny, tmp_path):
    cfg = QLearningConfig(
        batch_size=8, total_steps=3_000, eval_interval=1_000, lem_stages=EASY, seed=1
    )
    places = PlacementSampler(tiny, "visible", difficulty=(0.0, 0.1)).sample(6, seed=5)
    evaluate = QEvaluator(places, tiny, threads=1)
    ckpt = tmp_path / "q.ckpt.npz"
    try:
        whole = train(cfg, tiny, evaluate)

        calls = []

        def interrupting(q, persist):
            calls.append(1)
            if len(calls) == 2:
                raise KeyboardInterrupt
            return evaluate(q, persist)

        env = BatchQEnv(cfg.batch_size, tiny, seed=cfg.seed, threads=1, pool_size=64)
        with pytest.raises(KeyboardInterrupt):
            QLearner(cfg).fit(env, interrupting, checkpoint=ckpt)
        env.close()
        assert ckpt.exists()
        env = BatchQEnv(cfg.batch_size, tiny, seed=cfg.seed, threads=1, pool_size=64)
        resumed = QLearner(cfg).fit(env, evaluate, checkpoint=ckpt, resume=True).result_
        env.close()
        np.testing.assert_array_equal(resumed.q, whole.q)
        np.testing.assert_array_equal(resumed.visits, whole.visits)
        assert resumed.curve == whole.curve
        assert (resumed.episodes, resumed.scored) == (whole.episodes, whole.scored)
        # Other settings cannot resume this checkpoint.
        env = BatchQEnv(cfg.batch_size, tiny, seed=cfg.seed, threads=1, pool_size=64)
        with pytest.raises(ConfigError, match="other settings"):
            QLearner(replace(cfg, learning_rate=0.3)).fit(
                env, evaluate, checkpoint=ckpt, resume=True
            )
        env.close()
    finally:
        evaluate.close()


def test_fast_evaluation_of_always_forward_matches_the_zero_table(tiny):
    # A table of zeros is greedy FF everywhere (ties go to the lowest id): the same episodes
    # as a table that prefers FF in every state.
    places = PlacementSampler(tiny, "visible").sample(8, seed=12)
    zero = run_q_fast(QTablePolicy(q=np.zeros((319, 9))), places, config=tiny, seed=1)
    ff = np.zeros((319, 9))
    ff[:, 0] = 1.0
    forced = run_q_fast(QTablePolicy(q=ff), places, config=tiny, seed=1)
    np.testing.assert_array_equal(zero["outcome"], forced["outcome"])
    np.testing.assert_array_equal(zero["steps"], forced["steps"])
    assert zero["episodes"] == 8
