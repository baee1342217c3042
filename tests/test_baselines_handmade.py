"""The hand-made discretisation of the previous work: 319 states, thresholds, names."""

from __future__ import annotations

import numpy as np
import pytest

from lfe_vision.baselines import handmade
from lfe_vision.baselines.handmade import Thresholds, classify, name
from lfe_vision.errors import ConfigError, FeatureError
from lfe_vision.features import Side

NAN = float("nan")
L, U, R = int(Side.LEFT), int(Side.UNKNOWN), int(Side.RIGHT)


def one(x, ball_side=U, goal_side=U, th=None):
    return int(classify(np.array([x], dtype=float), [ball_side], [goal_side], th)[0])


@pytest.mark.parametrize(
    ("vector", "expected"),
    [
        # ball centre/near (pos 1, size 2 -> 5), goal centre/large/front (9 + 6 + 1 = 16)
        ([200.0, 0.0, 70.0, 0.0, 0.0], 27 * 5 + 16),
        # ball left/far (0), goal right/small/o- (18 + 0 + 0)
        ([50.0, -100.0, 20.0, 150.0, -0.5], 18),
        # ball right/middle (7), goal left/middle/o+ (0 + 3 + 2)
        ([120.0, 100.0, 40.0, -120.0, 0.9], 27 * 7 + 5),
        # on the edges: |u| = 64 is centre, size 90 is middle, 180 near; |x5| = 0.25 front
        ([90.0, 64.0, 35.0, -85.0, 0.25], 27 * 4 + 9 + 3 + 1),
        ([180.0, -64.0, 60.0, 85.0, -0.25], 27 * 5 + 9 + 6 + 1),
        # just past the edges
        ([89.9, 64.1, 34.9, -85.1, 0.2501], 27 * 6 + 0 + 0 + 2),
    ],
)
def test_hand_computed_visible_states(vector, expected):
    assert one(vector) == expected


def test_lost_states_use_last_seen_sides():
    goal_only = [NAN, NAN, 70.0, 0.0, 0.0]  # goal C/large/front = 16
    assert one(goal_only, ball_side=L) == 243 + 16
    assert one(goal_only, ball_side=R) == 243 + 27 + 16
    assert one(goal_only, ball_side=U) == 243 + 27 + 16  # never seen counts as right
    ball_only = [200.0, 0.0, NAN, NAN, NAN]  # ball C/near = 5
    assert one(ball_only, goal_side=L) == 297 + 5
    assert one(ball_only, goal_side=R) == 297 + 9 + 5
    nothing = [NAN] * 5
    assert [one(nothing, b, g) for b, g in ((L, L), (L, R), (R, L), (R, R))] == [
        315,
        316,
        317,
        318,
    ]
    # sides of visible objects do not matter
    assert one([200.0, 0.0, 70.0, 0.0, 0.0], L, L) == one([200.0, 0.0, 70.0, 0.0, 0.0], R, R)


# Representative values of each bin: (left/far/small/o-, centre/middle/front, right/near/o+).
BALL_POS, BALL_SIZE = (-150.0, 0.0, 150.0), (50.0, 130.0, 220.0)
GOAL_POS, GOAL_SIZE, ORIENT = (-150.0, 0.0, 150.0), (25.0, 45.0, 100.0), (-0.6, 0.0, 0.6)


def construct(state: int) -> tuple[list[float], int, int]:
    """A feature vector and sides for ``state``, built from the documented id layout."""

    def ball(b):
        return [BALL_SIZE[b % 3], BALL_POS[b // 3]]

    def goal(g):
        return [GOAL_SIZE[(g // 3) % 3], GOAL_POS[g // 9], ORIENT[g % 3]]

    side = (L, R)
    if state < 243:
        return ball(state // 27) + goal(state % 27), U, U
    if state < 297:
        k = state - 243
        return [NAN, NAN] + goal(k % 27), side[k // 27], U
    if state < 315:
        k = state - 297
        return ball(k % 9) + [NAN] * 3, U, side[k // 9]
    k = state - 315
    return [NAN] * 5, side[k // 2], side[k % 2]


def test_every_state_is_reachable_by_construction():
    rows = [construct(s) for s in range(handmade.N_STATES)]
    x = np.array([r[0] for r in rows])
    ids = classify(x, np.array([r[1] for r in rows]), np.array([r[2] for r in rows]))
    np.testing.assert_array_equal(ids, np.arange(319))
    assert handmade.N_STATES == 319 == 243 + 54 + 18 + 4


def plain_classify(x, ball_side, goal_side, th: Thresholds) -> int:
    """An independent per-vector version, written from the paper's description."""

    def three(v, lo, hi):
        return 0 if v < lo else (1 if v < hi else 2)

    def sym(v, t):
        return 0 if v < -t else (2 if v > t else 1)

    ball_vis = not (np.isnan(x[0]) or np.isnan(x[1]))
    goal_vis = not any(np.isnan(x[2:]))
    b = 3 * sym(x[1], th.ball_pos) + three(x[0], *th.ball_size) if ball_vis else None
    g = (
        9 * sym(x[3], th.goal_pos) + 3 * three(x[2], *th.goal_size) + sym(x[4], th.goal_orient)
        if goal_vis
        else None
    )
    bs = 0 if ball_side == L else 1
    gs = 0 if goal_side == L else 1
    if ball_vis and goal_vis:
        return 27 * b + g
    if goal_vis:
        return 243 + 27 * bs + g
    if ball_vis:
        return 297 + 9 * gs + b
    return 315 + 2 * bs + gs


@pytest.mark.parametrize("th", [Thresholds(), Thresholds(ball_pos=30.0, goal_size=(20.0, 90.0))])
def test_vectorised_equals_plain_loop(th):
    rng = np.random.default_rng(3)
    n = 2000
    x = np.column_stack(
        [
            rng.uniform(0, 280, n),
            rng.uniform(-280, 280, n),
            rng.uniform(0, 260, n),
            rng.uniform(-256, 256, n),
            rng.uniform(-1, 1, n),
        ]
    )
    x[rng.random(n) < 0.3, 0:2] = NAN
    x[rng.random(n) < 0.3, 2:5] = NAN
    bs = rng.choice([L, U, R], n)
    gs = rng.choice([L, U, R], n)
    got = classify(x, bs, gs, th)
    want = [plain_classify(x[i], bs[i], gs[i], th) for i in range(n)]
    np.testing.assert_array_equal(got, want)


def test_names_are_distinct_and_readable():
    names = [name(s) for s in range(319)]
    assert len(set(names)) == 319
    assert name(27 * 5 + 16) == "ball C/near, goal C/large/o0"
    assert name(243) == "ball lost left, goal L/small/o-"
    assert name(318) == "ball lost right, goal lost right"
    with pytest.raises(ConfigError, match="0..318"):
        name(319)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"ball_pos": -1.0}, "ball_pos"),
        ({"goal_pos": float("nan")}, "goal_pos"),
        ({"goal_orient": 1.0}, "goal_orient"),
        ({"ball_size": (180.0, 90.0)}, "ball_size"),
        ({"goal_size": (0.0, 60.0)}, "goal_size"),
        ({"goal_size": (35.0,)}, "goal_size"),
    ],
)
def test_bad_thresholds_are_named(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        Thresholds(**kwargs)


def test_thresholds_round_trip_and_unknown_field():
    th = Thresholds(ball_pos=50.0, goal_size=(30.0, 70.0))
    assert Thresholds.from_dict(th.to_dict()) == th
    with pytest.raises(ConfigError, match=r"unknown Thresholds key\(s\) \['bogus'\]; known: \["):
        Thresholds.from_dict({"ball_pos": 50.0, "bogus": 1})


def test_bad_shape_is_rejected():
    with pytest.raises(FeatureError, match=r"\(n, 5\)"):
        classify(np.zeros((3, 4)), [0, 0, 0], [0, 0, 0])
