"""Goal measurement: the blue goal's two poles (or its visible ends) and its crossbar.

Topology on the coarse grid, measurements at full resolution:

1. Split (``split_goal``): poles and crossbar are about equally thick (``w = 2 A / P`` of the
   coarse goal mask); goal pixels in horizontal runs of at least ``pole_run_ratio * w + 1``
   samples (a morphological opening with a line) are crossbar, the rest pole pixels. Connected
   groups of pole pixels at least two samples tall and taller than wide are pole candidates.
2. Each pole is measured in one full-resolution region around it: its top and bottom are the
   first and last rows with goal pixels (the top through the crossbar band, where pole and bar
   meet); the left and right cracks of every body row give its centre, and a least-squares line
   ``x = x0 + k y`` through the centres is the pole's axis (poles lean by up to ~20 deg with the
   camera's tilt). A pole cut by the image border takes its axis from its inner edge and its
   width (from rows inside the image, else the crossbar's thickness - the crossbar is as thick
   as a pole is wide); when it leaves the image sideways, its top is where the axis meets the
   crossbar's top edge, else ``pole_aspect`` widths above its bottom. A pole whose bottom ends on
   the ball is hidden behind it and is completed the same way (``complete_poles``).
3. The crossbar's top and bottom edges are lines through full-resolution cracks of its columns;
   its vertical extent at the border columns ``u = -W/2`` and ``u = +W/2`` stands in for a pole
   outside the image (as ``lfe_vision.features`` defines), on the side where most of
   the crossbar is.

Per pole (in centred coordinates, v up): ``top`` and ``bottom`` v of the visible extent, height
``top - bottom``, ``u`` of the axis at the middle of that extent. A pole is visible when it is at
least ``min_pole_height`` (and 1.5 widths) tall and its axis at mid-height lies inside the image.
The goal is visible when a pole is, or the crossbar shows at least ``min_crossbar_length`` px
along u. The two ends used for the features are ordered by u (left = smaller u).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import cv2
import numpy as np

from lfe_vision.perception.config import PerceptionConfig
from lfe_vision.perception.masks import CoarseGrid, classify

NAN = float("nan")
#: Smallest share of goal-coloured pixels along a pole's fitted axis (or through the middle of
#: the crossbar's fitted band) for it to count as visible. A real pole or crossbar is solid
#: (about 1, also under pixel noise of sigma 20 and blur of 3 px); a "pole" found in a blob of
#: noise holds about the share of noise pixels in the colour box by chance. See
#: docs/perception.md, "Pure noise".
MIN_GOAL_FILL = 0.5
#: A pole whole in view is visible only when at least this share of the height the floor prior
#: (``PerceptionConfig.pole_floor``) gives where it stands: a speck of noise or a short blue
#: thing is far shorter, a pole whose bottom is hidden behind the ball still about as tall as
#: the prior at its visible bottom. No check without the prior.
MIN_PRIOR_HEIGHT = 0.5
#: ... and, at its thinnest rows, at most this many times as wide as that height over
#: ``pole_aspect``: a squat blue bag or robot standing there is 2-3 times as wide as a pole (a
#: pole's measured width is within a pixel, a third of the thinnest poles').
MAX_PRIOR_WIDTH = 2.0


@dataclass(frozen=True)
class PoleMeasurement:
    """One pole (candidate) in the image.

    ``x0, k``: its axis ``x = x0 + k * y`` in continuous pixel coordinates; ``y_top``/``y_bottom``:
    rows (continuous) of its visible top and bottom; ``u``/``top``/``bottom`` the same in centred
    coordinates. ``border``: -1 / +1 when the pole is cut by the left / right image border.
    """

    x0: float
    k: float
    y_top: float
    y_bottom: float
    width: float
    border: int
    u: float
    top: float
    bottom: float
    visible: bool
    fill: float = NAN  # share of goal-coloured pixels along the axis (``MIN_GOAL_FILL``)

    @property
    def height(self) -> float:
        """Visible height in px."""
        return self.top - self.bottom

    def segment(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The axis from top to bottom in pixel coordinates ((x, y), (x, y))."""
        return (
            (self.x0 + self.k * self.y_top, self.y_top),
            (self.x0 + self.k * self.y_bottom, self.y_bottom),
        )


@dataclass(frozen=True)
class CrossbarMeasurement:
    """The crossbar: visible extent, edge lines ``y = a + b x`` and heights at the borders."""

    visible: bool
    x_min: float
    x_max: float
    top_line: tuple[float, float]
    bottom_line: tuple[float, float]
    touches_left: bool
    touches_right: bool
    left_height: float  # vertical extent (px) at u = -W/2 (NaN when unknown)
    right_height: float  # at u = +W/2
    fill: float = NAN  # share of goal-coloured pixels through the band's middle

    @property
    def length(self) -> float:
        """Visible length along x (px)."""
        return self.x_max - self.x_min

    def height_at(self, x: float) -> float:
        """Vertical extent predicted by the edge lines at column position ``x``."""
        (at, bt), (ab, bb) = self.top_line, self.bottom_line
        return (ab + bb * x) - (at + bt * x)


@dataclass(frozen=True)
class GoalEnd:
    """One end of the goal used for the features: a visible pole or a crossbar stand-in."""

    u: float
    height: float
    kind: str  # "pole" or "crossbar"


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class GoalMeasurement:
    """What the goal stage found."""

    visible: bool
    ends: tuple[GoalEnd, GoalEnd] | None  # (left, right) by u
    poles: tuple[PoleMeasurement, ...] = ()
    crossbar: CrossbarMeasurement | None = None
    pole_mask: np.ndarray | None = field(default=None, repr=False)  # coarse pole pixels (crop)
    crop: tuple[int, int, int, int] | None = None  # coarse crop (i0, i1, j0, j1)

    @classmethod
    def none(cls) -> GoalMeasurement:
        """No goal in the frame."""
        return cls(False, None)


# ------------------------------------------------------------------------------------------
def split_goal(mask: np.ndarray, ratio: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Split a (coarse) goal mask into crossbar and pole pixels.

    The crossbar is a long, lying band; poles are upright and about as wide as the crossbar is
    thick. That common thickness is estimated as ``w = 2 A / P`` (area over half the perimeter,
    counted in pixel edges: exact for long bands); pixels in horizontal runs of at least
    ``L >= ratio * w + 1`` (odd; a morphological opening with an ``L x 1`` line) are crossbar, the
    rest are pole pixels.

    Returns:
        (crossbar, poles, w): uint8 masks (255 = set) and the thickness in mask pixels.
    """
    area = cv2.countNonZero(mask)
    # Perimeter in pixel edges: changes along rows and columns, plus set pixels on the edges.
    cracks = (
        cv2.countNonZero(cv2.absdiff(mask[:, 1:], mask[:, :-1]))
        + cv2.countNonZero(cv2.absdiff(mask[1:], mask[:-1]))
        + cv2.countNonZero(mask[:, 0])
        + cv2.countNonZero(mask[:, -1])
        + cv2.countNonZero(mask[0])
        + cv2.countNonZero(mask[-1])
    )
    width = 2.0 * area / max(cracks, 1)
    h, w = mask.shape
    length = 2 * max(1, int(math.ceil(0.5 * ratio * width))) + 1  # odd: a centred kernel
    if length > w - 2:
        # Nothing can be that much wider than the thickness: the mask is one upright piece
        # (taller than wide: all pole) or one lying band (all crossbar, e.g. near the goal).
        if h >= w:
            return np.zeros_like(mask), mask.copy(), width
        return mask.copy(), np.zeros_like(mask), width
    # Outside the mask counts as empty (OpenCV's default border would extend runs past it).
    bar = cv2.morphologyEx(
        mask,
        cv2.MORPH_OPEN,
        np.ones((1, length), np.uint8),
        borderType=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    return bar, cv2.subtract(mask, bar), width


def _line(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares ``y = a + b x``: ``b = cov(x, y) / var(x)``, ``a = mean(y) - b mean(x)``."""
    n = len(x)
    if n == 0:
        return NAN, 0.0
    mx = float(x.sum()) / n
    dx = x - mx
    sxx = float(dx @ dx)
    my = float(y.sum()) / n
    if sxx < 1e-9:
        return my, 0.0
    b = float(dx @ y) / sxx
    return my - b * mx, b


def _vertical_extent(m: np.ndarray, i: int, j: int, up: bool) -> int:
    """Last row reached from (i, j) going up (or down) column j while ``m`` stays set."""
    col = m[:i, j][::-1] if up else m[i + 1 :, j]
    gap = np.flatnonzero(col == 0)
    n = len(col) if len(gap) == 0 else int(gap[0])
    return i - n if up else i + n


@lru_cache(maxsize=8)
def _row_base(height: int, width: int, step: int) -> np.ndarray:
    """``clip(r, 0, H - 1) * W`` for rows ``r = -step .. H + step`` (index ``r + step``)."""
    return np.clip(np.arange(-step, height + 2 * step), 0, height - 1) * width


class _Context:
    """Frame, grid and config shared by the goal helpers."""

    def __init__(self, frame: np.ndarray, grid: CoarseGrid, config: PerceptionConfig) -> None:
        self.frame = frame
        self.grid = grid
        self.config = config
        self.width = grid.width
        self.height = grid.height
        self.flat = frame.reshape(-1, 3)
        self.row_base = _row_base(grid.height, grid.width, grid.step)
        self.offsets = np.arange(2 * grid.step - 1)

    def inside(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Goal colour test of full-resolution pixels at broadcast (rows, cols), clipped."""
        r = np.minimum(np.maximum(rows, 0), self.height - 1)
        c = np.minimum(np.maximum(cols, 0), self.width - 1)
        return classify(self.flat.take(r * self.width + c, axis=0), self.config.goal_hsv)

    def region(self, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        """Goal colour test of the full-resolution region rows y0..y1, columns x0..x1 (incl.)."""
        return classify(self.frame[y0 : y1 + 1, x0 : x1 + 1], self.config.goal_hsv)


def _measure_pole(
    ctx: _Context,
    rows: np.ndarray,
    cols: np.ndarray,
    box: tuple[int, int, int, int],
    i_top: int,
    i_bot: int,
    bar: CrossbarMeasurement | None,
) -> PoleMeasurement | None:
    """Measure one pole candidate at full resolution.

    ``box``: the candidate's coarse bounding box (x, y, w, h) in the crop whose full-resolution
    rows and columns are ``rows`` and ``cols``; ``i_top``/``i_bot``: the coarse rows where the
    goal pixels above and below it end (through the crossbar band).
    """
    W, H = ctx.width, ctx.height
    step = ctx.grid.step
    nc = len(cols)
    bx, by, bw, bh = box
    # One full-resolution region around the pole, from above its top to below its bottom.
    y0 = max(int(rows[i_top]) - step + 1, 0)
    y1 = min(int(rows[i_bot]) + step - 1, H - 1)
    x0r = int(cols[max(bx - 1, 0)])
    x1r = int(cols[min(bx + bw, nc - 1)])
    reg = ctx.region(y0, y1, x0r, x1r)
    nx = x1r - x0r + 1
    any_row = reg.any(axis=1)
    hit = np.flatnonzero(any_row)
    if len(hit) == 0:
        return None
    # Top and bottom: the first and last row with goal pixels (cracks above / below them).
    y_top = float(y0 + hit[0])
    y_bot = float(y0 + hit[-1] + 1)
    # Body rows (the candidate's rows): left and right edge (crack) of each row's pixels.
    ra = max(int(rows[by]) - y0, 0)
    rb = int(rows[by + bh - 1]) - y0 + 1
    body = reg[ra:rb]
    ok = any_row[ra:rb]
    y = np.flatnonzero(ok)
    if len(y) == 0:
        return None
    left = body.argmax(axis=1)
    right = nx - body[:, ::-1].argmax(axis=1)
    if len(y) < len(ok):
        left, right = left[y], right[y]
    y = y + (y0 + ra + 0.5)
    left = left + x0r
    right = right + x0r
    border = 0
    if x0r == 0 or x1r == W - 1:
        touch_l = left <= 0
        touch_r = right >= W
        n_l, n_r = int(touch_l.sum()), int(touch_r.sum())
        if n_l or n_r:
            border = -1 if n_l > n_r else 1
    widths = right - left
    if border == 0:
        wexp = float(widths.sum()) / len(widths)
        # Axis x = x0 + k y: least squares through the rows' centres.
        x0, k = _line(y, 0.5 * (left + right))
    else:
        # Cut by the border: the inner edge is seen in every row; the axis is half a width
        # from it (the width from rows inside the image, else the crossbar's thickness).
        free = ~(touch_l | touch_r)
        n_free = int(free.sum())
        hint = None
        if bar is not None and bar.visible:
            xm = 0.5 * float(left[len(left) // 2] + right[len(right) // 2])
            if bar.x_min - 64 <= xm <= bar.x_max + 64:
                hint = bar.height_at(xm)
        a, k = _line(y, (right if border < 0 else left).astype(np.float64))
        if n_free >= max(4, len(y) // 2):
            w_free = np.sort(widths[free])
            wexp = float(w_free[len(w_free) // 2])
        elif hint is not None and np.isfinite(hint) and hint > 0:
            wexp = float(hint)  # the crossbar is as thick as a pole is wide
        else:
            # No width in view: the floor prior's where the pole stands in view, else the
            # widest visible row.
            stands = hint is None and y_bot < H - 1 and widths[-1] >= 0.5 * widths.max()
            prior = _prior_width(ctx.config, a + k * y_bot, y_bot, border) if stands else None
            wexp = float(widths.max()) if prior is None else prior
        x0 = a + border * 0.5 * wexp
        # It leaves the image sideways (rather than ending in view) when its highest row is
        # a short run against the border: the corner where its inner edge meets the border.
        first_row = reg[hit[0]]
        against = (border < 0 and x0r == 0 and bool(first_row[0])) or (
            border > 0 and x1r == W - 1 and bool(first_row[-1])
        )
        leaves = against and int(np.count_nonzero(first_row)) < 0.5 * wexp
        if leaves and bar is not None and bar.visible:
            # A pole leaving the image sideways has its top on the crossbar's top edge:
            # y = a + b x with x = x0 + k y  ->  y = (a + b x0) / (1 - b k).
            at, bt = bar.top_line
            if np.isfinite(at) and abs(1.0 - bt * k) > 1e-6:
                y_line = (at + bt * x0) / (1.0 - bt * k)
                if 0.0 <= y_line < y_top:
                    y_top = float(y_line)
        elif leaves and y_bot - y_top < 0.75 * pole_aspect(0.5 * border * W, ctx.config) * wexp:
            # No crossbar to say where, and too short for its width to be whole: a pole is
            # about pole_aspect times as tall as it is wide.
            y_top = max(y_bot - pole_aspect(x0 + k * y_bot - 0.5 * W, ctx.config) * wexp, 0.0)
    y_mid = 0.5 * (y_top + y_bot)
    # Whole in the image (not cut by a border): its shape can be checked against a pole's.
    whole = border == 0 and y_top > 0.0 and y_bot < H - 1
    u = x0 + k * y_mid - 0.5 * W
    top, bottom = 0.5 * H - y_top, 0.5 * H - y_bot
    fill = _pole_fill(ctx, x0, k, y_top, y_bot, wexp) if math.isfinite(u) else NAN
    # Visible: tall enough, clearly upright (a real pole is ~6 widths tall), axis in the image,
    # and solid along its axis (not a chance column of noise pixels).
    visible = bool(
        math.isfinite(u)
        and top - bottom >= max(ctx.config.min_pole_height, 1.5 * wexp)
        and abs(u) <= 0.5 * W
        and fill >= MIN_GOAL_FILL
        and (not whole or top - bottom >= ctx.config.min_pole_aspect * wexp)
        and (not whole or _fits_prior(ctx, x0, k, y_bot, top - bottom, widths))
    )
    return PoleMeasurement(x0, k, y_top, y_bot, wexp, border, float(u), top, bottom, visible, fill)


def _pole_fill(
    ctx: _Context, x0: float, k: float, y_top: float, y_bot: float, width: float
) -> float:
    """Share of goal-coloured pixels on (at most) 16 rows x 3 points across the pole's axis."""
    ys = np.linspace(y_top + 0.5, y_bot - 0.5, 16) if y_bot - y_top > 1 else np.array([y_top])
    ys = ys[(ys >= 0) & (ys < ctx.height)]
    if not len(ys):
        return NAN
    xs = (x0 + k * ys)[:, None] + np.array([-0.25, 0.0, 0.25]) * width
    rows = np.broadcast_to(ys.astype(np.intp)[:, None], xs.shape)
    ok = (xs >= 0) & (xs < ctx.width)
    if not ok.any():
        return NAN
    hits = ctx.inside(rows[ok], np.floor(xs[ok]).astype(np.intp))
    return float(np.count_nonzero(hits)) / int(ok.sum())


def bar_cols_pick(n: int, k: int = 24) -> np.ndarray:
    """``k`` evenly spread indices of ``n`` items, first and last included."""
    return np.linspace(0, n - 1, k).round().astype(int)


def _measure_crossbar(
    ctx: _Context,
    bar_px: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    bar_cols: np.ndarray,
    blocked_left: bool,
    blocked_right: bool,
) -> CrossbarMeasurement | None:
    """Crossbar edges from the crop's columns ``bar_cols`` (crossbar, no pole), at full res."""
    n = len(bar_cols)
    if n == 0:
        return None
    W, H = ctx.width, ctx.height
    nr = len(rows)
    t = bar_px.argmax(axis=0)[bar_cols]  # first crossbar sample of each column
    b = (nr - 1) - bar_px[::-1].argmax(axis=0)[bar_cols]  # last one
    if n > 24:  # at most 24 columns for the full-resolution edges, both ends kept
        pick = bar_cols_pick(n)
        bar_cols, t, b, n = bar_cols[pick], t[pick], b[pick], len(pick)
    xc = cols[bar_cols]
    step = ctx.grid.step
    m = 2 * step - 1
    # Full-resolution rows within a step of the first and last samples, one colour test:
    # row r of column x is pixel r * W + x (rows clipped to the image through ``row_base``).
    start = np.concatenate([rows[t], rows[b]]) - (step - 1)
    idx = ctx.row_base[(start + step)[:, None] + ctx.offsets] + np.concatenate([xc, xc])[:, None]
    ins = classify(ctx.flat.take(idx, axis=0), ctx.config.goal_hsv)
    edges = np.empty((2, n))
    edges[0] = np.maximum(start[:n] + ins[:n].argmax(axis=1), 0)  # first goal row: top crack
    edges[1] = np.minimum(start[n:] + (m - ins[n:, ::-1].argmax(axis=1)), H)  # after the last
    y_top, y_bot = edges
    # Both edge lines y = a + b x at once: b = dx . (y - mean y) / dx . dx, a = mean y - b mx.
    xs = xc + 0.5
    mx = float(xs.sum()) / n
    dx = xs - mx
    sxx = float(dx @ dx)
    my = edges.sum(axis=1) / n
    slope = edges @ dx / sxx if sxx > 1e-9 else np.zeros(2)
    top_line = (float(my[0] - slope[0] * mx), float(slope[0]))
    bottom_line = (float(my[1] - slope[1] * mx), float(slope[1]))
    x_min = float(xc[0])
    x_max = float(xc[-1] + 1)
    touches_left = bool(xc[0] == 0)
    touches_right = bool(xc[-1] == W - 1)

    def border_height(i: int, x_edge: float, touches: bool, blocked: bool) -> float:
        if touches and not blocked:
            return float(y_bot[i] - y_top[i])
        (at, bt), (ab, bb) = top_line, bottom_line
        yt = min(max(at + bt * x_edge, 0.0), float(H))
        yb = min(max(ab + bb * x_edge, 0.0), float(H))
        return max(yb - yt, 0.0)

    left_h = border_height(0, 0.0, touches_left, blocked_left)
    right_h = border_height(-1, float(W), touches_right, blocked_right)
    # Solid between its fitted edge lines (a chance run of noise pixels is not): the middle of
    # the fitted band at every measured column (not the columns' own edges, which always
    # enclose a goal pixel).
    mid_line = 0.5 * (top_line[0] + bottom_line[0]) + 0.5 * (top_line[1] + bottom_line[1]) * xs
    mid = np.floor(np.clip(mid_line, 0, H - 1)).astype(np.intp)
    fill = float(np.count_nonzero(ctx.inside(mid, xc))) / n
    thickness = float(np.median(y_bot - y_top))
    visible = bool(
        x_max - x_min >= ctx.config.min_crossbar_length
        and fill >= MIN_GOAL_FILL
        and x_max - x_min >= ctx.config.min_crossbar_aspect * thickness
    )
    return CrossbarMeasurement(
        visible,
        x_min,
        x_max,
        top_line,
        bottom_line,
        touches_left,
        touches_right,
        left_h,
        right_h,
        fill,
    )


def measure_goal(
    frame: np.ndarray,
    coarse_mask: np.ndarray,
    grid: CoarseGrid,
    config: PerceptionConfig,
    *,
    occluder: np.ndarray | None = None,
    full: bool = False,
) -> GoalMeasurement:
    """Measure the goal in ``frame`` from its coarse mask (see the module docstring).

    Args:
        frame: the RGB frame.
        coarse_mask: the goal's mask on ``grid``.
        grid: the coarse grid.
        config: the configuration.
        occluder: the ball's mask on ``grid``: a pole whose bottom ends on the ball is hidden
            behind it, and is completed to the height its width implies (``complete_pole``).
        full: also measure the crossbar when the features do not need it (a pole cut by the
            border, or fewer than two visible poles), for debugging.
    """
    bx, by, bw, bh = cv2.boundingRect(coarse_mask)
    if bw == 0:
        return GoalMeasurement.none()
    nr, nc = grid.shape
    i0, i1 = max(by - 1, 0), min(by + bh + 1, nr)
    j0, j1 = max(bx - 1, 0), min(bx + bw + 1, nc)
    gc = coarse_mask[i0:i1, j0:j1]
    rows, cols = grid.rows[i0:i1], grid.cols[j0:j1]
    ctx = _Context(frame, grid, config)
    W = grid.width
    bar_px, pole_px, _ = split_goal(gc, config.pole_run_ratio)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(
        pole_px, connectivity=8, ltype=cv2.CV_16U
    )
    # Candidates: at least two samples tall and taller than wide; tallest first (at most 4).
    if n > 64:  # a noisy frame: the tallest components only
        keep = np.argsort(-stats[1:, 3])[:64] + 1
        comps = [(int(k), *stats[k].tolist()) for k in keep]
    else:
        comps = [(k, *row) for k, row in enumerate(stats.tolist()) if k > 0]
    cand = sorted((c for c in comps if c[4] >= 2 and c[4] >= c[3]), key=lambda c: -c[4])[:4]
    occupied = np.zeros(gc.shape[1], dtype=bool)
    found = []
    for k, x, y, w, h, _ in cand:
        # The candidate's top and bottom pixels; from them through the crossbar band to the
        # goal's top, and down to its bottom, along the columns.
        top_row = labels[y, x : x + w] == k
        bot_row = labels[y + h - 1, x : x + w] == k
        i_top = _vertical_extent(gc, y, x + int(top_row.argmax()), up=True)
        i_bot = _vertical_extent(gc, y + h - 1, x + int(bot_row.argmax()), up=False)
        found.append(((x, y, w, h), i_top, i_bot))
        occupied[max(x - 1, 0) : x + w + 1] = True
    last = len(cols) - 1
    at_border = any(
        (box[0] <= 1 and cols[0] == 0) or (box[0] + box[2] >= last and cols[-1] == W - 1)
        for box, _, _ in found
    )

    def crossbar() -> CrossbarMeasurement | None:
        bar_cols = np.flatnonzero(~occupied & (bar_px.max(axis=0) > 0))
        blocked_left = bool(occupied[0] and cols[0] == 0)
        blocked_right = bool(occupied[-1] and cols[-1] == W - 1)
        return _measure_crossbar(ctx, bar_px > 0, rows, cols, bar_cols, blocked_left, blocked_right)

    bar = crossbar() if full or at_border or len(found) < 2 else None
    poles: list[PoleMeasurement] = []
    for box, i_top, i_bot in found:
        pole = _measure_pole(ctx, rows, cols, box, i_top, i_bot, bar)
        if pole is not None:
            poles.append(pole)
    if occluder is not None and poles:
        poles = complete_poles(poles, occluder, grid, config)
    if bar is None and sum(p.visible for p in poles) < 2:
        bar = crossbar()
    ends = _goal_ends(poles, bar, W)
    return GoalMeasurement(ends is not None, ends, tuple(poles), bar, pole_px, (i0, i1, j0, j1))


def pole_height_prior(u: float, v: float, config: PerceptionConfig) -> float:
    """Height (px) of a pole standing with its bottom at ``(u, v)`` (centred px); NaN without one.

    The floor prior ``config.pole_floor``: ``m . (u, v, focal_px)`` (``floor_prior``).
    """
    m = config.pole_floor
    if m is None:  # (a config with a prior always has focal_px)
        return NAN
    return m[0] * u + m[1] * v + m[2] * config.focal_px


def _fits_prior(
    ctx: _Context, x0: float, k: float, y_bot: float, height: float, widths: np.ndarray
) -> bool:
    """Whether a pole whole in view is as tall and as thin as the floor prior's there.

    Bounds ``MIN_PRIOR_HEIGHT`` and ``MAX_PRIOR_WIDTH``, the width where the pole is thinnest
    (the 10th percentile of its rows' widths: a blue thing behind part of it widens some rows
    only, a squat block is as wide in every row); True without a prior.
    """
    if ctx.config.pole_floor is None:
        return True
    u = x0 + k * y_bot - 0.5 * ctx.width
    expected = pole_height_prior(u, 0.5 * ctx.height - y_bot, ctx.config)
    if not expected > 0:  # a bottom the prior puts above the horizon
        return True
    if height < MIN_PRIOR_HEIGHT * expected:
        return False
    thinnest = float(np.percentile(widths, 10))
    return thinnest <= MAX_PRIOR_WIDTH * expected / pole_aspect(u, ctx.config)


def _prior_width(
    config: PerceptionConfig, inner_x: float, y_bot: float, border: int
) -> float | None:
    """Width of a pole cut by the border from the floor prior, or None without a usable one.

    ``inner_x``: its inner edge (pixel column) at its bottom row ``y_bot``. The axis is half a
    width beyond the inner edge, the height the prior's at the axis' bottom and the width that
    height over ``pole_aspect``: three fixed-point steps from width 0 settle it (the width
    moves the axis by a few px, which moves the height by a fraction of a percent).
    """
    if config.pole_floor is None:
        return None
    W, H = config.image_width, config.image_height
    v = 0.5 * H - y_bot
    width = 0.0
    for _ in range(3):
        u = inner_x + border * 0.5 * width - 0.5 * W
        height = pole_height_prior(u, v, config)
        if not height > 0:
            return None
        width = height / pole_aspect(u, config)
    return width


def pole_aspect(u: float, config: PerceptionConfig) -> float:
    """Expected height / width of a pole at horizontal image position ``u`` (centred px).

    ``pole_aspect / sqrt(1 + (u / f)^2)``; without a focal length, the value at ``u = 200``.
    """
    f = config.focal_px if config.focal_px is not None else 342.76
    uu = u if config.focal_px is not None else 200.0
    return config.pole_aspect / math.sqrt(1.0 + (uu / f) ** 2)


def _hidden_bottom(pole: PoleMeasurement, occluder: np.ndarray, grid: CoarseGrid) -> bool:
    """Whether the ball's coarse mask touches the pole just below its visible bottom."""
    i = int(np.searchsorted(grid.rows, pole.y_bottom - 1.0))
    x = pole.x0 + pole.k * pole.y_bottom
    j0 = int(np.searchsorted(grid.cols, x - 0.5 * pole.width - grid.step))
    j1 = int(np.searchsorted(grid.cols, x + 0.5 * pole.width + grid.step))
    return bool(occluder[i : i + 2, max(j0, 0) : j1 + 1].any())


def complete_poles(
    poles: list[PoleMeasurement], occluder: np.ndarray, grid: CoarseGrid, config: PerceptionConfig
) -> list[PoleMeasurement]:
    """Poles whose bottom is hidden behind the ball, extended to their likely full height.

    The two poles are identical, so a pole is as many widths tall as the other (whole, upright,
    inside the image) one, corrected for perspective, else ``pole_aspect(u)`` widths:
    ``height = aspect * width``, measured down from the visible top. Others are unchanged.
    """
    hidden = [_hidden_bottom(p, occluder, grid) for p in poles]
    if not any(hidden):
        return poles
    whole = [
        p
        for p, h in zip(poles, hidden, strict=True)
        if not h and p.visible and p.border == 0 and p.height >= 3.0 * p.width
    ]
    H, W = grid.height, grid.width
    out = []
    for p, h in zip(poles, hidden, strict=True):
        if whole:  # the other pole's proportions, corrected for where each one is
            other = whole[0]
            aspect = (
                other.height / other.width * pole_aspect(p.u, config) / pole_aspect(other.u, config)
            )
        else:
            aspect = pole_aspect(p.u, config)
        y_bot = min(p.y_top + aspect * p.width, float(H))
        if not h or y_bot <= p.y_bottom:
            out.append(p)
            continue
        u = p.x0 + p.k * 0.5 * (p.y_top + y_bot) - 0.5 * W
        bottom = 0.5 * H - y_bot
        visible = bool(
            math.isfinite(u)
            and abs(u) <= 0.5 * W
            and p.top - bottom >= config.min_pole_height
            and p.fill >= MIN_GOAL_FILL  # measured on the visible part
        )
        out.append(replace(p, y_bottom=y_bot, bottom=bottom, u=float(u), visible=visible))
    return out


def _goal_ends(
    poles: list[PoleMeasurement], bar: CrossbarMeasurement | None, width: int
) -> tuple[GoalEnd, GoalEnd] | None:
    """The two ends (left, right) of the goal: visible poles, else crossbar stand-ins."""
    half = 0.5 * width
    vis = sorted((p for p in poles if p.visible), key=lambda p: -p.height)[:2]
    ends = [GoalEnd(p.u, p.height, "pole") for p in vis]
    if len(ends) == 1:
        # The hidden pole is where the crossbar leaves the image: on the side of the visible
        # pole where most of the crossbar is; without a crossbar, the pole's own side.
        p = vis[0]
        xp = p.u + half
        if bar is not None and bar.visible:
            side = -1 if xp - bar.x_min > bar.x_max - xp else 1
            h = bar.left_height if side < 0 else bar.right_height
        else:
            side = -1 if p.u < 0 else 1
            h = p.width  # the crossbar hides behind the pole: as thick as the pole is wide
        ends.append(GoalEnd(side * half, h if np.isfinite(h) else p.width, "crossbar"))
    elif len(ends) == 0:
        if bar is None or not bar.visible:
            return None
        ends = [
            GoalEnd(-half, bar.left_height, "crossbar"),
            GoalEnd(half, bar.right_height, "crossbar"),
        ]
    ends.sort(key=lambda e: e.u)
    if not all(np.isfinite(e.u) and np.isfinite(e.height) for e in ends):
        return None
    if ends[0].height + ends[1].height <= 0:
        return None
    return ends[0], ends[1]


__all__ = [
    "CrossbarMeasurement",
    "GoalEnd",
    "GoalMeasurement",
    "MIN_GOAL_FILL",
    "PoleMeasurement",
    "complete_poles",
    "pole_aspect",
    "measure_goal",
    "split_goal",
]
