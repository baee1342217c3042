"""Partial-view states: keys, constructed trials for each view kind, and the search-step count."""

import numpy as np
import pytest
from conftest import count_stepped

from lfe_vision.actions import N_ACTIONS, Action
from lfe_vision.control import MapPolicy, PolicyConfig, map_policy_config
from lfe_vision.errors import StateMapError
from lfe_vision.features import Side
from lfe_vision.policies import controller_from_dict
from lfe_vision.states import runner as proto
from lfe_vision.states.builder import StateSpaceBuilder
from lfe_vision.states.statemap import State, StateMap
from lfe_vision.states.views import KEY_NAMES, N_KEYS, key_name, keys_of, parse_key, views_of

L, U, R = int(Side.LEFT), int(Side.UNKNOWN), int(Side.RIGHT)
NAN = np.nan


def test_every_key_has_a_name_that_parses_back():
    assert len(set(KEY_NAMES)) == N_KEYS == 16
    for k in range(N_KEYS):
        assert parse_key(key_name(k)) == k
    with pytest.raises(StateMapError, match="unknown state key"):
        parse_key("ball/goal=up")


def test_keys_follow_visibility_and_the_hidden_objects_sides():
    x = np.array(
        [
            [30, 5, 100, 0, 0],  # both
            [30, 5, NAN, NAN, NAN],  # ball only
            [NAN, NAN, 100, 0, 0],  # goal only
            [NAN, NAN, NAN, NAN, NAN],  # neither
        ],
        dtype=float,
    )
    np.testing.assert_array_equal(views_of(x), [0, 1, 2, 3])
    keys = keys_of(x, np.array([R, R, L, L]), np.array([L, L, R, R]))
    assert [KEY_NAMES[k] for k in keys] == [
        "both",
        "ball/goal=left",
        "goal/ball=left",
        "none/ball=left,goal=right",
    ]
    # The side of a visible object never matters.
    assert keys_of(x[:2], np.array([L, R]), np.array([L, L]))[1] == keys[1]


# -- constructed trials -------------------------------------------------------------------------
#: One cluster of views per key: (key name, centre of the visible columns, winning action).
CLUSTERS = [
    ("ball/goal=left", {0: 40.0, 1: -60.0}, Action.BF),
    ("goal/ball=right", {2: 90.0, 3: 120.0, 4: 0.1}, Action.FB),
    ("none/ball=left,goal=left", {}, Action.BF),
]


class _ConstructedRunner:
    """A trial runner that plays back made-up trials (no simulator)."""

    policy_config = PolicyConfig()

    def __init__(self, per_cluster=12, rows=6, seed=0):
        self.per_cluster, self.rows, self.seed = per_cluster, rows, seed

    def starts(self, n, *, seed, difficulty, kind):
        return list(range(n))

    def start_vectors(self, starts):
        return np.full((len(starts), 5), NAN)

    def start_sides(self, starts):
        return np.zeros(len(starts), int), np.zeros(len(starts), int)

    def closed_loop(self, starts, target, *, seed):
        raise AssertionError("coverage='states' runs no episodes")

    def run(self, starts, actions, *, target, verify, max_steps, seed, partial):
        rng = np.random.default_rng(self.seed)
        n = len(starts)
        cluster = (np.arange(n) // N_ACTIONS) % len(CLUSTERS)
        outcome = np.full(n, proto.FAILED)
        vec, bs, gs, offsets = [], [], [], [0]
        for i in range(n):
            name, centre, win = CLUSTERS[cluster[i]]
            if actions[i] == int(win):
                outcome[i] = proto.OK
            key = parse_key(name)
            for _ in range(self.rows):
                v = np.full(5, NAN)
                for col, c in centre.items():
                    v[col] = c * (1 + 0.05 * rng.normal()) if col != 4 else c + 0.02 * rng.normal()
                vec.append(v)
                b, g = _sides_of(key)
                bs.append(b)
                gs.append(g)
            offsets.append(len(vec))
        steps = np.full(n, self.rows)
        return proto.TrialResults(
            np.asarray(actions), outcome, steps, np.zeros(n, int), np.array(offsets),
            np.array(vec), np.array(bs), np.array(gs),
        )  # fmt: skip


def _sides_of(key):
    name = KEY_NAMES[key]
    side = {"left": L, "right": R, "unknown": U}
    b = g = U
    for part in name.split("/")[1].split(","):
        obj, val = part.split("=")
        if obj == "ball":
            b = side[val]
        else:
            g = side[val]
    return b, g


def test_a_partial_view_state_is_learned_for_each_view_kind():
    runner = _ConstructedRunner()
    b = StateSpaceBuilder(
        starts_per_level=3 * 12,
        max_levels=1,
        coverage="states",
        min_points=20,
        min_trials=5,
        coverage_samples=5,
    ).fit(runner)
    smap = b.state_map_
    got = {KEY_NAMES[s.key]: Action(s.action) for s in smap.states}
    assert got == {name: win for name, _, win in CLUSTERS}
    for s in smap.states:
        assert (
            len(s.mean)
            == len(s.dims)
            == {"ball": 2, "goal": 3, "none": 0}[KEY_NAMES[s.key].split("/")[0]]
        )
        assert s.stats["precision"] >= b.partial_precision
    # Each state takes views of its key only, and the map saves and loads them exactly.
    again = StateMap.from_dict(smap.to_dict())
    view = np.array([[40.0, -60.0, NAN, NAN, NAN]])
    assert again.classify(view, ball_side=np.array([U]), goal_side=np.array([L]))[0] >= 0
    assert again.classify(view, ball_side=np.array([U]), goal_side=np.array([R]))[0] == -1
    assert [st.key for st in again.states] == [st.key for st in smap.states]
    # A cluster whose action does not win is no state: every action fails from it.
    runner_none = _ConstructedRunner()
    runner_none.run = lambda *a, **k: _all_fail(_ConstructedRunner().run(*a, **k))
    empty = StateSpaceBuilder(
        starts_per_level=36, max_levels=1, coverage="states", min_points=20, coverage_samples=5
    ).fit(runner_none)
    assert len(empty.state_map_) == 0


def _all_fail(res):
    return proto.TrialResults(
        res.actions, np.full(len(res), proto.FAILED), res.steps, res.verify_steps, res.offsets,
        res.vectors, res.ball_side, res.goal_side,
    )  # fmt: skip


# -- accounting and the recorded policy config --------------------------------------------------
@pytest.mark.slow
def test_search_steps_equal_a_recount_of_every_period_stepped():
    """Trials, verification and coverage checks: every world-period the simulator stepped."""
    from lfe_tools.rollouts.runners import FastTrialRunner

    runner = FastTrialRunner()
    stepped = count_stepped(runner)
    try:
        b = StateSpaceBuilder(
            starts_per_level=12,
            max_levels=3,
            min_points=10,
            min_trials=2,
            coverage_samples=20,
            coverage_target=1.0,
            difficulty_schedule=(("visible", 0, 0.4), ("visible", 0, 1), ("turned", 0, 0.5)),
        ).fit(runner)
    finally:
        runner.close()
    assert b.coverage_steps_ > 0  # the closed-loop checks ran and are inside the count
    assert b.search_steps_ == sum(stepped) == sum(r.search_steps for r in b.report_)


def test_a_map_replays_with_the_policy_config_it_was_built_with(tmp_path):
    from lfe_tools.rollouts.runners import FastTrialRunner

    cfg = PolicyConfig(hold_unknown=7)
    runner = FastTrialRunner(policy=cfg)
    try:
        b = StateSpaceBuilder(starts_per_level=12, max_levels=1, coverage_samples=10).fit(runner)
    finally:
        runner.close()
    path = b.state_map_.save(tmp_path / "m.json")
    loaded = StateMap.load(path)
    assert loaded.metadata["policy_config"] == cfg.to_dict()
    assert MapPolicy(loaded).config == cfg
    assert map_policy_config(loaded.metadata) == (cfg, "map")
    ctl = controller_from_dict(loaded.to_dict(), perception=None)
    assert ctl.policy.config == cfg
    # The caller may override it, and is told so.
    over, source = map_policy_config(loaded.metadata, {"fallback": "line_up"})
    assert over.fallback == "line_up" and source == "override"
    assert controller_from_dict(loaded.to_dict(), None, {"hold_unknown": 2}).policy.config == (
        PolicyConfig(hold_unknown=2)
    )


def test_a_state_needs_the_shape_of_its_view():
    with pytest.raises(StateMapError, match="ball/goal=left"):
        State(np.zeros(5), np.eye(5), 0, 1, 7.0, key=parse_key("ball/goal=left"))
    ok = State(np.zeros(0), np.zeros((0, 0)), 0, 1, 2.0, key=parse_key("none/ball=left,goal=left"))
    assert ok.dims == () and ok == State(np.zeros(0), np.zeros((0, 0)), 0, 1, 2.0, key=ok.key)


def test_version_1_maps_still_load():
    d = StateMap([State(np.zeros(5), np.eye(5), 0, 1, 7.0)]).to_dict()
    d["version"] = 1
    for s in d["states"]:
        s.pop("key")
    smap = StateMap.from_dict(d)
    assert smap.states[0].key == 0 and smap.classify(np.zeros((1, 5)) + 1e-3)[0] == 0


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("mean", [float("nan")] * 5, "mean holds nan, not a finite number"),
        ("covariance", [[float("inf")] * 5] * 5, "covariance holds inf, not a finite number"),
        ("boundary", float("nan"), "boundary holds nan, not a finite number"),
        ("boundary", -1.0, "boundary must be a number > 0, got -1.0"),
        ("mean", ["5.37", 0, 0, 0, 0], "not a number"),
    ],
)
def test_maps_with_bad_numbers_are_refused(field, value, match):
    d = StateMap([State(np.zeros(5), np.eye(5), 0, 1, 7.0)]).to_dict()
    d["states"][0][field] = value
    with pytest.raises(StateMapError, match=match):
        StateMap.from_dict(d, source="bad.json")


def test_figure5_slices_leave_out_partial_view_states():
    """A recording of a map with partial-view states slices only its both-in-view ones."""
    from lfe_vision.viz import state_slices

    both = State(np.zeros(5), np.eye(5) * 0.05, 0, 1, 7.0)
    ball = State(np.zeros(2), np.eye(2) * 0.05, 2, 3, 4.0, key=parse_key("ball/goal=left"))
    none = State(
        np.zeros(0), np.zeros((0, 0)), 6, 3, 2.0, key=parse_key("none/ball=left,goal=left")
    )
    sl = state_slices(StateMap([both, ball, none]))
    assert sl is not None and len(sl.as_component_batches()) > 0
    assert state_slices(StateMap([ball, none])) is None
