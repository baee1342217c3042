"""Fitting the colour boxes from labelled pixels (segmentation labels of rendered frames).

For one object, with its pixels ``O`` and all other pixels ``B`` in 8-bit HSV:

1. hue: the circular mean ``c`` of O's hues (angles ``2 pi h / 180``); the box spans the
   ``(1 - coverage) / 2`` and ``(1 + coverage) / 2`` quantiles of the signed offsets
   ``((h - c + 90) mod 180) - 90``, widened by ``margin``;
2. saturation: ``s_min`` halfway between O's low ``1 - coverage`` quantile and the
   ``coverage`` quantile of the saturation of B's pixels inside that hue range (background
   that the hue alone would let in), when these are separated; else O's quantile minus
   ``margin``; halfway between O's quantile and 0 when no such background pixel exists;
3. value: ``v_min`` the same way for the pixels passing hue and saturation. Upper bounds stay
   at 255.

No label means the object was never in view: its box is left as it was.

The goal's shape checks (``min_pole_aspect``, ``min_crossbar_aspect``: blue bags and robots are
not poles or a crossbar) and the choice between the starting and the fitted colour boxes are
then picked by ``fit_config``: every candidate of a small grid is run on the labelled frames and
the one with the fewest detection mistakes (``detection_loss``) wins, the earlier candidate
(fitted colours, less strict checks) on ties. The floor prior of balls cut by the border
(``ball_floor``) is learned last, from the chosen config's own fits of whole balls
(``lfe_vision.perception.floor_prior``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import replace

import cv2
import numpy as np

from lfe_vision.errors import ConfigError
from lfe_vision.perception.config import HsvRange, PerceptionConfig
from lfe_vision.progress import Progress, Steps


def _hue_offsets(h: np.ndarray, centre: float) -> np.ndarray:
    return (h.astype(np.float64) - centre + 90.0) % 180.0 - 90.0


def _split_level(inside: np.ndarray, outside: np.ndarray, coverage: float, margin: int) -> int:
    """A lower bound keeping ``coverage`` of ``inside`` and, where possible, none of ``outside``."""
    lo = float(np.quantile(inside, 1.0 - coverage))
    if not len(outside):
        return int(math.floor(0.5 * lo))  # nothing else to keep out: halfway to 0 (darker light)
    hi = float(np.quantile(outside, coverage))
    if hi < lo:
        return int(np.clip(math.floor(0.5 * (lo + hi)) + 1, 0, 255))
    return int(np.clip(math.floor(lo) - margin, 0, 255))


def fit_hsv_range(
    inside: np.ndarray, outside: np.ndarray, *, coverage: float = 0.9995, margin: int = 2
) -> HsvRange:
    """The HSV box of an object from its pixels and the others' (both (N, 3) uint8 HSV).

    Args:
        inside: HSV of the object's pixels.
        outside: HSV of every other pixel.
        coverage: fraction of the object's pixels the box keeps (per bound).
        margin: extra hue units on each side, and slack on the lower bounds.
    """
    inside = np.asarray(inside, dtype=np.uint8).reshape(-1, 3)
    outside = np.asarray(outside, dtype=np.uint8).reshape(-1, 3)
    if len(inside) == 0:
        raise ConfigError("fit_hsv_range needs at least one pixel of the object, got none")
    if not 0.5 < coverage <= 1.0:
        raise ConfigError(f"coverage must be in (0.5, 1], got {coverage!r}")
    ang = inside[:, 0].astype(np.float64) * (2.0 * math.pi / 180.0)
    centre = (math.degrees(math.atan2(np.sin(ang).mean(), np.cos(ang).mean())) / 2.0) % 180.0
    d = _hue_offsets(inside[:, 0], centre)
    tail = 0.5 * (1.0 - coverage)
    d_lo = float(np.quantile(d, tail)) - margin
    d_hi = float(np.quantile(d, 1.0 - tail)) + margin
    h_lo = int(math.floor(centre + d_lo)) % 180
    h_hi = int(math.ceil(centre + d_hi)) % 180
    if d_hi - d_lo >= 179:
        h_lo, h_hi = 0, 179
    in_hue = (_hue_offsets(outside[:, 0], centre) >= d_lo) & (
        _hue_offsets(outside[:, 0], centre) <= d_hi
    )
    s_min = _split_level(inside[:, 1], outside[in_hue, 1], coverage, margin)
    passing = in_hue & (outside[:, 1] >= s_min)
    v_min = _split_level(inside[:, 2], outside[passing, 2], coverage, margin)
    return HsvRange(h_lo=h_lo, h_hi=h_hi, s_min=s_min, v_min=v_min)


def labelled_pixels(
    frames: Iterable[np.ndarray], labels: Iterable[np.ndarray], *, step: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """HSV (N, 3) and labels (N,) of every ``step``-th pixel (rows and columns) of the frames."""
    hsv, lab = [], []
    for frame, label in zip(frames, labels, strict=True):
        f = np.ascontiguousarray(frame[::step, ::step])
        hsv.append(cv2.cvtColor(f, cv2.COLOR_RGB2HSV).reshape(-1, 3))
        lab.append(np.asarray(label)[::step, ::step].reshape(-1))
    if not hsv:
        raise ConfigError("no frames to fit the colours from")
    return np.concatenate(hsv), np.concatenate(lab)


def fit_colours(
    frames: Iterable[np.ndarray],
    labels: Iterable[np.ndarray],
    config: PerceptionConfig | None = None,
    *,
    ball_labels: tuple[int, ...] = (1,),
    goal_labels: tuple[int, ...] = (2, 3, 4),
    coverage: float = 0.9995,
    margin: int = 2,
    step: int = 2,
) -> PerceptionConfig:
    """``config`` with its ball and goal colour boxes fitted to labelled frames.

    Args:
        frames: RGB frames (H, W, 3) uint8.
        labels: per-pixel labels (H, W) of the same frames.
        config: the config to start from (its other values are kept).
        ball_labels: label values of the ball.
        goal_labels: label values of the goal (poles and crossbar).
        coverage: see ``fit_hsv_range``.
        margin: see ``fit_hsv_range``.
        step: pixel subsampling of the frames (rows and columns).
    """
    config = config or PerceptionConfig()
    hsv, lab = labelled_pixels(frames, labels, step=step)
    boxes = {}
    for name, ids in (("ball_hsv", ball_labels), ("goal_hsv", goal_labels)):
        mine = np.isin(lab, ids)
        if mine.any():
            boxes[name] = fit_hsv_range(hsv[mine], hsv[~mine], coverage=coverage, margin=margin)
    return replace(config, **boxes)


#: Candidate ``min_pole_aspect`` and ``min_crossbar_aspect`` values of ``fit_config`` (0: off).
POLE_ASPECTS = (0.0, 2.5, 3.0, 3.5, 4.0)
CROSSBAR_ASPECTS = (0.0, 2.0, 3.0, 4.0, 6.0)


def detection_loss(perceived: np.ndarray, truth: np.ndarray) -> float:
    """Detection mistakes of perceived feature vectors (N, 5) against the true ones (N, 5).

    The sum over ball and goal of the share of frames without the object where it is perceived
    and the share of frames with it where it is not (visible = finite size / position).
    """
    p, t = np.asarray(perceived, dtype=np.float64), np.asarray(truth, dtype=np.float64)
    loss = 0.0
    for k in (0, 2):  # ball size, goal position: finite exactly when visible
        seen, there = np.isfinite(p[:, k]), np.isfinite(t[:, k])
        if (~there).any():
            loss += float(seen[~there].mean())
        if there.any():
            loss += float((~seen[there]).mean())
    return loss


def fit_config(
    frames: Sequence[np.ndarray],
    labels: Sequence[np.ndarray],
    truth: np.ndarray,
    config: PerceptionConfig | None = None,
    *,
    pole_aspects: Sequence[float] = POLE_ASPECTS,
    crossbar_aspects: Sequence[float] = CROSSBAR_ASPECTS,
    floor: bool = True,
    progress: Progress | None = None,
) -> tuple[PerceptionConfig, list[dict[str, float | bool]]]:
    """The config with the fewest detection mistakes on labelled frames, and every score.

    Candidates: the fitted colour boxes (``fit_colours``) or ``config``'s own, times every pair
    of ``pole_aspects`` and ``crossbar_aspects``; each is run on ``frames`` and scored by
    ``detection_loss`` against ``truth`` (N, 5); the first best wins (fitted colours and the
    checks off first). With ``floor`` (and a focal length), the best then gets the floor prior
    of balls cut by the border, learned from the whole balls it finds in ``frames`` (no
    labels; left out with fewer than ``floor_prior.MIN_CALIBRATION_FITS``). Returns the best
    and one row per candidate. ``progress``: one line per candidate scored, with an ETA.
    """
    from lfe_vision.perception.pipeline import Perception

    config = config or PerceptionConfig()
    fitted = fit_colours(frames, labels, config)
    best, best_loss, scores = config, math.inf, []
    grid = list(itertools.product((True, False), pole_aspects, crossbar_aspects))
    steps = Steps(progress, len(grid), label="candidates", unit="configs", every=5.0)
    for colours, pole, bar in grid:
        base = fitted if colours else config
        cand = replace(base, min_pole_aspect=float(pole), min_crossbar_aspect=float(bar))
        perception = Perception(cand)
        loss = detection_loss(np.array([perception.measure(f).vector() for f in frames]), truth)
        scores.append(
            {
                "fitted_colours": colours,
                "min_pole_aspect": pole,
                "min_crossbar_aspect": bar,
                "loss": loss,
            }
        )
        if loss < best_loss:
            best, best_loss = cand, loss
        steps.advance(note=f"best loss {best_loss:.4f}")
    if floor:
        from lfe_vision.perception.floor_prior import with_floor_prior

        best = with_floor_prior(best, frames, required=False)
    return best, scores


__all__ = [
    "CROSSBAR_ASPECTS",
    "POLE_ASPECTS",
    "detection_loss",
    "fit_colours",
    "fit_config",
    "fit_hsv_range",
    "labelled_pixels",
]
