"""States over memory: learned from constructed trials, classified, saved; the marginal default."""

import numpy as np
import pytest
from conftest import count_stepped

from lfe_vision.actions import N_ACTIONS, Action
from lfe_vision.control import MapPolicy, PolicyConfig
from lfe_vision.errors import StateMapError
from lfe_vision.features import Side
from lfe_vision.memory import MEMORY_COLUMNS, N_MEMORY
from lfe_vision.states import runner as proto
from lfe_vision.states.builder import StateSpaceBuilder
from lfe_vision.states.statemap import MEMORY_VERSION, State, StateMap
from lfe_vision.states.views import KEY_NAMES, dims_of_key, parse_key

L, R = int(Side.LEFT), int(Side.RIGHT)
NAN = np.nan
COL = {name: i for i, name in enumerate(MEMORY_COLUMNS)}
NONE_LL = parse_key("none/ball=left,goal=left")
#: Two histories behind the same view (nothing in sight, both last seen on the left): the
#: robot has since turned right (turn < 0: spinning back left, BF, finds them) or left
#: (turn > 0: FB, the other way round, is shorter). Without memory they are one state.
HISTORIES = [(-24.0, Action.BF), (+24.0, Action.FB)]


def _memory_row(turn: float, rng: np.random.Generator) -> np.ndarray:
    m = np.full(N_MEMORY, NAN)
    m[[COL["ball_last_size"], COL["ball_last_pos"]]] = 40.0, -250.0
    m[[COL["goal_last_size"], COL["goal_last_pos"], COL["goal_last_orient"]]] = 90.0, -240.0, 0.0
    for obj in ("ball", "goal"):
        m[COL[f"{obj}_turn"]] = turn + rng.normal(0, 3)
        m[COL[f"{obj}_drive"]] = rng.normal(0, 2)
        m[COL[f"{obj}_since"]] = abs(turn) / 2
    return m


class _MemoryRunner:
    """Plays back made-up trials from views with nothing in sight (no simulator)."""

    policy_config = PolicyConfig()

    def __init__(self, rows: int = 6):
        self.rows = rows

    def starts(self, n, *, seed, difficulty, kind):
        return list(range(n))

    def start_vectors(self, starts):
        return np.full((len(starts), 5), NAN)

    def start_sides(self, starts):
        return np.full(len(starts), L), np.full(len(starts), L)

    def start_memory(self, starts):
        return np.full((len(starts), N_MEMORY), NAN)

    def closed_loop(self, starts, target, *, seed):
        raise AssertionError("coverage='states' runs no episodes")

    def run(self, starts, actions, *, target, verify, max_steps, seed, partial):
        rng = np.random.default_rng(seed)
        n = len(starts)
        history = (np.arange(n) // N_ACTIONS) % len(HISTORIES)
        outcome = np.full(n, proto.FAILED)
        memory, offsets = [], [0]
        for i in range(n):
            turn, win = HISTORIES[history[i]]
            outcome[i] = proto.OK if actions[i] == int(win) else proto.FAILED
            memory.extend(_memory_row(turn, rng) for _ in range(self.rows))
            offsets.append(len(memory))
        total = len(memory)
        return proto.TrialResults(
            np.asarray(actions), outcome, np.full(n, self.rows), np.zeros(n, int),
            np.array(offsets), np.full((total, 5), NAN), np.full(total, L), np.full(total, L),
            np.array(memory),
        )  # fmt: skip


def _build(memory: bool) -> StateMap:
    return (
        StateSpaceBuilder(
            starts_per_level=40,
            max_levels=1,
            coverage="states",
            min_points=20,
            min_trials=5,
            coverage_samples=5,
            memory=memory,
            difficulty_schedule=(("unseen", 0.0, 1.0),),  # a kind whose levels use memory
        )
        .fit(_MemoryRunner())
        .state_map_
    )


def test_a_state_over_memory_is_learned_from_constructed_trials():
    smap = _build(memory=True)
    got = sorted((KEY_NAMES[s.key], Action(s.action).name, s.memory) for s in smap.states)
    assert got == [
        ("none/ball=left,goal=left", "BF", True),
        ("none/ball=left,goal=left", "FB", True),
    ]
    for s in smap.states:
        assert s.dims == dims_of_key(NONE_LL, memory=True) and len(s.mean) == 4
    # Each history is classified into the state of its own winning action.
    rng = np.random.default_rng(7)
    views = np.full((2, 5), NAN)
    mem = np.array([_memory_row(turn, rng) for turn, _ in HISTORIES])
    sides = np.full(2, L)
    idx = smap.classify(views, ball_side=sides, goal_side=sides, memory=mem)
    assert [Action(smap.states[i].action) for i in idx] == [win for _, win in HISTORIES]
    # Without memory columns a state over memory holds nothing.
    assert (smap.classify(views, ball_side=sides, goal_side=sides) == -1).all()


def test_without_memory_the_two_histories_are_one_state():
    """The baseline that would pass without the feature: one discrete state, right half the time."""
    smap = _build(memory=False)
    assert len(smap) == 1 and not smap.states[0].memory and smap.states[0].dims == ()


def test_a_map_over_memory_saves_and_loads_exactly(tmp_path):
    smap = _build(memory=True)
    path = smap.save(tmp_path / "map.json")
    again = StateMap.load(path)
    assert again.to_dict()["version"] == MEMORY_VERSION
    assert again.states == smap.states and all(s.memory for s in again.states)
    doc = smap.to_dict()
    doc["states"][0]["memory"] = "yes"
    with pytest.raises(StateMapError, match=r"states\[0\] memory must be true or false"):
        StateMap.from_dict(doc, source="m.json")
    doc["states"][0]["memory"] = False  # then the mean has the wrong shape for its key
    with pytest.raises(StateMapError, match="expected \\(0,\\)"):
        StateMap.from_dict(doc, source="m.json")


def test_the_nearest_default_uses_the_feature_part_where_memory_is_missing():
    """An object never seen: the states over memory act by their feature dimensions alone."""
    key = parse_key("goal/ball=left")
    dims = dims_of_key(key, memory=True)
    assert dims == (2, 3, 4, 7, 8)
    mean = np.array([np.log(90.0), 0.2, 0.0, -20.0, 0.0])
    state = State(
        mean, np.diag([0.01, 0.01, 0.01, 9.0, 4.0]), int(Action.BF), 2, 7.0, {}, key, True
    )
    # A level-1 state that drives forward: what the robot would do with no default of the map's.
    both = State(np.zeros(5), np.eye(5), int(Action.FF), 1, 7.0, {}, 0)
    smap = StateMap([both, state])
    assert smap.without_memory().states[1].dims == (2, 3, 4)
    policy = MapPolicy(smap, PolicyConfig())
    policy.reset(1)
    goal_view = np.array([[NAN, NAN, 90.0, 72.0, 0.0]])
    # The ball never seen: no memory of it, no state of the key "goal/ball=unknown".
    actions, info = policy.act(goal_view, np.array([int(Side.UNKNOWN)]), np.array([R]))
    assert info["state"][0] == -1 and actions[0] == int(Action.BF)


# -- starts reached by driving, and their search steps ------------------------------------------
@pytest.fixture(scope="module")
def runner():
    from lfe_tools.rollouts.runners import FastTrialRunner

    r = FastTrialRunner()
    yield r
    r.close()


@pytest.mark.slow
def test_spun_starts_remember_a_pure_spin(runner):
    """A spin on the spot: turn = +-2 per period since an object left, drive 0, motors spinning."""
    starts = runner.starts(40, seed=5, difficulty=(0.0, 1.0), kind="spun")
    assert len(starts) == 40
    for p in starts:
        m = dict(zip(MEMORY_COLUMNS, p.seen_memory, strict=True))
        assert p.motor_action in (int(Action.FB), int(Action.BF)) and p.preroll_steps >= 1
        per = 2.0 if p.motor_action == int(Action.BF) else -2.0  # BF turns left
        for obj in ("ball", "goal"):
            assert m[f"{obj}_turn"] == per * m[f"{obj}_since"] and m[f"{obj}_drive"] == 0
            assert m[f"{obj}_since"] <= p.preroll_steps
        assert p.seen_sides is not None and Side.UNKNOWN not in p.seen_sides
    # The spin turned some starts far enough that ball or goal left the view.
    assert sum(m[COL["ball_since"]] > 0 or m[COL["goal_since"]] > 0 for m in
               (p.seen_memory for p in starts)) >= 20  # fmt: skip


@pytest.mark.slow
def test_detour_starts_face_the_ball_from_round_it(runner):
    from sim_render.placement import PlacementSampler

    starts = runner.starts(20, seed=6, difficulty=(0.0, 1.0), kind="detour")
    assert len(starts) == 20
    for p in starts:
        bearing = np.arctan2(p.ball_y - p.robot_y, p.ball_x - p.robot_x) - p.robot_yaw
        bearing = (bearing + np.pi) % (2 * np.pi) - np.pi
        assert abs(bearing) < np.radians(15)  # it ends facing the ball (motor lag: a few deg)
        m = dict(zip(MEMORY_COLUMNS, p.seen_memory, strict=True))
        assert m["ball_drive"] >= 0 and p.preroll_steps > 10
    # Not the placements it started from: those stand behind the ball looking at the goal.
    assert starts[0].robot_x not in [q.robot_x for q in PlacementSampler(kind="visible").sample(
        50, seed=6)]  # fmt: skip


@pytest.mark.slow
def test_search_steps_of_a_build_over_memory_equal_a_recount():
    """Every world-period the simulator stepped, plus the drives again for further trials."""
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
            memory=True,
            difficulty_schedule=(("visible", 0, 0.4), ("visible", 0, 1), ("spun", 0, 0.5)),
        ).fit(runner)
    finally:
        runner.close()
    spun = b.report_[2]
    assert spun.kind == "spun" and spun.drive_steps > spun.redrive_steps > 0
    redrives = sum(r.redrive_steps for r in b.report_)
    assert b.search_steps_ == sum(stepped) + redrives == sum(r.search_steps for r in b.report_)
    # The ledger: each level's parts sum to its steps, and what was simulated to the recount.
    parts = ("trial_steps", "verify_steps", "coverage_steps", "drive_steps")
    for r in b.report_:
        led = r.ledger()
        assert sum(led[p] for p in parts) == led["search_steps"] == r.search_steps
    assert sum(r.trial_steps + r.verify_steps + r.coverage_steps for r in b.report_) + sum(
        r.drive_steps - r.redrive_steps for r in b.report_
    ) == sum(stepped)
    assert b.report_[1].verify_steps > 0  # level 2's trials were verified in closed loop
