"""sim_render: the MuJoCo soccer scene, off-screen rendering, exact ground truth, fast trials."""

from sim_render import gl as _gl  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from sim_render.config import SceneConfig
from sim_render.placement import Placement, PlacementSampler
from sim_render.sim import Outcome, SoccerSim, StepResult

__all__ = ["Outcome", "Placement", "PlacementSampler", "SceneConfig", "SoccerSim", "StepResult"]
