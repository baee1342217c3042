"""A generic detector to compare the pipeline with: ``cv2.HoughCircles`` and contours.

What one would write first with OpenCV: full-frame HSV masks (the same colour boxes as the
pipeline), the ball as the strongest Hough circle of the (blurred) red mask, the goal as the
bounding box of the blue contours with its left and right end columns standing for the poles.
No sub-pixel edges, no perspective, no border handling: the benchmark's yardstick for speed and
accuracy (``lfe bench perception``).
"""

from __future__ import annotations

import cv2
import numpy as np

from lfe_vision.features import Features, Side
from lfe_vision.perception.config import PerceptionConfig
from lfe_vision.perception.masks import colour_masks
from lfe_vision.perception.pipeline import check_frame

NAN = float("nan")


class HoughBaseline:
    """``extract(frame) -> Features`` with HoughCircles (ball) and contours (goal).

    Args:
        config: colour boxes and sizes (the pipeline's ``PerceptionConfig``).
        end_fraction: width fraction of the goal's bounding box at each end taken as a pole.
    """

    def __init__(
        self, config: PerceptionConfig | None = None, *, end_fraction: float = 0.05
    ) -> None:
        self.config = config or PerceptionConfig()
        self.end_fraction = end_fraction

    def _ball(self, mask: np.ndarray) -> tuple[float, float]:
        if cv2.countNonZero(mask) < self.config.min_ball_area:
            return NAN, NAN
        blurred = cv2.GaussianBlur(mask, (5, 5), 1.5)
        circles = cv2.HoughCircles(
            blurred,
            cv2.HOUGH_GRADIENT,
            dp=1.5,
            minDist=1000,
            param1=100,
            param2=15,
            minRadius=3,
            maxRadius=400,
        )
        if circles is None:
            return NAN, NAN
        x, _, r = (float(v) for v in circles[0, 0])  # strongest first
        return 2.0 * r, x + 0.5 - 0.5 * self.config.image_width

    def _goal(self, mask: np.ndarray) -> tuple[float, float, float]:
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        contours = [c for c in contours if cv2.contourArea(c) >= 4.0]
        if not contours:
            return NAN, NAN, NAN
        x, y, w, h = cv2.boundingRect(np.concatenate(contours))
        k = max(1, int(round(self.end_fraction * w)))
        half = 0.5 * self.config.image_width
        ends = []
        for x0 in (x, x + w - k):
            rows = np.flatnonzero(mask[y : y + h, x0 : x0 + k].any(axis=1))
            height = float(rows[-1] - rows[0] + 1) if len(rows) else 0.0
            ends.append((x0 + 0.5 * k - half, height))
        (u_l, h_l), (u_r, h_r) = ends
        size = 0.5 * (h_l + h_r)
        if size <= 0:
            return NAN, NAN, NAN
        return size, 0.5 * (u_l + u_r), float(np.clip((h_l - h_r) / size, -1.0, 1.0))

    def extract(self, frame: np.ndarray) -> Features:
        """Features of one frame (sides from this frame only)."""
        frame = check_frame(frame, self.config)
        masks = colour_masks(frame, self.config)
        size, pos = self._ball(masks.ball)
        g = self._goal(masks.goal)
        ball_visible = bool(np.isfinite(size))
        goal_visible = bool(np.isfinite(g[0]))
        return Features(
            size,
            pos,
            *g,
            ball_visible=ball_visible,
            goal_visible=goal_visible,
            ball_side=Side.of(pos) if ball_visible else Side.UNKNOWN,
            goal_side=Side.of(g[1]) if goal_visible else Side.UNKNOWN,
        )


__all__ = ["HoughBaseline"]
