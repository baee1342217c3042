"""Edge enhancement: sub-pixel edge points of a colour blob's outline.

An edge point is the midpoint of a pixel edge ("crack") between a pixel inside the colour box and
its 4-neighbour outside it. In continuous pixel coordinates (pixel ``(r, c)`` covers
``[c, c+1] x [r, r+1]``) a crack between columns ``c-1`` and ``c`` of row ``r`` is the point
``(x, y) = (c, r + 0.5)``. For a rasterised shape (a pixel is inside when its centre is), the
true outline crosses the segment between the two pixel centres, so the crack's midpoint is
unbiased with an error of at most half a pixel along that row or column. No crack is reported
against the image border: a blob cut by the border only has edge points where it is really seen.

``outline_points`` finds the outer cracks of a blob from scan lines: for every scanned row (and
column) of a region, the crack before its first inside pixel and the one after its last. Only a
few scan lines of the full-resolution image are ever classified, and holes or inner edges (a
highlight, a clipped near surface) never produce edge points.
"""

from __future__ import annotations

import numpy as np


def crack_points(mask: np.ndarray, *, x0: float = 0.0, y0: float = 0.0) -> np.ndarray:
    """Edge points (N, 2) = (x, y) of a full-resolution mask (offset by ``x0``, ``y0``).

    Args:
        mask: (H, W) boolean or uint8 (non-zero = inside) mask.
        x0: column of ``mask[:, 0]`` in the frame (for a region of interest).
        y0: row of ``mask[0, :]`` in the frame.
    """
    m = np.asarray(mask) != 0
    # Horizontal neighbours (r, c-1) / (r, c) differ -> crack at (c, r + 0.5).
    r, c = np.nonzero(m[:, 1:] != m[:, :-1])
    xs_h = c + 1.0 + x0
    ys_h = r + 0.5 + y0
    # Vertical neighbours (r-1, c) / (r, c) differ -> crack at (c + 0.5, r).
    r2, c2 = np.nonzero(m[1:, :] != m[:-1, :])
    xs_v = c2 + 0.5 + x0
    ys_v = r2 + 1.0 + y0
    return np.stack([np.concatenate([xs_h, xs_v]), np.concatenate([ys_h, ys_v])], axis=1)


def outline_points(
    inside_rows: np.ndarray,
    inside_cols: np.ndarray,
    x0: int,
    y0: int,
    step: int,
    width: int,
    height: int,
) -> np.ndarray:
    """Outer edge points (N, 2) = (x, y) of a blob scanned along rows and columns.

    ``inside_rows`` (R, w): the region's every ``step``-th row (from ``y0``), full width from
    ``x0``; ``inside_cols`` (h, C): its every ``step``-th column, full height. Each scan line
    gives its first and last inside pixel's outer crack, except against the image border, so
    holes and inner edges never count.
    """
    nr, w = inside_rows.shape
    h, nc = inside_cols.shape
    has_r = inside_rows.any(axis=1)
    has_c = inside_cols.any(axis=0)
    # First inside pixel -> crack at its left/top edge; last -> crack after it.
    left = x0 + inside_rows.argmax(axis=1)
    right = (x0 + w) - inside_rows[:, ::-1].argmax(axis=1)
    top = y0 + inside_cols.argmax(axis=0)
    bottom = (y0 + h) - inside_cols[::-1].argmax(axis=0)
    y_rows = y0 + step * np.arange(nr) + 0.5
    x_cols = x0 + step * np.arange(nc) + 0.5
    xs = np.concatenate([left, right, x_cols, x_cols])
    ys = np.concatenate([y_rows, y_rows, top, bottom])
    ok = np.concatenate(
        [has_r & (left > 0), has_r & (right < width), has_c & (top > 0), has_c & (bottom < height)]
    )
    out = np.empty((int(np.count_nonzero(ok)), 2))
    out[:, 0] = xs[ok]
    out[:, 1] = ys[ok]
    return out


__all__ = ["crack_points", "outline_points"]
