"""``Perception``: one RGB frame in, the paper's feature vector out (Section 4).

Stages (each a function of its own module, testable alone):

1. colour filtering on a coarse grid (``masks``): red ball, blue goal, HSV boxes;
2. edge enhancement (``edges``): sub-pixel edge points of the outlines, refined at full
   resolution only near the coarse outline;
3. localising and counting edge points (``ball``, ``goal``): a perspective-exact circle fit to the
   ball's outline; the poles' axes, tops and bottoms and the crossbar's edges;
4. vector calculation (``vector``): ``Features`` with visibility; the side an object was last
   seen on comes from a ``SideTracker`` kept across frames;
5. optional Kalman smoothing (``smoothing``), off by default.

It works on any RGB frame (it never imports ``sim_render``). A frame that is not an
``(H, W, 3)`` uint8 array of the configured size raises ``PerceptionError``; a black, white, noisy
or empty frame is normal input and gives "not visible".

Example::

    perception = Perception()
    features = perception.extract(frame)         # stateful: last-seen sides, smoothing
    dbg = perception.debug(frame)                # masks, edge points, circle, pole segments
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from lfe_vision.errors import PerceptionError
from lfe_vision.features import Features, SideTracker
from lfe_vision.perception.ball import BallMeasurement, measure_ball
from lfe_vision.perception.config import PerceptionConfig
from lfe_vision.perception.goal import GoalMeasurement, measure_goal
from lfe_vision.perception.masks import CoarseGrid, coarse_masks, colour_masks
from lfe_vision.perception.smoothing import FeatureSmoother
from lfe_vision.perception.vector import features_from


def check_frame(frame: object, config: PerceptionConfig) -> np.ndarray:
    """Return ``frame`` as a C-contiguous (H, W, 3) uint8 array or raise ``PerceptionError``."""
    want = f"a uint8 RGB frame of shape ({config.image_height}, {config.image_width}, 3)"
    if frame is None:
        raise PerceptionError(f"expected {want}, got None")
    if not isinstance(frame, np.ndarray):
        raise PerceptionError(f"expected {want} (numpy array), got {type(frame).__name__}")
    if frame.dtype != np.uint8:
        extra = ""
        if frame.dtype.kind in "fc" and frame.size and not np.isfinite(frame).all():
            extra = " containing NaN or inf"
        raise PerceptionError(f"expected {want}, got {frame.dtype} {tuple(frame.shape)}{extra}")
    if frame.shape != (config.image_height, config.image_width, 3):
        raise PerceptionError(f"expected {want}, got uint8 {tuple(frame.shape)}")
    if not frame.flags.c_contiguous:
        frame = np.ascontiguousarray(frame)
    return frame


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class PerceptionDebug:
    """Every stage's output for one frame (for tools and tests; full-resolution masks included)."""

    features: Features
    ball: BallMeasurement
    goal: GoalMeasurement
    ball_mask: np.ndarray = field(repr=False)  # (H, W) uint8, full resolution
    goal_mask: np.ndarray = field(repr=False)
    coarse_ball: np.ndarray = field(repr=False)  # coarse grid masks
    coarse_goal: np.ndarray = field(repr=False)
    grid: CoarseGrid = field(repr=False)

    @property
    def edge_points(self) -> np.ndarray:
        """The ball's outline edge points (N, 2) in pixel coordinates (x, y)."""
        return self.ball.edge_points

    def ball_circle(self) -> tuple[float, float, float] | None:
        """The fitted ball as a circle (x, y, radius) in pixel coordinates, radius = size / 2."""
        fit = self.ball.fit
        if fit is None:
            return None
        return fit.u + 0.5 * self.grid.width, 0.5 * self.grid.height - fit.v, 0.5 * fit.size

    def ball_ellipse(self) -> tuple[float, float, float, float, float] | None:
        """The fitted silhouette (x, y, semi_major, semi_minor, angle in image rad) in pixels."""
        fit = self.ball.fit
        if fit is None:
            return None
        x, y, _ = self.ball_circle()  # type: ignore[misc]
        return x, y, fit.semi_major, fit.semi_minor, -fit.angle

    def pole_segments(self) -> list[tuple[tuple[float, float], tuple[float, float]]]:
        """Axis segments (top, bottom) in pixel coordinates of the visible poles."""
        return [p.segment() for p in self.goal.poles if p.visible]


class Perception:
    """The image pipeline with its per-sequence memory (last-seen sides, optional smoothing)."""

    def __init__(self, config: PerceptionConfig | None = None) -> None:
        self.config = config or PerceptionConfig()
        cfg = self.config
        self._grid = CoarseGrid.make(cfg.image_height, cfg.image_width, cfg.grid_step)
        self._sides = SideTracker()
        self._smoother = FeatureSmoother(cfg.smoothing) if cfg.smoothing.enabled else None

    def reset(self) -> None:
        """Forget the sequence (sides and smoothing): call at the start of an episode."""
        self._sides.reset()
        if self._smoother is not None:
            self._smoother.reset()

    def _measure(
        self, frame: np.ndarray, full: bool = False
    ) -> tuple[BallMeasurement, GoalMeasurement, tuple]:
        ball_c, goal_c = coarse_masks(frame, self.config, self._grid)
        ball = measure_ball(frame, ball_c, self._grid, self.config)
        goal = measure_goal(frame, goal_c, self._grid, self.config, occluder=ball_c, full=full)
        return ball, goal, (ball_c, goal_c)

    def measure(self, frame: np.ndarray) -> Features:
        """Features of one frame alone (no memory: sides from this frame, no smoothing)."""
        frame = check_frame(frame, self.config)
        ball, goal, _ = self._measure(frame)
        return features_from(ball, goal)

    def extract(self, frame: np.ndarray) -> Features:
        """Features of the next frame of a sequence: smoothed if configured, last-seen sides."""
        features = self.measure(frame)
        if self._smoother is not None:
            features = self._smoother.update(features)
        return self._sides.update(features)

    def extract_batch(
        self, frames: Iterable[np.ndarray], *, sequence: bool = False
    ) -> list[Features]:
        """Features of many frames: independent frames (``measure``) unless ``sequence``.

        With ``sequence=True`` the frames are one sequence from a fresh start (``reset`` then
        ``extract`` each), so sides are remembered and smoothing applies.
        """
        if isinstance(frames, np.ndarray) and frames.ndim != 4:
            raise PerceptionError(
                f"expected a batch of frames (N, {self.config.image_height}, "
                f"{self.config.image_width}, 3), got {frames.dtype} {tuple(frames.shape)}"
            )
        if not sequence:
            return [self.measure(f) for f in frames]
        self.reset()
        return [self.extract(f) for f in frames]

    def debug(self, frame: np.ndarray) -> PerceptionDebug:
        """Every stage's output for one frame (no memory); slower than ``measure``."""
        frame = check_frame(frame, self.config)
        ball, goal, (ball_c, goal_c) = self._measure(frame, full=True)
        masks = colour_masks(frame, self.config)
        return PerceptionDebug(
            features_from(ball, goal),
            ball,
            goal,
            masks.ball,
            masks.goal,
            ball_c,
            goal_c,
            self._grid,
        )


__all__ = ["Perception", "PerceptionDebug", "check_frame"]
