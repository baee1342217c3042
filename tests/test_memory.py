"""The robot's memory of what left the view, against independent recounts."""

import numpy as np
import pytest

from lfe_vision.actions import Action
from lfe_vision.errors import FeatureError
from lfe_vision.features import Features, Side
from lfe_vision.memory import (
    MEMORY_COLUMNS,
    N_OBS_MEMORY,
    OBS_MEMORY_COLUMNS,
    SINCE_CAP,
    Memory,
    MemoryTracker,
    encode_with_memory,
    memory_seen,
)

NAN = np.nan
BALL = [40.0, -30.0, NAN, NAN, NAN]  # ball only
GOAL = [NAN, NAN, 120.0, 50.0, 0.2]  # goal only
BOTH = [42.0, -20.0, 118.0, 45.0, 0.1]
NONE = [NAN] * 5
# (what the camera shows, the command sent after it)
EPISODE = [
    (NONE, Action.FB),
    (BALL, Action.FB),
    (BOTH, Action.FF),
    (GOAL, Action.FS),
    (NONE, Action.SB),
    (NONE, Action.BB),
    (BALL, Action.SS),
    (NONE, Action.BF),
]


def recount(episode):
    """Memory columns before every command, counted by hand from the episode's definition."""
    wheel = {"F": 1, "S": 0, "B": -1}
    out = []
    last = {"ball": [NAN, NAN], "goal": [NAN, NAN, NAN]}
    count = {"ball": [0, 0, 0], "goal": [0, 0, 0]}  # since, turn, drive
    for view, action in episode:
        if not np.isnan(view[0]):
            last["ball"], count["ball"] = list(view[:2]), [0, 0, 0]
        if not np.isnan(view[2]):
            last["goal"], count["goal"] = list(view[2:]), [0, 0, 0]
        out.append(last["ball"] + count["ball"] + last["goal"] + count["goal"])
        left, right = (wheel[c] for c in action.name)
        for obj in ("ball", "goal"):
            count[obj][0] += 1
            count[obj][1] += right - left
            count[obj][2] += left + right
    return np.array(out, dtype=float)


def test_memory_of_a_scripted_episode_equals_a_recount():
    mem = Memory(1)
    got = []
    for view, action in EPISODE:
        mem.update(np.array([view]))
        got.append(mem.columns()[0])
        mem.acted(np.array([int(action)]))
    expected = recount(EPISODE)
    np.testing.assert_array_equal(np.array(got), expected)
    # Spot checks that read as the definition: after BOTH, GOAL, NONE, NONE, BALL, the goal
    # was last seen 4 periods ago, at x4 = 50, and the robot has since sent FS, SB, BB, SS.
    row = dict(zip(MEMORY_COLUMNS, got[6], strict=True))
    assert row["goal_last_pos"] == 50.0 and row["goal_since"] == 3
    assert row["goal_turn"] == -2  # right - left: FS -1, SB -1, BB 0
    assert row["ball_since"] == 0 and row["ball_last_pos"] == -30.0
    assert mem.ball[0] == int(Side.LEFT) and mem.goal[0] == int(Side.RIGHT)


def test_never_seen_objects_count_from_the_episode_start_and_reset_forgets():
    mem = Memory(2)
    for view in (BALL, NONE, NONE):
        mem.update(np.array([NONE, view]))
        mem.acted(np.array([int(Action.FF), int(Action.FB)]))
    cols = mem.columns()
    assert np.isnan(cols[0, [0, 1, 5, 6, 7]]).all()
    assert cols[0, 2] == 3 and cols[0, 4] == 6  # three FF periods: drive 2 each
    assert cols[1, 2] == 3 and cols[1, 3] == -6  # ball seen, then FB thrice: turn -2 each
    np.testing.assert_array_equal(memory_seen(cols), [[False, False], [True, False]])
    mem.reset(np.array([1]))
    assert np.isnan(mem.columns()[1, 0]) and mem.columns()[1, 2] == 0
    assert mem.columns()[0, 2] == 3  # the other robot keeps its memory
    assert mem.ball[1] == int(Side.UNKNOWN)


def test_counters_stop_at_the_cap():
    mem = Memory(1)
    mem.update(np.array([BALL]))
    for _ in range(SINCE_CAP + 5):
        mem.acted(np.array([int(Action.FB)]))
    cols = mem.columns()[0]
    assert cols[2] == SINCE_CAP and cols[3] == -2 * SINCE_CAP


def test_rows_update_only_their_robots():
    mem = Memory(3)
    mem.update(np.array([BALL, GOAL]), rows=np.array([0, 2]))
    mem.acted(np.array([int(Action.FF)]), rows=np.array([2]))
    cols = mem.columns()
    assert cols[0, 1] == -30.0 and cols[0, 2] == 0
    assert np.isnan(cols[1, 1]) and cols[1, 2] == 0
    assert cols[2, 6] == 50.0 and cols[2, 8] == 1 and cols[2, 10] == 2


def test_a_start_reached_by_driving_carries_its_memory():
    class Start:
        seen_sides = (int(Side.LEFT), int(Side.RIGHT))
        seen_memory = tuple(float(v) for v in range(11))

    mem = Memory(2, seen=[Start(), None])
    np.testing.assert_array_equal(mem.columns()[0], np.arange(11.0))
    assert mem.ball[0] == int(Side.LEFT) and mem.goal[0] == int(Side.RIGHT)
    assert np.isnan(mem.columns()[1, 0]) and mem.ball[1] == int(Side.UNKNOWN)


def test_tracker_over_features_equals_the_vectorised_memory():
    tracker, mem = MemoryTracker(), Memory(1)
    for view, action in EPISODE:
        got = tracker.update(Features.from_vector(np.array(view)))
        mem.update(np.array([view]))
        np.testing.assert_array_equal(got, mem.columns()[0])
        tracker.acted(action)
        mem.acted(np.array([int(action)]))
    tracker.reset()
    assert np.isnan(tracker.columns()[0]) and tracker.columns()[2] == 0


def test_observation_with_memory_appends_the_columns():
    mem = Memory(1)
    mem.update(np.array([BALL]))
    mem.acted(np.array([int(Action.BF)]))
    obs = encode_with_memory(np.array([GOAL]), mem.ball, mem.goal, mem.columns())
    assert obs.shape == (1, N_OBS_MEMORY) and obs.dtype == np.float32
    row = dict(zip(OBS_MEMORY_COLUMNS, obs[0], strict=True))
    assert row["ball_visible"] == 0 and row["ball_last_pos"] == -30.0 and row["ball_turn"] == 2
    assert row["goal_last_size"] == 0.0  # never seen before this frame: the fill value
    assert row["goal_visible"] == 1 and row["goal_size"] == 120.0


@pytest.mark.parametrize("bad", [np.zeros((3, 4)), np.zeros((2, 5)), np.zeros(5)])
def test_update_rejects_vectors_of_the_wrong_shape(bad):
    with pytest.raises(FeatureError, match=r"memory expected \(n, 5\) values for 3 of 3"):
        Memory(3).update(bad)


def test_acted_rejects_actions_of_the_wrong_shape():
    with pytest.raises(FeatureError, match=r"memory expected \(n,\) values for 1 of 3"):
        Memory(3).acted(np.zeros(2, dtype=int), rows=np.array([1]))


@pytest.mark.slow
def test_memory_from_perception_equals_memory_from_exact_features(sim, renderer):
    """A spin away from a view of both and back, seen on rendered frames and exactly."""
    from lfe_vision.perception import Perception
    from sim_render import PlacementSampler

    perception = Perception()
    scripts = [Action.FB] * 30 + [Action.BF] * 30 + [Action.FF] * 10
    compared = 0
    for placement in PlacementSampler(kind="visible", difficulty=(0.2, 0.6)).sample(3, seed=11):
        sim.reset(placement, seed=0)
        exact, seen = MemoryTracker(), MemoryTracker()
        perception.reset()
        lost = 0
        for action in scripts:
            truth = sim.observation()
            a = exact.update(truth)
            b = seen.update(perception.extract(renderer.render(sim.data)))
            lost += not truth.ball_visible
            # Periods and commands since each object was in view: equal, as both saw it go.
            np.testing.assert_array_equal(a[[2, 3, 4, 8, 9, 10]], b[[2, 3, 4, 8, 9, 10]])
            # What was last measured: within perception's tolerance (the object may have been
            # cut by the border when last seen).
            np.testing.assert_allclose(a[[0, 1, 5, 6]], b[[0, 1, 5, 6]], atol=4.0, rtol=0.03)
            assert abs(a[7] - b[7]) <= 0.1 or np.isnan(a[7]) and np.isnan(b[7])
            exact.acted(action)
            seen.acted(action)
            sim.step(action)
            compared += 1
        assert lost >= 5  # the spin really took the ball out of view
    assert compared == 3 * len(scripts)
