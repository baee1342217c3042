"""Q-learning pieces without the simulator: SMDP update, hysteresis, schedules, search time."""

from __future__ import annotations

import numpy as np
import pytest

from lfe_vision.baselines.qlearning import (
    DEFAULT_GRID,
    QLearningConfig,
    StateTracker,
    best_of,
    grid_configs,
    search_time,
    smdp_update,
)
from lfe_vision.errors import ConfigError


def test_single_update_discounts_the_reward_by_gamma_k_minus_1():
    q = np.zeros((2, 9))
    target = smdp_update(q, 0, 3, 5, 1.0, None, learning_rate=0.5, discount=0.9)
    assert target == pytest.approx(0.9**4)
    assert q[0, 3] == pytest.approx(0.5 * 0.9**4)
    q[1] = [0.0, 0.7, 0.2, 0, 0, 0, 0, 0, 0]
    target = smdp_update(q, 0, 0, 3, 0.0, 1, learning_rate=1.0, discount=0.9)
    assert target == pytest.approx(0.9**3 * 0.7)  # bootstrap from max_a' Q(s', a')
    assert q[0, 0] == pytest.approx(0.9**3 * 0.7)


def test_chain_converges_to_the_smdp_values():
    """Chain 0 -> 1 -> 2 -> goal: action 0 advances after k_i periods (the last one scores),
    action 1 fails after one period, action 2 stays put for k periods. The known values:
    Q(i, 0) = gamma^(k_i + ... + k_2 - 1), Q(i, 1) = 0, Q(i, 2) = gamma^k * Q(i, 0)."""
    gamma, k_adv, k_stay = 0.97, (4, 7, 2), 5
    q = np.zeros((3, 9))
    rng = np.random.default_rng(0)
    for _ in range(3000):
        s, a = int(rng.integers(3)), int(rng.integers(3))
        if a == 0:
            nxt = None if s == 2 else s + 1
            smdp_update(
                q, s, 0, k_adv[s], 1.0 if s == 2 else 0.0, nxt, learning_rate=0.3, discount=gamma
            )
        elif a == 1:
            smdp_update(q, s, 1, 1, 0.0, None, learning_rate=0.3, discount=gamma)
        else:
            smdp_update(q, s, 2, k_stay, 0.0, s, learning_rate=0.3, discount=gamma)
    v = [gamma ** (sum(k_adv[i:]) - 1) for i in range(3)]
    np.testing.assert_allclose(q[:, 0], v, rtol=1e-6)
    np.testing.assert_allclose(q[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(q[:, 2], np.array(v) * gamma**k_stay, rtol=1e-6)


def test_state_tracker_accepts_a_change_after_persist_periods():
    tr = StateTracker(1, persist=3)
    seq = [5, 5, 7, 5, 7, 7, 7, 7, 9, 7]
    got = [tr.update(np.array([s])) for s in seq]
    assert [int(c[0]) for c, _ in got] == [5, 5, 5, 5, 5, 5, 7, 7, 7, 7]
    assert [bool(ch[0]) for _, ch in got] == [1, 0, 0, 0, 0, 0, 1, 0, 0, 0]
    tr1 = StateTracker(1, persist=1)
    assert [int(tr1.update(np.array([s]))[0][0]) for s in seq] == seq


def test_state_tracker_is_per_world_and_resets_rows():
    tr = StateTracker(2, persist=2)
    tr.update(np.array([1, 2]))
    cur, ch = tr.update(np.array([3, 2]))
    assert cur.tolist() == [1, 2] and ch.tolist() == [False, False]
    tr.reset(np.array([1]))
    cur, ch = tr.update(np.array([3, 4]))
    assert cur.tolist() == [3, 4] and ch.tolist() == [True, True]


def test_search_time_is_the_first_evaluation_near_the_plateau():
    curve = [(100, 0.1), (200, 0.5), (300, 0.695), (400, 0.69), (500, 0.71)]
    plateau, steps = search_time(curve, window=3, tolerance=0.01)
    assert plateau == pytest.approx((0.695 + 0.69 + 0.71) / 3)
    assert steps == 300
    assert search_time(curve, window=3, tolerance=0.0)[1] == 500  # only 0.71 >= 0.698
    assert search_time([(100, 0.4)], window=3, tolerance=0.01) == (0.4, 100)


def test_schedules():
    cfg = QLearningConfig(
        epsilon=0.3,
        epsilon_end=0.1,
        epsilon_decay=0.5,
        total_steps=1000,
        lem_stages=((0.0, 0.0, 0.2), (0.5, 0.0, 1.0)),
    )
    assert cfg.epsilon_at(0) == pytest.approx(0.3)
    assert cfg.epsilon_at(250) == pytest.approx(0.2)
    assert cfg.epsilon_at(900) == pytest.approx(0.1)
    assert [cfg.stage_at(s) for s in (0, 499, 500, 1000)] == [0, 0, 1, 1]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"discount": 1.5}, "discount"),
        ({"epsilon": 0.1, "epsilon_end": 0.2}, "epsilon_end"),
        ({"persist": 0}, "persist"),
        ({"batch_size": 2.5}, "batch_size"),
        ({"lem_stages": ((0.1, 0.0, 0.5),)}, "lem_stages"),
        ({"lem_stages": ((0.0, 0.6, 0.5),)}, "lem_stages"),
    ],
)
def test_bad_config_is_named(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        QLearningConfig(**kwargs)


def test_config_round_trip_and_grid():
    cfg = QLearningConfig(seed=4, lem_stages=((0.0, 0.0, 0.3), (0.2, 0.1, 1.0)))
    assert QLearningConfig.from_dict(cfg.to_dict()) == cfg
    grid = grid_configs(cfg)
    n = int(np.prod([len(v) for v in DEFAULT_GRID.values()]))
    assert len(grid) == n == len({(c.learning_rate, c.discount, c.epsilon) for c in grid})
    assert all(c.seed == 4 for c in grid)


def test_best_of_prefers_plateau_then_fewer_steps():
    class R:
        def __init__(self, plateau, search_steps):
            self.plateau, self.search_steps = plateau, search_steps

    assert best_of([R(0.5, 10), R(0.7, 900), R(0.7, 300), R(0.6, 1)]) == 2
