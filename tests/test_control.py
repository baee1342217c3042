"""The decision rule: hysteresis, progress to lower levels, holding, the map's own defaults in
no state, and the hand-written rules (ablations)."""

import numpy as np

from lfe_vision.actions import Action
from lfe_vision.control import REASON_FALLBACK, REASON_HOLD, MapPolicy, PolicyConfig
from lfe_vision.features import Side
from lfe_vision.states.statemap import State, StateMap
from lfe_vision.states.transform import inverse_transform

COV = np.eye(5) * 0.05


def z(*v):
    return inverse_transform(np.array([v], dtype=float))


def two_turns():
    """Two overlapping level-2 turn states and one level-1 forward state."""
    left = State(np.array([0, -0.3, 0, 0, 0.0]), COV, int(Action.SF), 2, 7.0)
    right = State(np.array([0, 0.3, 0, 0, 0.0]), COV, int(Action.FS), 2, 7.0)
    fwd = State(np.array([0.6, 0, 0, 0, 0.0]), COV, int(Action.FF), 1, 7.0)
    return StateMap([left, right, fwd])


def run(policy, vectors, ball_side=Side.LEFT, goal_side=Side.LEFT):
    out = []
    for v in vectors:
        a, info = policy.act(v, np.array([int(ball_side)]), np.array([int(goal_side)]))
        out.append((int(a[0]), int(info["state"][0]), int(info["reason"][0])))
    return out


def test_hysteresis_prevents_chattering_between_same_level_states():
    smap = two_turns()
    path = [z(0, -0.3, 0, 0, 0), z(0, 0.05, 0, 0, 0), z(0, -0.05, 0, 0, 0), z(0, 0.05, 0, 0, 0)]
    with_h = run(MapPolicy(smap, PolicyConfig(hysteresis=True)), path)
    without = run(MapPolicy(smap, PolicyConfig(hysteresis=False)), path)
    assert [s for _, s, _ in with_h] == [0, 0, 0, 0]  # stays in the left turn while inside it
    assert [s for _, s, _ in without] == [0, 1, 0, 1]  # chatters on the smallest Delta


def test_progress_to_a_lower_level_is_always_taken():
    smap = two_turns()
    pol = MapPolicy(smap)
    out = run(pol, [z(0, -0.3, 0, 0, 0), z(0.3, -0.2, 0, 0, 0)])  # inside both left and forward
    assert out[1][1] == 2 and out[1][0] == int(Action.FF)


def test_unknown_holds_then_the_rule_ablation_spins_towards_the_ball():
    smap = two_turns()
    pol = MapPolicy(smap, PolicyConfig(hold_unknown=2, fallback_hold=3, fallback="line_up"))
    lost = np.full((1, 5), np.nan)
    out = run(pol, [z(0, -0.3, 0, 0, 0), lost, lost, lost, lost], ball_side=Side.RIGHT)
    assert [r for _, _, r in out[1:3]] == [REASON_HOLD, REASON_HOLD]
    assert out[1][0] == int(Action.SF)  # the held action
    assert out[3][2] == REASON_FALLBACK and out[3][0] == int(Action.FB)  # spin right, to the ball


def test_vectorised_policy_equals_one_robot_at_a_time():
    smap = two_turns()
    rng = np.random.default_rng(0)
    seq = inverse_transform(rng.normal(0, 0.4, (30, 4, 5)))
    seq[rng.random((30, 4)) < 0.2] = np.nan
    sides = rng.choice([-1, 1], size=(30, 4))
    batch = MapPolicy(smap)
    batch.reset(4)
    got = np.array([batch.act(seq[t], sides[t], -sides[t])[0] for t in range(30)])
    for i in range(4):
        single = MapPolicy(smap)
        single.reset(1)
        want = [
            single.act(seq[t, i : i + 1], sides[t, i : i + 1], -sides[t, i : i + 1])[0][0]
            for t in range(30)
        ]
        np.testing.assert_array_equal(got[:, i], want)


def _both_visible(ball_pos: float, goal_pos: float) -> np.ndarray:
    """Raw features with ball and goal in view (sizes 30 px and 120 px)."""
    return np.array([[30.0, ball_pos, 120.0, goal_pos, 0.0]])


def test_line_up_fallback_arcs_away_from_the_goals_side_of_the_ball():
    from lfe_vision.control import fallback_actions

    left, right = np.array([int(Side.LEFT)]), np.array([int(Side.RIGHT)])
    # Goal left of the ball in the image -> forward-right; right of it -> forward-left,
    # wherever the ball is in the image.
    for ball in (-100.0, 0.0, 100.0):
        assert fallback_actions(_both_visible(ball, ball - 40), left, left)[0] == Action.FS
        assert fallback_actions(_both_visible(ball, ball + 40), left, left)[0] == Action.SF
    # The former rule follows the ball's side instead.
    old = "arc_to_ball"
    assert fallback_actions(_both_visible(100.0, 0.0), left, left, old)[0] == Action.FS
    assert fallback_actions(_both_visible(-100.0, 0.0), left, left, old)[0] == Action.SF
    # Nothing changes for lost objects: spin towards the last-seen side.
    lost_ball = np.array([[np.nan, np.nan, 120.0, 0.0, 0.0]])
    assert fallback_actions(lost_ball, right, left)[0] == Action.FB


def test_both_visible_in_no_state_uses_the_configured_fallback():
    smap = two_turns()
    view = _both_visible(200.0, 260.0)  # ball far right, the goal further right: no state
    for rule, want in (("line_up", Action.SF), ("arc_to_ball", Action.FS)):
        pol = MapPolicy(smap, PolicyConfig(fallback=rule, hold_unknown=0))
        ((a, s, r),) = run(pol, [view])
        assert s == -1 and r == REASON_FALLBACK and a == int(want), rule


def test_unknown_fallback_rule_is_named():
    import pytest

    from lfe_vision.errors import ConfigError

    with pytest.raises(ConfigError, match="fallback must be one of"):
        PolicyConfig(fallback="nearest")


def test_the_default_in_no_state_comes_from_the_map_and_never_from_a_rule():
    """No rule: hold the action, then the nearest state of the same key; never 'fallback'."""
    smap = two_turns()
    pol = MapPolicy(smap, PolicyConfig(hold_unknown=2))
    assert not pol.config.uses_rule
    far_left = z(0, -1.5, 0, 0, 0)  # outside every ellipsoid, nearest to the left turn
    out = run(pol, [z(0.6, 0, 0, 0, 0), far_left, far_left, far_left, far_left])
    assert out[0][:2] == (int(Action.FF), 2)
    assert [r for _, _, r in out[1:]] == [REASON_HOLD] * 4
    assert [a for a, _, _ in out[1:3]] == [int(Action.FF)] * 2  # the held action
    assert [a for a, _, _ in out[3:]] == [int(Action.SF)] * 2  # then the nearest state's
    # The first period of an episode in no state: the nearest state at once.
    pol.reset(1)
    ((a, s, r),) = run(pol, [z(0, 1.5, 0, 0, 0)])
    assert (a, s, r) == (int(Action.FS), -1, REASON_HOLD)
    # A view whose key has no state at all: the action stays; at a start, the first state's.
    lost = np.full((1, 5), np.nan)
    pol.reset(1)
    ((a, s, r),) = run(pol, [lost])
    assert (a, s, r) == (int(Action.FF), -1, REASON_HOLD)  # level 1's action


def test_partial_view_states_match_only_their_own_key():
    """A ball-only state with 'goal last seen left' acts on such views and no others."""
    from lfe_vision.states.views import parse_key

    key = parse_key("ball/goal=left")
    ball_only = State(
        np.array([np.log(40.0), 0.0]), np.eye(2) * 0.05, int(Action.BF), 3, 4.0, key=key
    )
    smap = StateMap([*two_turns().states, ball_only])
    view = np.array([[40.0, 0.0, np.nan, np.nan, np.nan]])
    pol = MapPolicy(smap, PolicyConfig(hold_unknown=0))
    ((a, s, r),) = run(pol, [view], goal_side=Side.LEFT)
    assert (a, s) == (int(Action.BF), 3)
    pol.reset(1)
    ((a, s, r),) = run(pol, [view], goal_side=Side.RIGHT)  # another key: in no state
    assert s == -1 and r == REASON_HOLD


def test_unknown_side_means_right_in_the_fallback_and_the_hand_made_states():
    """``Side.UNKNOWN`` has one meaning: it counts as right (``features.is_right``)."""
    from lfe_vision.baselines.handmade import Thresholds, classify
    from lfe_vision.control import fallback_actions

    hidden = np.full((3, 5), np.nan)
    sides = np.array([int(Side.LEFT), int(Side.UNKNOWN), int(Side.RIGHT)])
    for rule in ("line_up", "arc_to_ball"):
        acts = fallback_actions(hidden, sides, sides, rule)
        assert acts[1] == acts[2] == int(Action.FB) and acts[0] == int(Action.BF)
        ball_only = np.tile([40.0, 10.0, np.nan, np.nan, np.nan], (3, 1))
        acts = fallback_actions(ball_only, sides, sides, rule)
        assert acts[1] == acts[2] == int(Action.FB) and acts[0] == int(Action.BF)
    states = classify(hidden, sides, sides, Thresholds())
    assert states[1] == states[2] != states[0]


def _goal_spins(left_key: str, right_key: str) -> StateMap:
    """Goal-only states at either side of the image, spinning each way, and a forward state."""
    from lfe_vision.states.views import parse_key

    cov = np.eye(3) * 0.002
    z_goal = [np.log(40.0), 0.0, 0.0]
    left = State(
        np.array(z_goal) + [0, -0.3, 0], cov, int(Action.BF), 3, 1.0, key=parse_key(left_key)
    )
    right = State(
        np.array(z_goal) + [0, 0.3, 0], cov, int(Action.FB), 3, 1.0, key=parse_key(right_key)
    )
    fwd = State(np.array([0.6, 0, 0, 0, 0.0]), COV, int(Action.FF), 1, 7.0)
    return StateMap([left, right, fwd])


def test_hold_nearest_unseen_holds_a_borrowed_action_until_the_view_key_changes():
    """The ball never seen, the goal wobbling about the image centre in no state: the nearest
    state (of either side's key) flips every period and so does the action, a rocking that
    keeps the goal in view; with ``hold_nearest_unseen`` the first nearest action is held until
    the ball comes into view, and taken afresh after. Where the ball's side is known the
    option changes nothing."""
    goal = [np.array([[np.nan, np.nan, 40.0, p, 0.0]]) for p in (-8.0, 8.0, -8.0, 8.0)]
    both = np.array([[80.0, 0.0, 40.0, 0.0, 0.0]])
    path = [*goal, both, goal[1], goal[0]]
    bf, fb = int(Action.BF), int(Action.FB)

    def actions(smap, hold, side):
        cfg = PolicyConfig(hold_unknown=0, hold_nearest_unseen=hold)
        out = run(MapPolicy(smap, cfg), path, ball_side=side)
        assert all(s == -1 and r == REASON_HOLD for _, s, r in out)  # in no state throughout
        return [a for a, _, _ in out]

    sides = _goal_spins("goal/ball=left", "goal/ball=right")
    assert actions(sides, False, Side.UNKNOWN)[:4] == [bf, fb, bf, fb]  # nearest every period
    held = actions(sides, True, Side.UNKNOWN)
    assert held[:4] == [bf, bf, bf, bf]  # the first nearest, held
    assert held[4] == int(Action.FF)  # the ball in view: another key, its own nearest
    # Out of view again, now seen (on the left, where it was): that key's own state, no hold.
    known = _goal_spins("goal/ball=left", "goal/ball=left")
    assert actions(known, True, Side.LEFT)[:4] == actions(known, False, Side.LEFT)[:4]
    assert actions(known, True, Side.LEFT)[:4] == [bf, fb, bf, fb]


def test_hold_nearest_unseen_must_be_a_bool():
    import pytest

    from lfe_vision.errors import ConfigError

    with pytest.raises(ConfigError, match="hold_nearest_unseen"):
        PolicyConfig(hold_nearest_unseen="yes")
