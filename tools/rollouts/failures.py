"""Where a policy's episodes fail: success by start view kind, distance and angle.

Runs the fast closed loop (``policy_eval.run_policy_fast``, exact features) from the given
placements and breaks the outcomes down by what the start looked like:

- ``view``: which objects the robot saw at its start (both, ball only, goal only, neither);
- ``ball_distance``: robot-to-ball distance bins (m);
- ``approach``: the angle at the ball between the robot and the goal centre, in bins:
  near 180 degrees the robot stands behind the ball on the ball-to-goal line (the easy case);
  near 0 it stands between ball and goal (it must go round the ball first).

Each bin reports episodes, successes, success rate and the failure causes.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from sim_render.config import SceneConfig
from sim_render.placement import Placement
from sim_render.sim import Outcome

#: Bin edges of the breakdown.
DISTANCE_BINS = (0.0, 0.5, 1.0, 2.0, np.inf)
APPROACH_BINS = (0.0, 60.0, 120.0, 180.0)
VIEW_NAMES = ("both", "ball", "goal", "none")


def failure_breakdown(
    policy: Any,
    placements: list[Placement],
    *,
    config: SceneConfig | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Success of the vectorised rule ``policy`` by start view, distance and angle."""
    from lfe_tools.rollouts.policy_eval import run_policy_fast
    from sim_render.camera import GroundTruthCamera
    from sim_render.scene import load_scene

    cfg = config or SceneConfig()
    res = run_policy_fast(policy, placements, config=cfg, seed=seed)
    scored = res["outcome"] == int(Outcome.SCORED)
    causes = np.array([Outcome(int(o)).name for o in res["outcome"]])
    robot = np.array([p.robot for p in placements])
    ball = np.array([[p.ball_x, p.ball_y, cfg.ball_radius] for p in placements])
    gt = GroundTruthCamera(cfg, load_scene(cfg)).compute(robot, ball)
    view = np.select(
        [gt.ball_visible & gt.goal_visible, gt.ball_visible, gt.goal_visible], [0, 1, 2], 3
    )
    dist = np.hypot(robot[:, 0] - ball[:, 0], robot[:, 1] - ball[:, 1])
    to_robot = np.arctan2(robot[:, 1] - ball[:, 1], robot[:, 0] - ball[:, 0])
    to_goal = np.arctan2(-ball[:, 1], cfg.goal_line_x - ball[:, 0])
    approach = np.degrees(np.abs((to_robot - to_goal + np.pi) % (2 * np.pi) - np.pi))
    approach = np.minimum(approach, 179.999)  # 180 itself falls in the last bin

    def bins(values: np.ndarray, edges: tuple[float, ...], unit: str) -> list[dict[str, Any]]:
        out = []
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            sel = (values >= lo) & (values < hi)
            out.append({"bin": f"{lo:g}-{hi:g} {unit}".replace("inf", "..."), **_cell(sel)})
        return out

    def _cell(sel: np.ndarray) -> dict[str, Any]:
        n = int(sel.sum())
        return {
            "episodes": n,
            "successes": int(scored[sel].sum()),
            "success_rate": float(scored[sel].mean()) if n else None,
            "failure_causes": dict(Counter(causes[sel & ~scored].tolist())),
        }

    return {
        "episodes": len(placements),
        "success_rate": float(scored.mean()) if len(placements) else None,
        "view": [{"bin": name, **_cell(view == v)} for v, name in enumerate(VIEW_NAMES)],
        "ball_distance": bins(dist, DISTANCE_BINS, "m"),
        "approach": bins(approach, APPROACH_BINS, "deg"),
    }
