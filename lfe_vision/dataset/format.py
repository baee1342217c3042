"""Constants and encoders of the rendered dataset format (``datasets/README.md``, version 1).

A dataset is a folder::

    DIR/
      dataset.json                    metadata: format, version, recipe, SceneConfig, camera,
                                      seed, software versions, episodes with per-file checksums
      episodes/ep_00000/
        episode.json                  this episode's record (the same as in dataset.json)
        frames/000000.png ...         RGB frames, lossless PNG, frame k = row k of the table
        segmentation/000000.png ...   optional uint8 label images (SEGMENTATION_LABELS)
        steps.parquet                 the per-step table (STEP_COLUMNS)
      .tmp/                           only while ``make`` runs: episodes being written

This module is pure numpy/pyarrow/cv2 (``lfe_vision`` never imports ``sim_render``): the reader,
the verifier and the writer in ``lfe_tools.data.dataset_writer`` share it.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa

from lfe_vision.errors import DatasetError
from lfe_vision.features import FEATURE_NAMES
from lfe_vision.jsonfile import (
    read_json,
    write_bytes_atomic,  # noqa: F401  (the dataset writer's import)
)
from lfe_vision.vocabulary import OUTCOME_NAMES, SEGMENTATION_LABELS  # noqa: F401  (part of the format)

FORMAT_NAME = "lfe-dataset"
FORMAT_VERSION = 1

METADATA_FILE = "dataset.json"
EPISODES_DIR = "episodes"
TMP_DIR = ".tmp"
EPISODE_FILE = "episode.json"
STEPS_FILE = "steps.parquet"
FRAMES_DIR = "frames"
SEGMENTATION_DIR = "segmentation"

#: PNG encoder settings (decoding does not depend on them; the bytes do). Frames: zlib level 1,
#: run-length strategy, the "sub" filter on every row (3 ms and 22 kB for a clean frame, against
#: 8.5 ms for OpenCV's default adaptive filters). Labels: no filter.
PNG_COMPRESSION = 1
FRAME_PNG_PARAMS = (
    cv2.IMWRITE_PNG_COMPRESSION,
    PNG_COMPRESSION,
    cv2.IMWRITE_PNG_STRATEGY,
    cv2.IMWRITE_PNG_STRATEGY_RLE,
    cv2.IMWRITE_PNG_FILTER,
    cv2.IMWRITE_PNG_FILTER_SUB,
)
LABEL_PNG_PARAMS = (
    cv2.IMWRITE_PNG_COMPRESSION,
    PNG_COMPRESSION,
    cv2.IMWRITE_PNG_FILTER,
    cv2.IMWRITE_PNG_FILTER_NONE,
)
#: Compression of the step table.
PARQUET_COMPRESSION = "zstd"

#: Columns of ``steps.parquet``, in order: (name, arrow type, meaning). One row per frame.
STEP_COLUMNS: tuple[tuple[str, pa.DataType, str], ...] = (
    ("episode", pa.int32(), "episode index"),
    ("step", pa.int32(), "control period of this frame, 0 = the frame after reset"),
    ("time", pa.float64(), "simulated time of this frame, s"),
    ("action", pa.int8(), "action taken after this frame (0..8), -1 on the last frame"),
    ("outcome", pa.int8(), "OUTCOME_NAMES code after this frame; running until the last row"),
    ("robot_x", pa.float64(), "robot pose x, m"),
    ("robot_y", pa.float64(), "robot pose y, m"),
    ("robot_yaw", pa.float64(), "robot heading, rad (counter-clockwise from +x)"),
    ("ball_x", pa.float64(), "ball centre x, m"),
    ("ball_y", pa.float64(), "ball centre y, m"),
    ("ball_z", pa.float64(), "ball centre z, m"),
    ("ball_vx", pa.float64(), "ball velocity x, m/s"),
    ("ball_vy", pa.float64(), "ball velocity y, m/s"),
    ("ball_vz", pa.float64(), "ball velocity z, m/s"),
    *(
        (name, pa.float64(), f"ground-truth feature {name}, NaN when hidden")
        for name in FEATURE_NAMES
    ),
    ("ball_visible", pa.bool_(), "ground truth: ball visible"),
    ("goal_visible", pa.bool_(), "ground truth: goal visible"),
    ("ball_side", pa.int8(), "side the ball is or was last seen on: -1 left, 0 unknown, 1 right"),
    ("goal_side", pa.int8(), "side the goal is or was last seen on: -1 left, 0 unknown, 1 right"),
)
STEP_COLUMN_NAMES: tuple[str, ...] = tuple(c[0] for c in STEP_COLUMNS)
STEP_SCHEMA = pa.schema(
    [pa.field(name, typ, nullable=False) for name, typ, _ in STEP_COLUMNS],
    metadata={"format": FORMAT_NAME, "format_version": str(FORMAT_VERSION)},
)
#: numpy dtype of ``Episode.steps()`` (a structured array with the same columns).
STEP_DTYPE = np.dtype([(name, typ.to_pandas_dtype()) for name, typ, _ in STEP_COLUMNS])


def episode_name(index: int) -> str:
    """Folder name of episode ``index`` (``ep_00007``)."""
    return f"ep_{index:05d}"


def frame_name(k: int) -> str:
    """File name of frame ``k`` (``000042.png``)."""
    return f"{k:06d}.png"


def sha256_bytes(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def encode_frame(frame: np.ndarray) -> bytes:
    """PNG bytes of an RGB uint8 frame (H, W, 3); deterministic for equal input."""
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        raise DatasetError(f"expected a uint8 RGB frame (H, W, 3), got {frame.dtype} {frame.shape}")
    ok, buf = cv2.imencode(
        ".png",
        np.ascontiguousarray(frame[..., ::-1]),
        list(FRAME_PNG_PARAMS),
    )
    if not ok:  # pragma: no cover - cv2 only fails on invalid input, checked above
        raise DatasetError("PNG encoding failed")
    return buf.tobytes()


def encode_labels(labels: np.ndarray) -> bytes:
    """PNG bytes of a uint8 label image (H, W)."""
    if labels.dtype != np.uint8 or labels.ndim != 2:
        raise DatasetError(f"expected uint8 labels (H, W), got {labels.dtype} {labels.shape}")
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(labels), list(LABEL_PNG_PARAMS))
    if not ok:  # pragma: no cover
        raise DatasetError("PNG encoding failed")
    return buf.tobytes()


def decode_png(
    data: bytes, path: Path | str, *, labels: bool, shape: tuple[int, int]
) -> np.ndarray:
    """Decode PNG bytes read from ``path`` into RGB (H, W, 3) or labels (H, W), checking the shape.

    Raises:
        DatasetError: naming ``path`` when the bytes are not a PNG of the expected shape.
    """
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    want = shape if labels else (*shape, 3)
    if img is None:
        raise DatasetError(f"{path}: not a readable PNG (truncated or corrupted)")
    if img.dtype != np.uint8 or img.shape != want:
        raise DatasetError(
            f"{path}: expected a uint8 image of shape {want}, got {img.dtype} {img.shape}"
        )
    return img if labels else np.ascontiguousarray(img[..., ::-1])


def dump_json(obj: Any) -> bytes:
    """The dataset's JSON encoding (stable: same object, same bytes)."""
    return (json.dumps(obj, indent=1, allow_nan=False) + "\n").encode()


def load_json(path: Path, what: str = "dataset file") -> Any:
    """Read a JSON file of a dataset; ``DatasetError`` names it when missing or malformed.

    The one JSON reader, ``lfe_vision.jsonfile.read_json``: ``cannot read WHAT PATH: no such
    file``, ``WHAT PATH is corrupted (not JSON: ...)``.
    """
    return read_json(path, what=what, error=DatasetError)


def file_problem(data_or_path: bytes | Path, entry: Mapping[str, Any]) -> str | None:
    """What is wrong with a file against its recorded size and SHA-256, or None when intact.

    ``entry``: the file's record in an episode (``{"bytes": N, "sha256": HEX}``).
    ``data_or_path``: the file's bytes, or its path (then read here: ``missing`` when absent).
    The size is checked first (a cheap sign of a truncated file), then the checksum.
    """
    if isinstance(data_or_path, (bytes, bytearray, memoryview)):
        data: bytes | None = bytes(data_or_path)
        size = len(data)
    else:
        data, path = None, Path(data_or_path)
        try:
            size = path.stat().st_size
        except FileNotFoundError:
            return "missing"
        except OSError as exc:
            return f"cannot be read ({exc})"
        if not path.is_file():
            return "not a file"
    if size != entry["bytes"]:
        return f"{size} bytes, expected {entry['bytes']} (truncated?)"
    try:
        digest = sha256_bytes(data) if data is not None else sha256_file(path)
    except OSError as exc:
        return f"cannot be read ({exc})"
    return None if digest == entry["sha256"] else "checksum mismatch (corrupted)"


def steps_to_numpy(table: pa.Table) -> np.ndarray:
    """The step table as a numpy structured array of ``STEP_DTYPE``."""
    out = np.empty(table.num_rows, dtype=STEP_DTYPE)
    for name in STEP_COLUMN_NAMES:
        out[name] = table.column(name).to_numpy()
    return out
