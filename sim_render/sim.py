"""SoccerSim: the two-wheeled robot, the ball and the goal, one control period per step.

``step(action)`` holds the 9-action command (see ``lfe_vision.actions``) for one control period
(``physics_substeps`` MuJoCo steps). Wheel speeds follow the commands through a first-order lag
(``motor_lag``); execution noise redraws each wheel's speed factor every period and may drop a
command (the previous one is kept); sensor delay makes the observation ``sensor_delay`` periods
old. Outcomes (checked after every period, in this order):

- ``SCORED``: the whole ball is past the goal line, between the posts, under the crossbar;
- ``BALL_OUT``: the whole ball is past a field line (outside the goal);
- ``ROBOT_OUT``: the robot's centre is more than ``field_margin`` outside the field;
- ``TIMEOUT`` (truncation): ``max_steps`` periods without any of the above.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from lfe_vision.actions import WHEEL_COMMANDS, Action
from lfe_vision.errors import EpisodeError
from lfe_vision.features import Features, SideTracker
from lfe_vision.vocabulary import Outcome
from sim_render.camera import GroundTruthCamera
from sim_render.config import SceneConfig
from sim_render.gl import mujoco
from sim_render.placement import Placement, PlacementSampler
from sim_render.presets import AppearancePreset, preset
from sim_render.scene import load_scene

# Layout of qpos / qvel for this scene (ball free joint first, then the robot's planar joints).
BALL_QPOS = slice(0, 3)
ROBOT_QPOS = slice(7, 10)
BALL_QVEL = slice(0, 3)
ROBOT_QVEL = slice(6, 9)


def outcome_of(config: SceneConfig, ball: np.ndarray, robot: np.ndarray) -> np.ndarray:
    """Vectorised outcome (ignoring TIMEOUT) for ball centres (N, 3) and robot poses (N, 3)."""
    ball = np.atleast_2d(ball)
    robot = np.atleast_2d(robot)
    fl, fw = 0.5 * config.field_length, 0.5 * config.field_width
    r = config.ball_radius
    out = np.full(len(ball), int(Outcome.RUNNING))
    past_goal_line = ball[:, 0] - r > fl
    in_mouth = (np.abs(ball[:, 1]) < 0.5 * config.goal_width) & (ball[:, 2] < config.goal_height)
    scored = past_goal_line & in_mouth
    ball_out = (~scored) & (past_goal_line | (ball[:, 0] + r < -fl) | (np.abs(ball[:, 1]) - r > fw))
    m = config.field_margin
    robot_out = (np.abs(robot[:, 0]) > fl + m) | (np.abs(robot[:, 1]) > fw + m)
    out[robot_out] = Outcome.ROBOT_OUT
    out[ball_out] = Outcome.BALL_OUT
    out[scored] = Outcome.SCORED
    return out


def wheel_ctrl(config: SceneConfig, wheels: np.ndarray) -> np.ndarray:
    """Actuator controls (..., 3) = (forward speed, yaw rate, 0) for wheel speeds (..., 2) in m/s.

    v = (v_l + v_r) / 2,  w = (v_r - v_l) / track.
    """
    wheels = np.asarray(wheels, dtype=np.float64)
    ctrl = np.zeros(wheels.shape[:-1] + (3,))
    ctrl[..., 0] = 0.5 * (wheels[..., 0] + wheels[..., 1])
    ctrl[..., 1] = (wheels[..., 1] - wheels[..., 0]) / config.wheel_track
    return ctrl


class CommandNoise:
    """Per-trial execution noise: speed factors and dropped commands from one seeded stream.

    Both the single-step simulator and the batched runner draw from this, period by period, so
    they produce the same controls for the same seed.
    """

    def __init__(self, config: SceneConfig, seed: int | None) -> None:
        self.config = config
        self.rng = np.random.default_rng(seed)
        self.previous = np.zeros(2)

    def reset(self, wheels: np.ndarray) -> None:
        """Start from wheel speeds ``wheels`` (m/s)."""
        self.previous = np.asarray(wheels, dtype=np.float64).copy()

    def wheels(self, action: int) -> np.ndarray:
        """Wheel speeds (m/s) actually applied this period for ``action``."""
        cfg = self.config
        target = WHEEL_COMMANDS[action] * cfg.wheel_speed
        if cfg.wheel_speed_noise > 0:
            target = target * (1.0 + cfg.wheel_speed_noise * self.rng.standard_normal(2))
        if cfg.command_drop_prob > 0 and self.rng.random() < cfg.command_drop_prob:
            target = self.previous
        self.previous = target
        return target


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class StepResult:
    """What one control period produced."""

    step: int
    time: float
    action: Action
    outcome: Outcome
    features: Features | None  # ground truth of the (delayed) observation; None if not observed
    robot: np.ndarray  # (x, y, yaw) now
    ball: np.ndarray  # (x, y, z) now
    ball_velocity: np.ndarray  # (vx, vy, vz) now

    @property
    def terminated(self) -> bool:
        """Scored or failed (not a time-out)."""
        return self.outcome not in (Outcome.RUNNING, Outcome.TIMEOUT)

    @property
    def truncated(self) -> bool:
        """The step limit was reached."""
        return self.outcome is Outcome.TIMEOUT


class SoccerSim:
    """One simulated robot/ball/goal world."""

    def __init__(
        self, config: SceneConfig | None = None, appearance: AppearancePreset | str | None = None
    ) -> None:
        self.config = config or SceneConfig()
        self.appearance = preset(appearance)
        self.model = load_scene(self.config, self.appearance)
        self.data = mujoco.MjData(self.model)
        self.camera = GroundTruthCamera(self.config, self.model)
        self._sampler = PlacementSampler(self.config, "visible")
        self._sides = SideTracker()
        self._noise = CommandNoise(self.config, None)
        self._history: deque[tuple[np.ndarray, np.ndarray]] = deque(
            maxlen=self.config.sensor_delay + 1
        )
        self.placement: Placement | None = None
        self.steps = 0
        self.outcome = Outcome.RUNNING

    def refresh_camera(self) -> None:
        """Re-read the onboard camera from the model (its pose or fovy changed in place)."""
        self.camera = GroundTruthCamera(self.config, self.model)

    # ---------------------------------------------------------------------------------------
    def reset(self, placement: Placement | None = None, *, seed: int | None = None) -> Features:
        """Start an episode at ``placement`` (a seeded ``visible`` one when None).

        ``seed`` seeds the execution noise (and the placement when it is sampled).
        Returns the first observation's ground-truth features.
        """
        if placement is None:
            placement = self._sampler.sample(1, seed=0 if seed is None else seed)[0]
        self.placement = placement
        self.data = mujoco.MjData(self.model)
        init_state(self.config, self.model, self.data, placement)
        self._noise = CommandNoise(self.config, seed)
        self._noise.reset(initial_wheels(self.config, placement))
        self._sides.reset()
        self._history.clear()
        self.steps = 0
        self.outcome = Outcome.RUNNING
        self._history.append((self.robot.copy(), self.ball.copy()))
        return self.observation()

    def step(self, action: int | Action | str, *, observe: bool = True) -> StepResult:
        """Apply ``action`` for one control period and report what happened.

        ``observe=False`` skips the ground-truth features (``features`` is None), for loops that
        only need the physics (e.g. a controller working on rendered frames).
        """
        act = Action.parse(action)
        if self.outcome.done:
            raise EpisodeError(f"episode is over ({self.outcome.name}); call reset()")
        self.data.ctrl[:] = wheel_ctrl(self.config, self._noise.wheels(int(act)))
        mujoco.mj_step(self.model, self.data, nstep=self.config.physics_substeps)
        # mj_step leaves poses and cameras as they were before its last integration; bring them
        # to the new state so a frame rendered now shows it (physics depends on state only).
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        self.steps += 1
        self._history.append((self.robot.copy(), self.ball.copy()))
        out = Outcome(int(outcome_of(self.config, self.ball, self.robot)[0]))
        if out is Outcome.RUNNING and self.steps >= self.config.max_steps:
            out = Outcome.TIMEOUT
        self.outcome = out
        return StepResult(
            step=self.steps,
            time=float(self.data.time),
            action=act,
            outcome=out,
            features=self.observation() if observe else None,
            robot=self.robot.copy(),
            ball=self.ball.copy(),
            ball_velocity=self.ball_velocity.copy(),
        )

    # ---------------------------------------------------------------------------------------
    @property
    def robot(self) -> np.ndarray:
        """Robot pose (x, y, yaw), yaw wrapped to [-pi, pi) (a copy)."""
        pose = self.data.qpos[ROBOT_QPOS].copy()
        pose[2] = wrap_angle(pose[2])
        return pose

    @property
    def ball(self) -> np.ndarray:
        """Ball centre (x, y, z) (a copy, as ``robot``)."""
        return self.data.qpos[BALL_QPOS].copy()

    @property
    def ball_velocity(self) -> np.ndarray:
        """Ball linear velocity (vx, vy, vz) (a copy)."""
        return self.data.qvel[BALL_QVEL].copy()

    @property
    def image_speed(self) -> float:
        """The onboard image's sideways speed (px/s) from the robot's yaw rate, ``focal * w``.

        What the camera model's motion blur smears the frame along (``sim_render.sensor``).
        """
        return self.camera.intrinsics.focal_px * float(self.data.qvel[ROBOT_QVEL][2])

    @property
    def observed_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(robot, ball) as the camera sees them now, i.e. ``sensor_delay`` periods ago."""
        return self._history[0]

    def observation(self) -> Features:
        """Ground-truth features of the current (delayed) observation, with last-seen sides."""
        robot, ball = self.observed_state
        return self._sides.update(self.camera.compute(robot, ball).features(0))

    def state(self) -> np.ndarray:
        """Full physics state (mjSTATE_FULLPHYSICS), as mujoco.rollout uses it."""
        return get_state(self.model, self.data)


def wrap_angle(a):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def initial_wheels(config: SceneConfig, placement: Placement) -> np.ndarray:
    """Wheel speeds (m/s) the motors have at the start of ``placement``."""
    if placement.motor_action is None:
        return np.zeros(2)
    return WHEEL_COMMANDS[Action.parse(placement.motor_action)] * config.wheel_speed


def init_state(
    config: SceneConfig, model: mujoco.MjModel, data: mujoco.MjData, placement: Placement
) -> None:
    """Put ``data`` at ``placement``: ball at rest on the floor, robot at its pose, motors set."""
    mujoco.mj_resetData(model, data)
    data.qpos[0:3] = (placement.ball_x, placement.ball_y, config.ball_radius)
    data.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
    data.qpos[ROBOT_QPOS] = (placement.robot_x, placement.robot_y, placement.robot_yaw)
    wheels = initial_wheels(config, placement)
    ctrl = wheel_ctrl(config, wheels)
    if model.na:
        data.act[:] = ctrl[:2]
    # Moving motors mean a moving robot: body velocity from the wheels, in the world frame.
    yaw = placement.robot_yaw
    data.qvel[ROBOT_QVEL] = (ctrl[0] * np.cos(yaw), ctrl[0] * np.sin(yaw), ctrl[1])
    data.ctrl[:] = ctrl
    mujoco.mj_forward(model, data)


_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


def get_state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Full physics state vector of ``data``."""
    state = np.empty(mujoco.mj_stateSize(model, _STATE_SPEC))
    mujoco.mj_getState(model, data, state, _STATE_SPEC)
    return state
