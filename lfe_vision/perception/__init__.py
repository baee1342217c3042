"""The image pipeline: a 512x480 RGB frame to the paper's 5-D feature vector (Section 4).

``Perception(config).extract(frame) -> Features``; the stages (colour masks, edge points, ball
and goal measurement, vector calculation, Kalman smoothing) are importable on their own. See
``pipeline`` for the overview.

Public: what ``__all__`` lists. The entry points are ``Perception`` and ``PerceptionConfig``
(with ``HsvRange``, ``SmoothingConfig``); the rest are the pipeline's stages and their
measurements (``measure_ball``, ``measure_goal``, ``colour_masks``...), the Hough baseline,
colour tuning (``fit_colours``) and the error tables of ``evaluate``. ``viz`` (Rerun logging)
is not imported here, to keep ``import lfe_vision.perception`` light.
"""

from lfe_vision.perception.ball import (
    BallFit,
    BallMeasurement,
    fit_circle,
    fit_sphere,
    measure_ball,
)
from lfe_vision.perception.baseline import HoughBaseline
from lfe_vision.perception.config import HsvRange, PerceptionConfig, SmoothingConfig
from lfe_vision.perception.edges import crack_points, outline_points
from lfe_vision.perception.evaluate import error_table, visibility_agreement
from lfe_vision.perception.goal import (
    CrossbarMeasurement,
    GoalEnd,
    GoalMeasurement,
    PoleMeasurement,
    measure_goal,
    split_goal,
)
from lfe_vision.perception.masks import CoarseGrid, classify, coarse_masks, colour_masks
from lfe_vision.perception.pipeline import Perception, PerceptionDebug, check_frame
from lfe_vision.perception.smoothing import FeatureSmoother
from lfe_vision.perception.tuning import fit_colours, fit_hsv_range
from lfe_vision.perception.vector import features_from

__all__ = [
    "BallFit",
    "BallMeasurement",
    "CoarseGrid",
    "CrossbarMeasurement",
    "FeatureSmoother",
    "GoalEnd",
    "GoalMeasurement",
    "HoughBaseline",
    "HsvRange",
    "Perception",
    "PerceptionConfig",
    "PerceptionDebug",
    "PoleMeasurement",
    "SmoothingConfig",
    "check_frame",
    "classify",
    "coarse_masks",
    "colour_masks",
    "crack_points",
    "error_table",
    "features_from",
    "fit_circle",
    "fit_colours",
    "fit_hsv_range",
    "fit_sphere",
    "measure_ball",
    "measure_goal",
    "outline_points",
    "split_goal",
    "visibility_agreement",
]
