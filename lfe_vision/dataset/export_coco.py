"""COCO detection and instance segmentation export (``lfe dataset export --format coco``).

Written into a folder (the caller swaps it in whole, ``lfe_vision.dataset.export``)::

    OUT/annotations.json     COCO: info, licenses, categories, images, annotations
    OUT/images/ep_00000_000000.png ...   the frames, hard links to the source where possible

Categories come from the segmentation labels the dataset records (``segmentation_labels``,
the vocabulary ``SEGMENTATION_LABELS``): one per object class, ``ball``, ``goal post`` (labels
``pole_left`` and ``pole_right``: two instances of one class), ``crossbar`` and ``distractor``
(every distractor of an appearance preset in a frame, one annotation together). Each label
present in a frame's label image is one annotation: its RLE mask (``pycocotools.mask.encode``
of the label's pixels, counts as text), the mask's bounding box ``[x, y, width, height]`` in
pixels, its pixel count as ``area``, ``iscrowd`` 0, and the label's name as ``lfe_label``.
An object not in view has no pixels and so no annotation; one cut by the border or hidden in
part is described by its visible pixels. Each image entry also carries its source row of
``steps.parquet`` as ``lfe_step`` (NaN as null), so actions, outcomes and ground-truth features
travel with the frames.

Streams: one episode's label images in memory at a time; images and annotations go to line
files while the episodes are read and are joined into ``annotations.json`` at the end.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from lfe_vision.dataset.format import FORMAT_VERSION, FRAMES_DIR, SEGMENTATION_LABELS, frame_name
from lfe_vision.dataset.reader import Dataset, Episode
from lfe_vision.errors import ConfigError, DatasetError
from lfe_vision.jsonfile import atomic_path

ANNOTATIONS_FILE = "annotations.json"
IMAGES_DIR = "images"

#: COCO categories, one per object class (ids from 1: COCO's evaluation reserves 0).
CATEGORIES: tuple[dict[str, Any], ...] = (
    {"id": 1, "name": "ball", "supercategory": "ball"},
    {"id": 2, "name": "goal post", "supercategory": "goal"},
    {"id": 3, "name": "crossbar", "supercategory": "goal"},
    {"id": 4, "name": "distractor", "supercategory": "distractor"},
)
#: Segmentation label name (``SEGMENTATION_LABELS``) -> COCO category name; background has none.
LABEL_CATEGORY: dict[str, str] = {
    "ball": "ball",
    "pole_left": "goal post",
    "pole_right": "goal post",
    "crossbar": "crossbar",
    "distractor": "distractor",
}


def _mask_module() -> Any:
    try:
        from pycocotools import mask
    except ImportError:
        raise ConfigError("the COCO export needs pycocotools: pip install -e '.[export]'") from None
    return mask


def label_categories(labels: Mapping[str, str]) -> dict[int, int]:
    """Label id -> category id, from a dataset's recorded ``segmentation_labels``.

    Raises:
        DatasetError: a label is not in the library's vocabulary (``SEGMENTATION_LABELS``).
    """
    known = set(SEGMENTATION_LABELS.values())
    unknown = sorted(str(name) for name in labels.values() if name not in known)
    if unknown:
        raise DatasetError(
            f"segmentation labels {unknown} are not in the vocabulary {sorted(known)}"
        )
    ids = {c["name"]: c["id"] for c in CATEGORIES}
    return {int(k): ids[LABEL_CATEGORY[n]] for k, n in labels.items() if n in LABEL_CATEGORY}


def frame_annotations(
    labels: np.ndarray,
    categories: Mapping[int, int],
    names: Mapping[int, str],
    image_id: int,
    first_id: int,
) -> list[dict[str, Any]]:
    """The annotations of one label image: one per label with pixels, ids from ``first_id``."""
    mask_api = _mask_module()
    counts = np.bincount(labels.ravel(), minlength=256)
    out = []
    for label in sorted(categories):
        if not counts[label]:
            continue  # not in view: no annotation
        mask = labels == label
        rle = mask_api.encode(np.asfortranarray(mask.astype(np.uint8)))
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        x, y = int(cols[0]), int(rows[0])
        out.append(
            {
                "id": first_id + len(out),
                "image_id": image_id,
                "category_id": categories[label],
                "segmentation": {
                    "size": [int(s) for s in rle["size"]],
                    "counts": rle["counts"].decode("ascii"),
                },
                "area": int(counts[label]),
                "bbox": [x, y, int(cols[-1]) - x + 1, int(rows[-1]) - y + 1],
                "iscrowd": 0,
                "lfe_label": names[label],
            }
        )
    return out


def _step_row(steps: np.ndarray, k: int) -> dict[str, Any]:
    """Row ``k`` of a step array as JSON values (NaN as None)."""
    row = {}
    for name in steps.dtype.names:
        v = steps[name][k].item()
        row[name] = None if isinstance(v, float) and math.isnan(v) else v
    return row


def _place_frame(ep: Episode, k: int, target: Path) -> bool:
    """Hard-link frame ``k`` of ``ep`` to ``target`` (True), else copy its checked bytes."""
    try:
        os.link(ep.path / FRAMES_DIR / frame_name(k), target)
        return True
    except OSError:
        target.write_bytes(ep.read_file(f"{FRAMES_DIR}/{frame_name(k)}"))
        return False


def image_file_name(episode: int, frame: int) -> str:
    """File name (inside ``images/``) of frame ``frame`` of episode ``episode``."""
    return f"ep_{episode:05d}_{frame:06d}.png"


def check_coco_source(ds: Dataset) -> tuple[dict[int, str], dict[int, int]]:
    """Refuse a dataset COCO cannot describe; its labels (id -> name) and id -> category id.

    Raises:
        ConfigError: pycocotools is not installed.
        DatasetError: no segmentation track, or labels outside the vocabulary.
    """
    _mask_module()
    if not all(ep.has_segmentation for ep in ds):
        raise DatasetError(
            f"{ds.root}: has no segmentation track, which the COCO export needs; "
            "render it with segmentation = true in the recipe"
        )
    labels = {int(k): str(v) for k, v in ds.metadata["segmentation_labels"].items()}
    return labels, label_categories(labels)


def export_coco(
    ds: Dataset, folder: Path, on_episode: Callable[[int], None] | None = None
) -> dict[str, Any]:
    """Write ``ds`` as COCO into the empty ``folder``; returns counts.

    ``on_episode(frames)`` is called after each episode (progress).

    Raises:
        DatasetError: the dataset has no segmentation track, or a file is damaged.
    """
    labels, categories = check_coco_source(ds)
    height, width = int(ds.camera["height"]), int(ds.camera["width"])
    (folder / IMAGES_DIR).mkdir()
    images_part, anns_part = folder / ".images.part", folder / ".annotations.part"
    image_id, ann_id, linked = 0, 1, 0
    with open(images_part, "w") as fi, open(anns_part, "w") as fa:
        for ep in ds:
            steps = ep.steps()
            for k, seg in enumerate(ep.segmentation):
                image_id += 1
                name = image_file_name(ep.index, k)
                linked += _place_frame(ep, k, folder / IMAGES_DIR / name)
                entry = {
                    "id": image_id,
                    "file_name": name,
                    "width": width,
                    "height": height,
                    "episode": ep.index,
                    "frame": k,
                    "lfe_step": _step_row(steps, k),
                }
                fi.write(json.dumps(entry, allow_nan=False) + "\n")
                for ann in frame_annotations(seg, categories, labels, image_id, ann_id):
                    fa.write(json.dumps(ann, allow_nan=False) + "\n")
                    ann_id += 1
            if on_episode is not None:
                on_episode(len(ep))
    header = {
        "info": {
            "description": f"lfe-vision dataset {ds.name!r} (format {FORMAT_VERSION}) as COCO",
            "version": "1.0",
            "lfe_source": {
                "name": ds.name,
                "seed": ds.seed,
                "n_episodes": len(ds),
                "n_frames": ds.n_frames,
                "fps": ds.metadata["fps"],
                "segmentation_labels": ds.metadata["segmentation_labels"],
            },
        },
        "licenses": [],
        # The categories the dataset's labels can hold (distractor only with distractors).
        "categories": [c for c in CATEGORIES if c["id"] in set(categories.values())],
    }
    with atomic_path(folder / ANNOTATIONS_FILE) as tmp, open(tmp, "w") as out:
        out.write(json.dumps(header, allow_nan=False)[:-1])
        for key, part in (("images", images_part), ("annotations", anns_part)):
            out.write(f', "{key}": [')
            with open(part) as fh:
                for i, line in enumerate(fh):
                    out.write(("" if i == 0 else ", ") + line.rstrip("\n"))
            out.write("]")
        out.write("}\n")
    images_part.unlink()
    anns_part.unlink()
    return {"images": image_id, "annotations": ann_id - 1, "frames_linked": linked}


__all__ = [
    "ANNOTATIONS_FILE",
    "CATEGORIES",
    "check_coco_source",
    "IMAGES_DIR",
    "LABEL_CATEGORY",
    "export_coco",
    "frame_annotations",
    "image_file_name",
    "label_categories",
]
