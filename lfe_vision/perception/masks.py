"""Colour filtering: HSV masks of the ball and the goal, at full resolution and on a coarse grid.

The pipeline detects on a coarse grid (every ``grid_step``-th pixel in both directions, plus the
last row and column so that a sliver at the right or bottom border is not missed) and refines the
outline at full resolution only near the coarse outline (``edges``). The full-resolution masks
(``colour_masks``) are for debugging, tuning and tests.

Masks are uint8 images with 255 for "in the colour box" and 0 elsewhere (OpenCV's convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lfe_vision.perception.config import HsvRange, PerceptionConfig


def to_hsv(rgb: np.ndarray) -> np.ndarray:
    """8-bit HSV (OpenCV ranges: H 0..179, S and V 0..255) of an RGB uint8 image (..., 3)."""
    if rgb.ndim == 3:
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    return cv2.cvtColor(np.ascontiguousarray(rgb).reshape(-1, 1, 3), cv2.COLOR_RGB2HSV).reshape(
        rgb.shape
    )


def hsv_mask(hsv: np.ndarray, colour: HsvRange) -> np.ndarray:
    """uint8 mask (255 inside) of an HSV image (H, W, 3) for one colour box (hue may wrap)."""
    (lo, hi), *rest = colour.cv_bounds
    mask = cv2.inRange(hsv, lo, hi)
    for lo, hi in rest:
        mask |= cv2.inRange(hsv, lo, hi)
    return mask


def classify(rgb: np.ndarray, colour: HsvRange) -> np.ndarray:
    """Boolean "in the colour box" for RGB uint8 pixels of any shape (..., 3).

    Narrow regions and pixel lists are converted as one long row: OpenCV's vectorised colour
    conversion then runs on full-width chunks (several times faster than a narrow image).
    """
    if rgb.ndim == 3 and rgb.shape[1] >= 64:
        return hsv_mask(cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV), colour) > 0
    row = np.ascontiguousarray(rgb).reshape(1, -1, 3)
    return (hsv_mask(cv2.cvtColor(row, cv2.COLOR_RGB2HSV), colour) > 0).reshape(rgb.shape[:-1])


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class ColourMasks:
    """Full-resolution masks of one frame (uint8, 255 = in the colour box)."""

    ball: np.ndarray
    goal: np.ndarray


def colour_masks(frame: np.ndarray, config: PerceptionConfig) -> ColourMasks:
    """Full-resolution ball and goal masks of an RGB frame (H, W, 3) uint8."""
    hsv = to_hsv(frame)
    return ColourMasks(hsv_mask(hsv, config.ball_hsv), hsv_mask(hsv, config.goal_hsv))


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class CoarseGrid:
    """The detection grid: full-resolution row and column indices of the coarse samples.

    ``rows = 0, s, 2s, ...`` plus ``H - 1`` when that is not already a sample; the same for
    ``cols``. Coarse pixel ``(i, j)`` is full-resolution pixel ``(rows[i], cols[j])``.
    """

    step: int
    height: int
    width: int
    rows: np.ndarray
    cols: np.ndarray

    @classmethod
    def make(cls, height: int, width: int, step: int) -> CoarseGrid:
        """The grid for a frame of ``height`` x ``width`` and sample ``step``."""

        def axis(n: int) -> np.ndarray:
            idx = np.arange(0, n, step)
            return idx if idx[-1] == n - 1 else np.append(idx, n - 1)

        return cls(step, height, width, axis(height), axis(width))

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the coarse image."""
        return len(self.rows), len(self.cols)

    def sample(self, frame: np.ndarray) -> np.ndarray:
        """The coarse image (len(rows), len(cols), 3): nearest samples, no averaging."""
        s, h, w = self.step, self.height, self.width
        if s == 1:
            return frame
        nr, nc = h // s, w // s
        if nr * s != h or nc * s != w:
            return frame[np.ix_(self.rows, self.cols)]
        out = np.empty(self.shape + (3,), dtype=np.uint8)
        # cv2.resize INTER_NEAREST samples src = dst * s exactly when the sizes divide; the
        # last column and row (W - 1, H - 1) are appended by slicing.
        cv2.resize(frame, (nc, nr), dst=out[:nr, :nc], interpolation=cv2.INTER_NEAREST)
        if len(self.cols) > nc:
            out[:nr, nc] = frame[0:h:s, w - 1]
        if len(self.rows) > nr:
            out[nr, :nc] = frame[h - 1, 0:w:s]
            out[nr, nc:] = frame[h - 1, w - 1]
        return out


def coarse_masks(
    frame: np.ndarray, config: PerceptionConfig, grid: CoarseGrid
) -> tuple[np.ndarray, np.ndarray]:
    """Ball and goal masks (uint8) on the coarse grid."""
    hsv = to_hsv(grid.sample(frame))
    return hsv_mask(hsv, config.ball_hsv), hsv_mask(hsv, config.goal_hsv)


__all__ = [
    "CoarseGrid",
    "ColourMasks",
    "classify",
    "coarse_masks",
    "colour_masks",
    "hsv_mask",
    "to_hsv",
]
