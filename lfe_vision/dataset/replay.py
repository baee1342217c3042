"""Replay stored frames through the perception pipeline and measure it against the ground truth.

Each episode is one sequence: the pipeline is ``reset()`` at its start, then ``extract`` sees its
frames in order (last-seen sides and optional smoothing behave as on the robot). The error table
is the one ``lfe tune`` prints (``lfe_vision.perception.evaluate``): per feature ``n``,
``median``, ``p95``, ``max`` of |perceived - truth| over the frames where both see the object,
and the fraction of frames whose visibility flags agree. Detection counts (detected, missed,
false, correctly absent) per object are added.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lfe_vision.dataset.reader import Dataset
from lfe_vision.features import BALL_SLICE, GOAL_SLICE, N_FEATURES, FeatureExtractor


def detection_counts(perceived: np.ndarray, truth: np.ndarray) -> dict[str, dict[str, int]]:
    """Per object: detected (both visible), missed, false (only perceived), rejected (neither)."""
    out = {}
    for obj, sl in (("ball", BALL_SLICE), ("goal", GOAL_SLICE)):
        t = np.isfinite(truth[:, sl]).all(axis=1)
        p = np.isfinite(perceived[:, sl]).all(axis=1)
        out[obj] = {
            "detected": int((t & p).sum()),
            "missed": int((t & ~p).sum()),
            "false": int((~t & p).sum()),
            "rejected": int((~t & ~p).sum()),
        }
    return out


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class ReplayResult:
    """What ``replay_dataset`` measured."""

    dataset: str
    frames: int
    seconds: float
    errors: dict[str, dict[str, float]]  # ``lfe_vision.perception.evaluate.error_table``
    visibility: dict[str, float]  # ``visibility_agreement``
    detections: dict[str, dict[str, int]]
    truth: np.ndarray  # (frames, 5)
    perceived: np.ndarray  # (frames, 5)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (without the per-frame arrays; NaN becomes None)."""
        errors = {
            name: {
                k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                for k, v in row.items()
            }
            for name, row in self.errors.items()
        }
        return {
            "dataset": self.dataset,
            "frames": self.frames,
            "seconds": round(self.seconds, 3),
            "errors": errors,
            "visibility": self.visibility,
            "detections": self.detections,
        }


def replay_dataset(
    ds: Dataset, perception: FeatureExtractor, *, episodes: Sequence[int] | None = None
) -> ReplayResult:
    """Run ``perception`` over the stored frames of ``ds`` (all episodes unless ``episodes``).

    Raises:
        DatasetError: naming the file of a broken frame or table.
    """
    from lfe_vision.perception.evaluate import error_table, visibility_agreement

    truths, perceived = [], []
    start = time.perf_counter()
    for index in range(len(ds)) if episodes is None else episodes:
        ep = ds[index]
        truths.append(ep.ground_truth())
        reset = getattr(perception, "reset", None)
        if reset is not None:
            reset()
        perceived.append(np.array([perception.extract(f).vector() for f in ep.frames]))
    seconds = time.perf_counter() - start
    truth = np.vstack(truths) if truths else np.empty((0, N_FEATURES))
    perc = np.vstack(perceived) if perceived else np.empty((0, N_FEATURES))
    return ReplayResult(
        ds.name,
        len(truth),
        seconds,
        error_table(perc, truth),
        visibility_agreement(perc, truth),
        detection_counts(perc, truth),
        truth,
        perc,
    )


def format_replay(result: ReplayResult) -> str:
    """The error table as text (the layout of ``lfe tune``)."""
    from lfe_vision.perception.evaluate import format_table

    vis = result.visibility
    lines = [
        f"{result.dataset}: {result.frames} stored frames in {result.seconds:.1f} s",
        format_table({"replay": result.errors}),
        f"visibility right: ball {vis['ball']:.4f}, goal {vis['goal']:.4f}, both {vis['both']:.4f}",
    ]
    for obj, v in result.detections.items():
        lines.append(
            f"{obj}: detected {v['detected']}, missed {v['missed']}, false {v['false']}, "
            f"correctly absent {v['rejected']}"
        )
    return "\n".join(lines)
