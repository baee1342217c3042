"""Driving, motor lag, outcomes and determinism of SoccerSim, against kinematics by hand."""

from dataclasses import replace

import numpy as np
import pytest

from lfe_vision.actions import Action
from lfe_vision.errors import ActionError, EpisodeError
from sim_render import Outcome, Placement, SoccerSim

START = Placement(-1.0, 0.0, 0.0, 1.5, 1.2)  # ball well out of the way


def drive(sim: SoccerSim, action: Action, periods: int, placement: Placement = START) -> np.ndarray:
    sim.reset(placement)
    poses = [sim.robot]
    for _ in range(periods):
        sim.step(action)
        poses.append(sim.robot)
    return np.array(poses)


def wheel_position(pose: np.ndarray, side: float, track: float) -> np.ndarray:
    """World position of the left (side=+1) or right (side=-1) wheel contact."""
    x, y, yaw = pose
    return np.array([x - side * 0.5 * track * np.sin(yaw), y + side * 0.5 * track * np.cos(yaw)])


def test_both_forward_moves_ahead(sim, config):
    poses = drive(sim, Action.FF, 60)
    t = 60 * config.control_period
    # First-order lag: distance = v (t - tau (1 - exp(-t / tau))).
    expected = config.wheel_speed * (t - config.motor_lag * (1 - np.exp(-t / config.motor_lag)))
    assert poses[-1, 0] - poses[0, 0] == pytest.approx(expected, rel=0.05)
    assert abs(poses[-1, 1]) < 1e-3 and abs(poses[-1, 2]) < 1e-3


def test_both_back_reverses(sim):
    poses = drive(sim, Action.BB, 30)
    assert poses[-1, 0] - poses[0, 0] < -0.3
    assert abs(poses[-1, 1]) < 1e-3


@pytest.mark.parametrize(("action", "sign"), [(Action.FB, -1), (Action.BF, +1)])
def test_opposite_commands_turn_in_place(sim, config, action, sign):
    poses = drive(sim, action, 20)
    assert np.abs(poses[:, :2] - poses[0, :2]).max() < 0.01
    t = 20 * config.control_period
    expected = config.max_yaw_rate * (t - config.motor_lag * (1 - np.exp(-t / config.motor_lag)))
    assert sign * poses[-1, 2] == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize(
    ("action", "fixed_side", "sign"), [(Action.FS, -1, -1), (Action.SF, +1, +1)]
)
def test_one_wheel_pivots(sim, config, action, fixed_side, sign):
    poses = drive(sim, action, 25)
    wheel = np.array([wheel_position(p, fixed_side, config.wheel_track) for p in poses])
    assert np.abs(wheel - wheel[0]).max() < 0.01  # the stopped wheel stays put
    assert sign * poses[-1, 2] > 0.8  # and the robot turns about it


def test_motor_lag_shows_after_a_command_change(config):
    lagged = SoccerSim(config)
    instant = SoccerSim(replace(config, motor_lag=0.0))
    v_lag = np.diff(drive(lagged, Action.FF, 20)[:, 0]) / config.control_period
    v_now = np.diff(drive(instant, Action.FF, 20)[:, 0]) / config.control_period
    assert v_now[0] > 0.85 * config.wheel_speed
    assert v_lag[0] < 0.4 * config.wheel_speed  # 1 - exp(-33/100) = 28 % of the way
    assert v_lag[1] > v_lag[0] and v_lag[-1] > 0.95 * config.wheel_speed


def test_straight_push_from_easy_placement_scores(sim, config):
    sim.reset(Placement(0.8, 0.0, 0.0, 1.08, 0.0))
    for _ in range(config.max_steps):
        res = sim.step(Action.FF)
        if res.outcome.done:
            break
    assert res.outcome is Outcome.SCORED and res.terminated
    assert res.ball[0] - config.ball_radius > config.goal_line_x


def test_push_away_from_goal_does_not_score(sim, config):
    sim.reset(Placement(0.8, 0.0, np.pi, 0.52, 0.0))
    for _ in range(config.max_steps):
        res = sim.step(Action.FF)
        if res.outcome.done:
            break
    assert res.outcome is Outcome.BALL_OUT
    assert res.ball[0] < -config.goal_line_x  # pushed out over the far end line


def test_ball_is_pushed_by_contact_and_rolls(sim):
    sim.reset(Placement(0.0, 0.0, 0.0, 0.3, 0.0))
    for _ in range(40):
        sim.step(Action.FF)
    moving = sim.ball_velocity[0]
    assert sim.ball[0] > 0.5 and moving > 0.3
    for _ in range(5):
        sim.step(Action.BB)
    assert sim.ball_velocity[0] > 0.1  # it keeps rolling after the robot backs off


def test_timeout_truncates(config):
    short = SoccerSim(replace(config, max_steps=5))
    short.reset(START)
    results = [short.step(Action.SS) for _ in range(5)]
    assert results[-1].outcome is Outcome.TIMEOUT and results[-1].truncated
    with pytest.raises(EpisodeError, match="episode is over"):
        short.step(Action.SS)


def test_unknown_action_raises(sim):
    sim.reset(START)
    with pytest.raises(ActionError, match="unknown action 9"):
        sim.step(9)


def test_noise_is_seeded(config):
    noisy = replace(config, wheel_speed_noise=0.2, command_drop_prob=0.2)
    a, b = SoccerSim(noisy), SoccerSim(noisy)
    runs = []
    for s, seed in ((a, 5), (b, 5), (b, 6)):
        s.reset(START, seed=seed)
        runs.append(np.array([s.step(Action.FS).robot for _ in range(30)]))
    assert np.array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_sensor_delay_shows_older_state(config):
    delayed = SoccerSim(replace(config, sensor_delay=3))
    plain = SoccerSim(config)
    place = Placement(0.0, 0.0, 0.2, 0.6, 0.1)
    delayed.reset(place)
    plain.reset(place)
    seen = [delayed.step(Action.SF).features.vector() for _ in range(10)]
    truth = [plain.observation().vector()] + [
        plain.step(Action.SF).features.vector() for _ in range(10)
    ]
    np.testing.assert_array_equal(seen[3:], truth[1:8])  # observation k = state k - 3
    np.testing.assert_array_equal(seen[0], truth[0])  # before that: the initial state


def test_started_motors_move_at_once(sim, config):
    sim.reset(START.with_motor(Action.FF))
    sim.step(Action.FF)
    assert (sim.robot[0] - START.robot_x) / config.control_period == pytest.approx(
        config.wheel_speed, rel=0.05
    )


def test_frames_after_a_step_show_the_new_state(sim, renderer):
    """After step(), the rendered frame and the ground truth describe the same instant."""
    from sim_render.render import SEG_BALL

    sim.reset(Placement(0.0, 0.0, 0.0, 0.5, 0.1))
    for _ in range(5):
        res = sim.step(Action.BF)  # spinning: a stale camera would be ~1 degree behind
    seg = renderer.segmentation(sim.data)
    rows, cols = np.nonzero(seg == SEG_BALL)
    assert abs((cols + 0.5 - 256).mean() - res.features.ball_pos) < 0.5


def test_ball_and_ball_velocity_are_copies_like_robot(config):
    sim = SoccerSim(config)
    sim.reset(START, seed=0)
    ball, vel, robot = sim.ball, sim.ball_velocity, sim.robot
    ball[:] = 99.0
    vel[:] = 99.0
    robot[:] = 99.0
    assert not np.any(sim.ball == 99.0)
    assert not np.any(sim.ball_velocity == 99.0)
    assert not np.any(sim.robot == 99.0)


def test_frozen_results_holding_arrays_compare_without_raising(config):
    """``==`` on records of arrays is identity (``eq=False``), never an ambiguous-truth error."""
    from sim_render.camera import CameraMount

    sim = SoccerSim(config)
    sim.reset(START, seed=0)
    a, b = sim.step(Action.FF), sim.step(Action.FF)
    assert a == a and a != b
    mount = CameraMount(np.zeros(3), np.eye(3))
    assert mount == mount and mount != CameraMount(np.zeros(3), np.eye(3))
