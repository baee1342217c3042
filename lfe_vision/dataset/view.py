"""Export a dataset to a Rerun recording (``.rrd``) for viewing: ``rerun FILE.rrd``.

Per episode ``ep_NNNNN`` (timelines ``step`` and ``sim_time``):

- ``ep_NNNNN/camera``: the frame (JPEG-compressed in the recording unless ``jpeg_quality`` is
  None); ``ep_NNNNN/camera/segmentation``: the label image, when stored;
- ``ep_NNNNN/features/<name>/truth`` and ``.../perceived``: the five features as time series
  (perceived only when a perception object is given; hidden objects leave gaps);
- ``ep_NNNNN/field/robot``, ``.../robot_heading``, ``.../ball``: top-down positions in metres on
  the static map ``ep_NNNNN/field/lines`` (outline, half-way line, goal);
- ``ep_NNNNN/events``: the outcome on the last step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from lfe_vision.dataset.format import SEGMENTATION_LABELS
from lfe_vision.dataset.reader import Dataset
from lfe_vision.features import FEATURE_NAMES, FeatureExtractor
from lfe_vision.outputs import output_lock
from lfe_vision.rrd import rrd_file
from lfe_vision.viz import field_lines

#: Colours of the segmentation labels in the viewer.
LABEL_COLOURS = {
    0: (0, 0, 0),
    1: (230, 40, 30),
    2: (40, 90, 230),
    3: (90, 40, 230),
    4: (40, 200, 230),
}


def export_rerun(
    ds: Dataset,
    path: str | Path,
    *,
    episodes: Sequence[int] | None = None,
    perception: FeatureExtractor | None = None,
    jpeg_quality: int | None = 90,
    segmentation: bool = True,
) -> Path:
    """Write a Rerun recording of ``ds`` to ``path`` and return the path.

    Args:
        ds: an open dataset.
        path: the ``.rrd`` file to write (its folder is created).
        episodes: indices to export (default: all).
        perception: when given, its perceived features are logged beside the ground truth (its
            ``reset()``, when it has one, is called at the start of every episode).
        jpeg_quality: JPEG quality of the frames in the recording; None stores raw pixels.
        segmentation: log the segmentation track when the dataset has one.

    Raises:
        DatasetError: naming the file of a broken frame or table, or an episode index beyond
            the dataset.
    """
    indices = list(range(len(ds)) if episodes is None else episodes)
    for index in indices:
        ds[index]  # DatasetError naming the dataset before anything is written
    path = Path(path)
    recording = rrd_file(path, "lfe_dataset", recording_id=f"{ds.name}-{ds.seed}")
    with output_lock(path, kind="file", option="--rrd"), recording as rec:
        _log_dataset(rec, ds, indices, perception, jpeg_quality, segmentation)
    return path


def _log_dataset(
    rec: rr.RecordingStream,
    ds: Dataset,
    indices: list[int],
    perception: FeatureExtractor | None,
    jpeg_quality: int | None,
    segmentation: bool,
) -> None:
    """Log each episode's frames, segmentation, true and perceived features and field map."""
    labels = [
        (k, name, LABEL_COLOURS.get(k, (255, 255, 255))) for k, name in SEGMENTATION_LABELS.items()
    ]
    rec.log("/", rr.AnnotationContext(labels), static=True)
    robot_len = float(ds.scene_config["robot_length"])
    cfg = ds.scene_config
    lines = field_lines(cfg["field_length"], cfg["field_width"], cfg["goal_width"])
    for index in indices:
        ep = ds[index]
        steps = ep.steps()
        seg = ep.segmentation if segmentation else None
        base = ep.name
        reset = getattr(perception, "reset", None)
        if reset is not None:
            reset()  # a new sequence: forget last-seen sides and smoothing
        field_map = rr.LineStrips2D(lines, colors=[(200, 200, 200)])
        rec.log(f"{base}/field/lines", field_map, static=True)
        for k, frame in enumerate(ep.frames):
            row = steps[k]
            rec.set_time("step", sequence=int(row["step"]))
            rec.set_time("sim_time", duration=float(row["time"]))
            image = rr.Image(frame)
            rec.log(f"{base}/camera", image.compress(jpeg_quality) if jpeg_quality else image)
            if seg is not None:
                rec.log(
                    f"{base}/camera/segmentation",
                    rr.SegmentationImage(seg[k].astype(np.uint16), opacity=0.5),
                )
            perceived = perception.extract(frame).vector() if perception is not None else None
            for j, name in enumerate(FEATURE_NAMES):
                if math.isfinite(row[name]):
                    rec.log(f"{base}/features/{name}/truth", rr.Scalars(float(row[name])))
                if perceived is not None and math.isfinite(perceived[j]):
                    rec.log(f"{base}/features/{name}/perceived", rr.Scalars(float(perceived[j])))
            x, y, yaw = float(row["robot_x"]), float(row["robot_y"]), float(row["robot_yaw"])
            nose = [x + robot_len * math.cos(yaw), y + robot_len * math.sin(yaw)]
            rec.log(
                f"{base}/field/robot", rr.Points2D([[x, y]], radii=[0.1], colors=[(240, 240, 240)])
            )
            rec.log(
                f"{base}/field/robot_heading",
                rr.LineStrips2D([[[x, y], nose]], colors=[(255, 200, 0)]),
            )
            rec.log(
                f"{base}/field/ball",
                rr.Points2D(
                    [[float(row["ball_x"]), float(row["ball_y"])]],
                    radii=[0.09],
                    colors=[(230, 40, 30)],
                ),
            )
        rec.log(f"{base}/events", rr.TextLog(f"{ep.name}: {ep.outcome} after {len(ep)} frames"))
