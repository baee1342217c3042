"""The scripted yardstick: a controller that knows the true positions (never used by learners).

It shows the task is solvable with the nine actions within the step limit; without that no
learner can be judged. Vectorised over a batch of worlds. The plan, per world and period:

1. Aim point ``G`` = goal centre on the goal line. Approach point ``T`` = ``approach`` metres
   behind the ball on the line from ``G`` through the ball.
2. If the robot is on the goal side of the ball (it would hit the ball the wrong way), go to a
   detour point beside the ball first, on the robot's side.
3. Far from ``T`` or badly aligned: drive to ``T``. Behind the ball and aligned with the
   ball-to-goal line: push, steering at a point just behind the ball's centre on that line.
4. Steering with the discrete actions: spin when the heading error is large, arc (one wheel
   stopped) when it is moderate, straight ahead when small.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfe_vision.actions import Action
from sim_render.config import SceneConfig
from sim_render.sim import wrap_angle


@dataclass(frozen=True)
class YardstickParams:
    """Tuning of the scripted controller."""

    approach: float = 0.4  # m behind the ball centre to line up
    clearance: float = 0.32  # m: a path to the approach point closer than this to the ball detours
    detour: float = 0.45  # m beside the ball for the detour point
    align_tol: float = 0.3  # rad: heading off the ball-goal line still good for pushing
    line_tol: float = 0.1  # m: lateral offset from the ball-goal line still good for pushing
    arrive_tol: float = 0.1  # m: the approach point counts as reached
    push_gain: float = 1.5  # heading correction while pushing, per rad of misalignment
    spin_above: float = 0.6  # rad heading error above which the robot spins in place
    arc_above: float = 0.12  # rad heading error above which the robot arcs


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(
        np.einsum("ni,ni->n", p - a, ab) / np.maximum(np.einsum("ni,ni->n", ab, ab), 1e-12), 0, 1
    )
    return np.linalg.norm(a + t[:, None] * ab - p, axis=1)


class YardstickController:
    """Chooses one of the nine actions per world from true robot poses and ball positions."""

    def __init__(
        self, config: SceneConfig | None = None, params: YardstickParams | None = None
    ) -> None:
        self.config = config or SceneConfig()
        self.params = params or YardstickParams()

    def act(self, robot: np.ndarray, ball: np.ndarray) -> np.ndarray:
        """Actions (N,) for robot poses (N, 3) and ball centres (N, 2 or 3)."""
        p, cfg = self.params, self.config
        robot = np.atleast_2d(robot)
        ball = np.atleast_2d(ball)[:, :2]
        pos, yaw = robot[:, :2], robot[:, 2]
        aim = np.array([cfg.goal_line_x + 0.3, 0.0])  # a point behind the middle of the mouth
        to_aim = aim - ball
        dirg = to_aim / np.maximum(np.linalg.norm(to_aim, axis=1, keepdims=True), 1e-9)
        approach = ball - p.approach * dirg
        rel = pos - ball
        along = np.einsum("ni,ni->n", rel, dirg)  # < 0: robot behind the ball
        lateral = rel[:, 0] * dirg[:, 1] - rel[:, 1] * dirg[:, 0]  # signed offset from the line
        line_angle = np.arctan2(dirg[:, 1], dirg[:, 0])
        on_line = (along < 0) & (np.abs(lateral) < p.line_tol)
        aligned = np.abs(wrap_angle(yaw - line_angle)) < p.align_tol
        pushing = on_line & aligned
        # Default: go to the approach point, via a detour point beside the ball when the
        # straight path passes too close to it.
        waypoint = approach.copy()
        blocked = _point_segment_distance(ball, pos, approach) < p.clearance
        side = np.where(lateral >= 0, 1.0, -1.0)
        perp = np.stack([dirg[:, 1], -dirg[:, 0]], axis=1) * side[:, None]  # towards the robot
        detour = ball + p.detour * perp - 0.15 * dirg
        waypoint[blocked] = detour[blocked]
        desired = np.arctan2(waypoint[:, 1] - pos[:, 1], waypoint[:, 0] - pos[:, 0])
        # At the approach point (or already on the line): turn to face along the line.
        arrived = (np.linalg.norm(pos - approach, axis=1) < p.arrive_tol) | on_line
        desired = np.where(arrived, line_angle, desired)
        # Pushing: head at the ball, corrected towards the ball-goal line.
        to_ball = np.arctan2(-rel[:, 1], -rel[:, 0])
        corr = np.clip(p.push_gain * wrap_angle(line_angle - to_ball), -0.5, 0.5)
        desired = np.where(pushing, to_ball + corr, desired)
        err = wrap_angle(desired - yaw)
        act = np.full(len(robot), int(Action.FF))
        left = err > 0
        arc = np.abs(err) > p.arc_above
        spin = (np.abs(err) > p.spin_above) | (arrived & ~pushing & arc)
        act[arc & left] = int(Action.SF)
        act[arc & ~left] = int(Action.FS)
        act[spin & left] = int(Action.BF)
        act[spin & ~left] = int(Action.FB)
        return act


def run_yardstick(
    placements: list,
    *,
    config: SceneConfig | None = None,
    params: YardstickParams | None = None,
    seeds: list[int] | None = None,
) -> dict:
    """Run the yardstick from every placement to the end; return outcomes and steps."""
    from sim_render.batch import BatchSim

    cfg = config or SceneConfig()
    ctl = YardstickController(cfg, params)
    with BatchSim(cfg) as sim:
        sim.reset(placements, seeds)
        while sim.active.any():
            sim.step(ctl.act(sim.robot, sim.ball))
        outcome, steps = sim.outcome.copy(), sim.steps.copy()
    from sim_render.sim import Outcome

    scored = outcome == int(Outcome.SCORED)
    return {
        "n": len(placements),
        "success_rate": float(scored.mean()) if len(placements) else float("nan"),
        "mean_steps_scored": float(steps[scored].mean()) if scored.any() else float("nan"),
        "outcomes": {
            o.name: int((outcome == int(o)).sum()) for o in Outcome if o is not Outcome.RUNNING
        },
        "outcome": outcome,
        "steps": steps,
    }
