"""The pipeline's stages for one frame: logged to Rerun, or drawn on the frame itself.

``log_debug`` is used by ``lfe tune --rrd``; ``draw_perception`` by the PNG strip of ``lfe demo``.

Entities, all under ``prefix`` (default ``perception``), on the caller's current time:

- ``{prefix}/image``: the frame (JPEG unless ``jpeg_quality`` is None);
- ``{prefix}/image/ball_mask``, ``{prefix}/image/goal_mask``: full-resolution colour masks
  (``SegmentationImage``, drawn over the image);
- ``{prefix}/image/ball_edges``: the ball's edge points; ``{prefix}/image/ball_circle``: the
  fitted silhouette (a closed line strip); ``{prefix}/image/poles``: the poles' axis segments;
- ``{prefix}/features/<name>``: the five feature values (``Scalars``; NaN when not visible),
  and ``{prefix}/truth/<name>`` when a ground truth vector is given.
"""

from __future__ import annotations

import math

import numpy as np
import rerun as rr

from lfe_vision.features import FEATURE_NAMES
from lfe_vision.perception.pipeline import PerceptionDebug

#: The entity paths ``log_debug`` writes (below the prefix), for readers and tests.
ENTITIES = (
    "image",
    "image/ball_mask",
    "image/goal_mask",
    "image/ball_edges",
    "image/ball_circle",
    "image/poles",
    *(f"features/{n}" for n in FEATURE_NAMES),
)


def ellipse_strip(x: float, y: float, a: float, b: float, angle: float, n: int = 64) -> np.ndarray:
    """A closed polyline (n + 1, 2) of an ellipse in pixel coordinates (angle in image rad)."""
    t = np.linspace(0.0, 2.0 * math.pi, n + 1)
    ca, sa = math.cos(angle), math.sin(angle)
    ex, ey = a * np.cos(t), b * np.sin(t)
    return np.stack([x + ca * ex - sa * ey, y + sa * ex + ca * ey], axis=1)


def log_debug(
    rec: rr.RecordingStream,
    frame: np.ndarray,
    dbg: PerceptionDebug,
    *,
    truth: np.ndarray | None = None,
    prefix: str = "perception",
    jpeg_quality: int | None = 90,
) -> None:
    """Log one frame's stages (see the module docstring) to ``rec`` at its current time."""
    image = rr.Image(frame)
    rec.log(f"{prefix}/image", image.compress(jpeg_quality=jpeg_quality) if jpeg_quality else image)
    rec.log(
        f"{prefix}/image/ball_mask",
        rr.SegmentationImage((dbg.ball_mask > 0).astype(np.uint8), opacity=0.4),
    )
    rec.log(
        f"{prefix}/image/goal_mask",
        rr.SegmentationImage((dbg.goal_mask > 0).astype(np.uint8) * 2, opacity=0.4),
    )
    pts = dbg.edge_points
    rec.log(f"{prefix}/image/ball_edges", rr.Points2D(pts, radii=0.8, colors=[(255, 255, 0)]))
    ellipse = dbg.ball_ellipse()
    strips = [] if ellipse is None else [ellipse_strip(*ellipse)]
    rec.log(f"{prefix}/image/ball_circle", rr.LineStrips2D(strips, colors=[(0, 255, 255)]))
    segments = [np.array(s) for s in dbg.pole_segments()]
    rec.log(f"{prefix}/image/poles", rr.LineStrips2D(segments, colors=[(255, 0, 255)]))
    values = dbg.features.vector()
    for k, name in enumerate(FEATURE_NAMES):
        rec.log(f"{prefix}/features/{name}", rr.Scalars(float(values[k])))
        if truth is not None:
            rec.log(f"{prefix}/truth/{name}", rr.Scalars(float(truth[k])))


def draw_perception(
    frame: np.ndarray,
    dbg: PerceptionDebug,
    caption: tuple[str, ...] = (),
    *,
    scale: float = 1.0,
) -> np.ndarray:
    """A copy of the RGB ``frame`` with the perception drawn on it.

    The ball's fitted silhouette in cyan and the goal poles' axes in magenta, then the image
    resized by ``scale``, then ``caption`` lines in white on a darkened box at the top left (so
    that text stays legible on a small copy).
    """
    import cv2

    out = np.ascontiguousarray(frame, dtype=np.uint8).copy()
    ellipse = dbg.ball_ellipse()
    if ellipse is not None:
        pts = np.round(ellipse_strip(*ellipse)).astype(np.int32)
        cv2.polylines(out, [pts], True, (0, 255, 255), 2, cv2.LINE_AA)
    for top, bottom in dbg.pole_segments():
        a = tuple(int(round(v)) for v in top)
        b = tuple(int(round(v)) for v in bottom)
        cv2.line(out, a, b, (255, 0, 255), 3, cv2.LINE_AA)
    if scale != 1.0:
        h, w = out.shape[:2]
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        out = cv2.resize(out, size, interpolation=cv2.INTER_AREA)
    font = cv2.FONT_HERSHEY_SIMPLEX
    if caption:
        width = max(cv2.getTextSize(t, font, 0.4, 1)[0][0] for t in caption)
        box = out[: 6 + 16 * len(caption), : min(out.shape[1], width + 10)]
        box[:] = box // 3  # darkened under the text, so it reads on any background
    for k, text in enumerate(caption):
        cv2.putText(out, text, (5, 15 + 16 * k), font, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return out


__all__ = ["ENTITIES", "draw_perception", "ellipse_strip", "log_debug"]
