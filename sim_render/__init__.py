"""sim_render: the MuJoCo soccer scene, off-screen rendering, exact ground truth, fast trials.

Importing it registers the Gymnasium ids ``lfe_vision/Shoot-v0``, ``lfe_vision/ShootPixels-v0``
and ``lfe_vision/ShootPerceived-v0`` (``sim_render.envs``; see ``docs/environment.md``).
"""

from sim_render import envs as _envs  # noqa: F401  (Gymnasium registration, entry-point strings)
from sim_render import gl as _gl  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from sim_render.config import SceneConfig
from sim_render.placement import Placement, PlacementSampler
from sim_render.sim import Outcome, SoccerSim, StepResult

__all__ = ["Outcome", "Placement", "PlacementSampler", "SceneConfig", "SoccerSim", "StepResult"]
