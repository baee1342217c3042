"""Initial placements of robot and ball: ``visible``, ``turned``, ``orbit``, ``anywhere``.

``visible`` placements have ball and goal both in view and take a difficulty knob. The easy
starts of the builder's partial-view levels are made from them: ``turned`` placements turn the
robot away on the spot (the goal, the ball or both leave the view), ``orbit`` placements move
the robot around the ball, still facing it (the goal leaves the view; far round, the robot
stands between ball and goal). ``anywhere`` placements (for evaluating search behaviour) put
both anywhere on the field.

A placement is a robot pose on the field and a ball position on the floor. Samplers are seeded
and deterministic: the same seed gives the same placements in the same order.

Difficulty ``d`` in [0, 1] (the LEM knob): ``d = 0`` puts the ball close to the goal mouth, in
front of it, with the robot behind the ball looking at the goal; growing ``d`` moves the ball
further out and wider, the robot further from the ball and at a larger angle off the
ball-to-goal line. ``visible`` placements keep ball and goal both in view (checked on the exact
ground truth). ``turned`` placements turn the robot of a ``visible`` placement of the same
difficulty by ``+-(TURN_MIN + d * (TURN_MAX - TURN_MIN))`` times a uniform draw in [0.5, 1]
(random sign): about 20-40 degrees at ``d = 0``, up to 180 degrees at ``d = 1``. ``orbit``
placements rotate the robot's position about the ball by an angle drawn the same way and turn it
by the same angle, so the ball stays where it was in the image. Both remember where ball and
goal went out of view (``Placement.seen_sides``): the side each lies on after the move (left
when its bearing from the robot's heading is positive, counter-clockwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from lfe_vision.actions import Action
from lfe_vision.errors import ConfigError
from lfe_vision.vocabulary import PLACEMENT_KINDS
from sim_render.config import SceneConfig


@dataclass(frozen=True)
class Placement:
    """Robot pose (x, y, yaw) and ball position (x, y) on the floor; optional motor state.

    ``motor_action``: the action whose steady wheel speeds the motors already have at the start
    (None = standing still), so a trial can start with the motor state the robot would really have.
    ``seen_sides``: the sides (``Side`` values) ball and goal were last seen on before the start,
    for starts the robot reached by turning away from a view of both (``turned``, ``orbit``);
    None = nothing seen yet.
    ``seen_memory``: for starts the robot reached by driving (the trial runner's ``spun`` and
    ``detour`` starts), what it remembers there (the 11 columns of ``lfe_vision.memory``), and
    ``preroll_steps`` the control periods it drove to get there (search time).
    """

    robot_x: float
    robot_y: float
    robot_yaw: float
    ball_x: float
    ball_y: float
    motor_action: int | None = None
    seen_sides: tuple[int, int] | None = None
    seen_memory: tuple[float, ...] | None = None
    preroll_steps: int = 0

    @property
    def robot(self) -> np.ndarray:
        """(x, y, yaw)."""
        return np.array([self.robot_x, self.robot_y, self.robot_yaw])

    @property
    def ball(self) -> np.ndarray:
        """(x, y)."""
        return np.array([self.ball_x, self.ball_y])

    def to_dict(self) -> dict:
        """JSON-friendly dict; ``seen_*`` and ``preroll_steps`` only when set (as before)."""
        d = {
            "robot_x": self.robot_x,
            "robot_y": self.robot_y,
            "robot_yaw": self.robot_yaw,
            "ball_x": self.ball_x,
            "ball_y": self.ball_y,
            "motor_action": self.motor_action,
        }
        if self.seen_sides is not None:
            d["seen_sides"] = list(self.seen_sides)
        if self.seen_memory is not None:
            d["seen_memory"] = list(self.seen_memory)
        if self.preroll_steps:
            d["preroll_steps"] = self.preroll_steps
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Placement:
        """Inverse of ``to_dict``."""
        d = dict(d)
        sides = d.pop("seen_sides", None)
        memory = d.pop("seen_memory", None)
        return cls(
            **d,
            seen_sides=None if sides is None else (int(sides[0]), int(sides[1])),
            seen_memory=None if memory is None else tuple(float(v) for v in memory),
        )

    def with_motor(self, action: int | Action | None) -> Placement:
        """The same placement with motors already running ``action``."""
        return replace(self, motor_action=None if action is None else int(action))


#: Turn of ``turned`` placements at difficulty 0 and 1 (radians, before the [0.5, 1] draw).
TURN_MIN, TURN_MAX = np.radians(40.0), np.pi


def _wrap(a: np.ndarray | float) -> np.ndarray | float:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


class PlacementSampler:
    """Seeded sampler of ``visible`` or ``anywhere`` placements for one scene."""

    KINDS = PLACEMENT_KINDS

    def __init__(
        self,
        config: SceneConfig | None = None,
        kind: str = "visible",
        difficulty: float | tuple[float, float] = (0.0, 1.0),
    ) -> None:
        if kind not in self.KINDS:
            raise ConfigError(f"unknown placement kind {kind!r}; expected one of {self.KINDS}")
        lo, hi = (difficulty, difficulty) if np.isscalar(difficulty) else difficulty
        if not (0.0 <= lo <= hi <= 1.0):
            raise ConfigError(f"difficulty must lie in [0, 1] (lo <= hi), got {difficulty!r}")
        self.config = config or SceneConfig()
        self.kind = kind
        self.difficulty = (float(lo), float(hi))
        self._gt = None

    def _ground_truth(self):
        if self._gt is None:
            from sim_render.camera import GroundTruthCamera
            from sim_render.scene import load_scene

            self._gt = GroundTruthCamera(self.config, load_scene(self.config))
        return self._gt

    def sample(self, n: int, seed: int) -> list[Placement]:
        """``n`` placements from ``seed`` (deterministic)."""
        if n < 0:
            raise ConfigError(f"n must be >= 0, got {n}")
        rng = np.random.default_rng(seed)
        out: list[Placement] = []
        while len(out) < n:
            cand = self._candidates(rng, max(64, 2 * (n - len(out))))
            out.extend(cand[: n - len(out)])
        return out

    # -------------------------------------------------------------------------------------
    def _candidates(self, rng: np.random.Generator, m: int) -> list[Placement]:
        c = self.config
        fl, fw = 0.5 * c.field_length, 0.5 * c.field_width
        r = c.ball_radius
        robot_clear = 0.5 * math.hypot(c.robot_length, c.robot_width) + r + 0.03
        if self.kind == "anywhere":
            bx = rng.uniform(-fl + 0.3, fl - 0.3, m)
            by = rng.uniform(-fw + 0.3, fw - 0.3, m)
            rx = rng.uniform(-fl + 0.3, fl - 0.3, m)
            ry = rng.uniform(-fw + 0.3, fw - 0.3, m)
            yaw = rng.uniform(-np.pi, np.pi, m)
            ok = np.hypot(rx - bx, ry - by) > robot_clear + 0.05
        else:
            d = rng.uniform(*self.difficulty, m)
            gx = c.goal_line_x
            # Ball: distance from the goal centre and bearing off the goal's axis grow with d.
            dist = 0.35 + d * rng.uniform(0.0, 1.0, m) * (c.field_length * 0.55)
            bearing = rng.uniform(-1, 1, m) * (0.1 + 0.9 * d) * np.radians(60)
            bx = gx - dist * np.cos(bearing)
            by = dist * np.sin(bearing)
            # Robot: behind the ball on the goal-to-ball line, rotated off it by an angle that
            # grows with d, at a distance that grows with d; heading towards the ball, off by a
            # heading error that grows with d (rejection below keeps ball and goal in view).
            line = np.arctan2(by, bx - gx)  # direction from the goal centre to the ball
            off = rng.uniform(-1, 1, m) * d * np.radians(75)
            rdist = (
                robot_clear + 0.05 + d * rng.uniform(0.0, 1.0, m) * 1.3 + rng.uniform(0, 0.15, m)
            )
            rx = bx + rdist * np.cos(line + off)
            ry = by + rdist * np.sin(line + off)
            to_ball = np.arctan2(by - ry, bx - rx)
            yaw = _wrap(to_ball + rng.uniform(-1, 1, m) * np.radians(5.0 + 30.0 * d))
            ok = np.ones(m, dtype=bool)
        inside = (
            (np.abs(bx) < fl - r - 0.05)
            & (np.abs(by) < fw - r - 0.05)
            & (np.abs(rx) < fl - 0.2)
            & (np.abs(ry) < fw - 0.2)
        )
        ok &= inside
        if self.kind != "anywhere":
            gt = self._ground_truth().compute(
                np.stack([rx, ry, yaw], axis=1), np.stack([bx, by, np.full(m, r)], axis=1)
            )
            ok &= gt.ball_visible & gt.goal_visible
        if self.kind in ("turned", "orbit"):
            turn = (TURN_MIN + d * (TURN_MAX - TURN_MIN)) * rng.uniform(0.5, 1.0, m)
            turn *= np.where(rng.random(m) < 0.5, -1.0, 1.0)
            if self.kind == "orbit":  # rotate the robot's pose about the ball
                cos, sin = np.cos(turn), np.sin(turn)
                dx, dy = rx - bx, ry - by
                rx, ry = bx + cos * dx - sin * dy, by + sin * dx + cos * dy
                ok &= (np.abs(rx) < fl - 0.2) & (np.abs(ry) < fw - 0.2)
            yaw = _wrap(yaw + turn)
        idx = np.flatnonzero(ok)
        sides = [None] * m
        if self.kind in ("turned", "orbit"):
            ball_b = _wrap(np.arctan2(by - ry, bx - rx) - yaw)
            goal_b = _wrap(np.arctan2(-ry, c.goal_line_x - rx) - yaw)
            sides = [(_side(ball_b[i]), _side(goal_b[i])) for i in range(m)]
        return [
            Placement(
                float(rx[i]),
                float(ry[i]),
                float(yaw[i]),
                float(bx[i]),
                float(by[i]),
                seen_sides=sides[i],
            )
            for i in idx
        ]


def _side(bearing: float) -> int:
    """``Side`` of an object at ``bearing`` (rad, counter-clockwise from the heading)."""
    return -1 if bearing > 0 else 1  # Side.LEFT, Side.RIGHT
