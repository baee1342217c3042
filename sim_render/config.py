"""Scene configuration: every size, speed, colour and disturbance of the simulated world.

Units are SI (metres, seconds, kilograms, radians where named ``*_rad``, degrees where ``*_deg``).
The defaults make the paper's feature ranges hold (ball diameter up to about 270 px just in front
of the robot, goal size up to 480 px close to the goal) and make the task solvable within
``max_steps`` control periods (the scripted yardstick, ``lfe_tools.rollouts.oracle``, scores
from nearly all ``visible`` placements; its measured rate is in docs/simulator.md).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from lfe_vision.errors import ConfigError, check_keys
from lfe_vision.features import IMAGE_HEIGHT, IMAGE_WIDTH

RGB = tuple[float, float, float]


def _is_number(value: object) -> bool:
    """A finite int or float, not a bool (JSON ``true`` is not a length)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_rgb(name: str, value: Any) -> None:
    if len(value) != 3 or not all(0.0 <= float(c) <= 1.0 for c in value):
        raise ConfigError(f"{name} must be three floats in [0, 1], got {value!r}")


@dataclass(frozen=True)
class SceneConfig:
    """The simulated soccer world. Frozen and validated; use ``dataclasses.replace`` to vary it."""

    # Field: x runs from the robot's half towards the goal; the goal line is at x = +field_length/2.
    field_length: float = 4.0
    field_width: float = 3.0
    # Ball (a small red foam football).
    ball_radius: float = 0.09
    ball_mass: float = 0.25
    ball_friction: float = 0.6
    ball_rolling_friction: float = 0.004
    # Goal: two poles and a crossbar; goal_width is the inner distance between the poles.
    goal_width: float = 1.4
    goal_height: float = 0.3
    goal_pole_radius: float = 0.025
    # Robot: a box on two wheels (power wheeled steering), camera on a short mast.
    robot_length: float = 0.28
    robot_width: float = 0.24
    robot_height: float = 0.12
    robot_mass: float = 3.0
    wheel_track: float = 0.24
    wheel_speed: float = 0.5  # m/s of a wheel commanded "forward"
    # Onboard camera: position relative to the robot's front face, downward tilt, vertical fov.
    camera_height: float = 0.25
    camera_setback: float = 0.11
    camera_tilt_deg: float = 24.0
    camera_fovy_deg: float = 70.0
    image_width: int = IMAGE_WIDTH
    image_height: int = IMAGE_HEIGHT
    # Colours (linear RGB in [0, 1]) and light.
    ball_rgb: RGB = (0.85, 0.08, 0.06)
    goal_rgb: RGB = (0.08, 0.18, 0.85)
    floor_rgb: RGB = (0.30, 0.52, 0.30)
    line_rgb: RGB = (0.92, 0.92, 0.92)
    light_intensity: float = 0.7
    ambient: float = 0.35
    # Time: one control period is one frame; physics runs physics_substeps steps per period.
    control_period: float = 0.033
    physics_substeps: int = 8
    motor_lag: float = 0.1  # first-order time constant of the wheel speeds, s (0 = instant)
    # Disturbances (off or mild by default).
    wheel_speed_noise: float = 0.0  # relative sigma of each wheel's speed, redrawn every period
    command_drop_prob: float = 0.0  # probability that a period keeps the previous command
    sensor_delay: int = 0  # frames of latency between the world and what the robot sees
    # Episode.
    max_steps: int = 600
    field_margin: float = 0.3  # ball or robot further than this outside the field = failure

    def __post_init__(self) -> None:
        positive = (
            "field_length field_width ball_radius ball_mass goal_width goal_height "
            "goal_pole_radius robot_length robot_width robot_height robot_mass wheel_track "
            "wheel_speed camera_height control_period"
        ).split()
        for name in positive:
            value = getattr(self, name)
            if not _is_number(value) or value <= 0:
                raise ConfigError(f"{name} must be a positive finite number, got {value!r}")
        non_negative = (
            "ball_friction ball_rolling_friction camera_setback light_intensity ambient "
            "motor_lag wheel_speed_noise field_margin"
        ).split()
        for name in non_negative:
            value = getattr(self, name)
            if not _is_number(value) or value < 0:
                raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")
        if not _is_number(self.camera_fovy_deg) or not 1.0 <= self.camera_fovy_deg <= 170.0:
            raise ConfigError(f"camera_fovy_deg must be in [1, 170], got {self.camera_fovy_deg!r}")
        if not _is_number(self.camera_tilt_deg) or not -89.0 <= self.camera_tilt_deg <= 89.0:
            raise ConfigError(f"camera_tilt_deg must be in [-89, 89], got {self.camera_tilt_deg!r}")
        for name in ("image_width", "image_height", "physics_substeps", "max_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"{name} must be a positive int, got {value!r}")
        delay = self.sensor_delay
        if not isinstance(delay, int) or isinstance(delay, bool) or not 0 <= delay <= 30:
            raise ConfigError(
                f"sensor_delay must be an int in [0, 30] frames, got {self.sensor_delay!r}"
            )
        if not _is_number(self.command_drop_prob) or not 0.0 <= self.command_drop_prob < 1.0:
            raise ConfigError(
                f"command_drop_prob must be in [0, 1), got {self.command_drop_prob!r}"
            )
        for name in ("ball_rgb", "goal_rgb", "floor_rgb", "line_rgb"):
            _check_rgb(name, getattr(self, name))
        if self.goal_width >= self.field_width:
            raise ConfigError(
                f"goal_width ({self.goal_width}) must be smaller than "
                f"field_width ({self.field_width})"
            )
        if self.wheel_track > self.robot_width + 1e-9:
            raise ConfigError(
                f"wheel_track ({self.wheel_track}) must not exceed robot_width ({self.robot_width})"
            )
        if self.camera_setback > self.robot_length:
            raise ConfigError(
                f"camera_setback ({self.camera_setback}) must lie on the robot "
                f"(<= robot_length {self.robot_length})"
            )

    # Derived values -----------------------------------------------------------------------
    @property
    def timestep(self) -> float:
        """Physics time step, s."""
        return self.control_period / self.physics_substeps

    @property
    def goal_line_x(self) -> float:
        """X of the goal line (the goal's mouth)."""
        return 0.5 * self.field_length

    @property
    def max_yaw_rate(self) -> float:
        """Yaw rate of a spin in place (one wheel forward, one back), rad/s."""
        return 2.0 * self.wheel_speed / self.wheel_track

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of the fields (JSON-friendly)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> SceneConfig:
        """Build a config from a dict, naming any unknown key."""
        check_keys(values, (f.name for f in dataclasses.fields(cls)), what="SceneConfig")
        clean = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
        return cls(**clean)
