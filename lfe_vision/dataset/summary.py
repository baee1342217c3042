"""``dataset_info``: counts, outcomes, actions and ground-truth feature ranges of a dataset."""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from lfe_vision.actions import Action
from lfe_vision.dataset.reader import Dataset
from lfe_vision.features import FEATURE_NAMES


def dataset_info(ds: Dataset) -> dict[str, Any]:
    """Summary of a dataset (reads every step table, no frames).

    Returns:
        A JSON-friendly dict: name, episodes, frames, frames per episode, segmentation, outcomes
        (count per outcome), actions (count per action name), visibility fractions, and per
        feature the number of frames where it is visible and its min / mean / max there.
    """
    steps = ds.steps()
    lengths = [len(ep) for ep in ds]
    outcomes = Counter(ep.outcome for ep in ds)
    acts = steps["action"][steps["action"] >= 0]
    actions = {a.name: int((acts == a.value).sum()) for a in Action}
    features: dict[str, dict[str, float | int | None]] = {}
    for name in FEATURE_NAMES:
        vals = steps[name][np.isfinite(steps[name])]
        features[name] = {
            "visible_frames": int(vals.size),
            "min": float(vals.min()) if vals.size else None,
            "mean": float(vals.mean()) if vals.size else None,
            "max": float(vals.max()) if vals.size else None,
        }
    n = max(len(steps), 1)
    return {
        "name": ds.name,
        "path": str(ds.root),
        "format_version": ds.metadata["format_version"],
        "seed": ds.seed,
        "episodes": len(ds),
        "frames": int(len(steps)),
        "frames_per_episode": {
            "min": min(lengths, default=0),
            "max": max(lengths, default=0),
            "mean": float(np.mean(lengths)) if lengths else 0.0,
        },
        "segmentation": all(ep.has_segmentation for ep in ds),
        "outcomes": dict(sorted(outcomes.items())),
        "actions": actions,
        "ball_visible_fraction": float(steps["ball_visible"].sum() / n),
        "goal_visible_fraction": float(steps["goal_visible"].sum() / n),
        "both_visible_fraction": float((steps["ball_visible"] & steps["goal_visible"]).sum() / n),
        "features": features,
    }


def format_info(info: dict[str, Any]) -> str:
    """Human-readable version of ``dataset_info``."""
    fpe = info["frames_per_episode"]
    lines = [
        f"{info['name']} ({info['path']}), format v{info['format_version']}, seed {info['seed']}",
        f"episodes {info['episodes']}, frames {info['frames']} "
        f"(per episode {fpe['min']}..{fpe['max']}, mean {fpe['mean']:.1f}), "
        f"segmentation {'yes' if info['segmentation'] else 'no'}",
        "outcomes: " + ", ".join(f"{k} {v}" for k, v in info["outcomes"].items()),
        "actions: " + ", ".join(f"{k} {v}" for k, v in info["actions"].items()),
        f"visible: ball {info['ball_visible_fraction']:.1%}, "
        f"goal {info['goal_visible_fraction']:.1%}, "
        f"both {info['both_visible_fraction']:.1%}",
        f"{'feature':>12} {'visible':>8} {'min':>9} {'mean':>9} {'max':>9}",
    ]
    for name, f in info["features"].items():
        if f["visible_frames"]:
            lines.append(
                f"{name:>12} {f['visible_frames']:>8} "
                f"{f['min']:>9.2f} {f['mean']:>9.2f} {f['max']:>9.2f}"
            )
        else:
            lines.append(f"{name:>12} {0:>8} {'-':>9} {'-':>9} {'-':>9}")
    return "\n".join(lines)
