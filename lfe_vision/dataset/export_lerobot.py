"""LeRobot dataset v3 export (``lfe dataset export --format lerobot``), for policy learning.

The layout of LeRobot's ``LeRobotDataset`` (codebase version ``v3.0``; the paths and templates
are those of ``lerobot/datasets/utils.py`` in LeRobot 0.4.4)::

    OUT/meta/info.json                          codebase_version, fps, features, totals, paths
    OUT/meta/stats.json                         min, max, mean, std, count of every feature
    OUT/meta/tasks.parquet                      the one task (pandas index = task, task_index)
    OUT/meta/episodes/chunk-000/file-000.parquet   one row per episode: length, data file,
                                                dataset_from_index / _to_index, outcome, stats/*
    OUT/data/chunk-000/file-000.parquet ...     one row per frame (features below); a new file
                                                once one holds ``data_files_size_in_mb``

Features (``FEATURES``): ``observation.state`` float32 (9,) = the five ground-truth features
(NaN where the object is hidden, as in the source) + ball/goal visibility (0/1) + ball/goal
side (-1, 0, 1); ``observation.images.front``, an ``image`` feature embedded in the Parquet
(the source's PNG bytes unchanged: lossless, byte for byte); ``action`` float32 (3,) = action
id (-1 on the last frame, where no action is taken) and the left and right wheel commands
(``lfe_vision.actions``; 0 on the last frame); ``next.reward`` (1 on the last frame of a
scored episode, else 0), ``next.done`` (the last frame), ``outcome`` (the source's code,
``OUTCOME_NAMES``), and LeRobot's ``timestamp``, ``frame_index``, ``episode_index``,
``index``, ``task_index``. ``fps`` is the source's (1 / control period, not an integer).

Stats: numeric features over their finite values (NaN of hidden objects left out), ``count``
the frames; the image's per channel in [0, 1] (shape (3, 1, 1)) from ``IMAGE_STATS_FRAMES``
frames spread over each episode, ``count`` those frames. Streams: one episode in memory.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lfe_vision.actions import Action
from lfe_vision.dataset.format import FRAMES_DIR, OUTCOME_NAMES, decode_png, frame_name
from lfe_vision.dataset.reader import Dataset, Episode
from lfe_vision.errors import ConfigError
from lfe_vision.features import FEATURE_NAMES
from lfe_vision.jsonfile import atomic_path, write_json

CODEBASE_VERSION = "v3.0"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
CHUNK_FILE_PATTERN = "chunk-{chunk_index:03d}/file-{file_index:03d}"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE_PATTERN + ".parquet"
DATA_PATH = "data/" + CHUNK_FILE_PATTERN + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE_PATTERN + ".mp4"
CHUNKS_SIZE = 1000  # files per chunk folder (LeRobot's DEFAULT_CHUNK_SIZE)
DATA_FILE_SIZE_MB = 100  # LeRobot's DEFAULT_DATA_FILE_SIZE_IN_MB
ROBOT_TYPE = "lfe_two_wheel_camera"
TASK = "Shoot the red ball into the blue goal."
IMAGE_KEY = "observation.images.front"
IMAGE_STATS_FRAMES = 4  # frames per episode the image stats are taken from

STATE_NAMES = (*FEATURE_NAMES, "ball_visible", "goal_visible", "ball_side", "goal_side")
ACTION_NAMES = ("action_id", "left_wheel", "right_wheel")

#: LeRobot's per-frame columns that every dataset has (``DEFAULT_FEATURES``).
_DEFAULT_FEATURES = {
    "timestamp": "float32",
    "frame_index": "int64",
    "episode_index": "int64",
    "index": "int64",
    "task_index": "int64",
}
_ARROW = {"float32": pa.float32(), "int64": pa.int64(), "int8": pa.int8(), "bool": pa.bool_()}
_WHEELS = np.array([[*Action(a).wheels] for a in range(9)] + [[0.0, 0.0]], dtype=np.float32)


def features(height: int, width: int) -> dict[str, dict[str, Any]]:
    """``info.json``'s ``features``: name -> dtype, shape, names (LeRobot's schema)."""
    out: dict[str, dict[str, Any]] = {
        "observation.state": {
            "dtype": "float32",
            "shape": [len(STATE_NAMES)],
            "names": list(STATE_NAMES),
        },
        IMAGE_KEY: {
            "dtype": "image",
            "shape": [height, width, 3],
            "names": ["height", "width", "channels"],
        },
        "action": {"dtype": "float32", "shape": [3], "names": list(ACTION_NAMES)},
        "next.reward": {"dtype": "float32", "shape": [1], "names": None},
        "next.done": {"dtype": "bool", "shape": [1], "names": None},
        "outcome": {"dtype": "int8", "shape": [1], "names": None},
    }
    for name, dtype in _DEFAULT_FEATURES.items():
        out[name] = {"dtype": dtype, "shape": [1], "names": None}
    return out


def arrow_schema(feats: dict[str, dict[str, Any]]) -> pa.Schema:
    """The data files' schema, with the Hugging Face ``datasets`` features in its metadata.

    The types and metadata are what ``datasets.Features`` (4.x, 5.x) gives for LeRobot's
    features (``get_hf_features_from_features``): ``Value`` for shape (1,), a fixed-length
    ``List`` for vectors, ``Image`` (struct of bytes and path) for images.
    """
    fields, hf = [], {}
    for name, ft in feats.items():
        if ft["dtype"] == "image":
            typ = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
            hf[name] = {"_type": "Image"}
        elif ft["shape"] == [1]:
            typ = _ARROW[ft["dtype"]]
            hf[name] = {"dtype": ft["dtype"], "_type": "Value"}
        else:
            typ = pa.list_(_ARROW[ft["dtype"]], ft["shape"][0])
            hf[name] = {
                "feature": {"dtype": ft["dtype"], "_type": "Value"},
                "length": ft["shape"][0],
                "_type": "List",
            }
        fields.append(pa.field(name, typ))
    meta = {"huggingface": json.dumps({"info": {"features": hf}})}
    return pa.schema(fields, metadata=meta)


def episode_columns(ep: Episode, start: int) -> dict[str, np.ndarray]:
    """The numeric per-frame columns of one episode (``start``: its first global index)."""
    s = ep.steps()
    n = len(s)
    state = np.stack([s[name].astype(np.float32) for name in STATE_NAMES], axis=1)
    action = np.empty((n, 3), dtype=np.float32)
    action[:, 0] = s["action"]
    action[:, 1:] = _WHEELS[np.where(s["action"] >= 0, s["action"], 9)]
    done = np.zeros(n, dtype=bool)
    done[-1] = True
    reward = np.zeros(n, dtype=np.float32)
    reward[-1] = 1.0 if OUTCOME_NAMES[int(s["outcome"][-1])] == "scored" else 0.0
    return {
        "observation.state": state,
        "action": action,
        "next.reward": reward,
        "next.done": done,
        "outcome": s["outcome"].astype(np.int8),
        "timestamp": s["time"].astype(np.float32),
        "frame_index": s["step"].astype(np.int64),
        "episode_index": np.full(n, ep.index, dtype=np.int64),
        "index": np.arange(start, start + n, dtype=np.int64),
        "task_index": np.zeros(n, dtype=np.int64),
    }


class _Moments:
    """Running min, max, sum, sum of squares and count of finite values, per dimension."""

    def __init__(self) -> None:
        self.lo = self.hi = self.sum = self.sq = self.n = None

    def add(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
        ok = np.isfinite(x)
        z = np.where(ok, x, 0.0)
        lo = np.where(ok, x, np.inf).min(axis=0)
        hi = np.where(ok, x, -np.inf).max(axis=0)
        if self.n is None:
            self.lo, self.hi = lo, hi
            self.sum, self.sq, self.n = z.sum(0), (z * z).sum(0), ok.sum(0)
        else:
            self.lo, self.hi = np.minimum(self.lo, lo), np.maximum(self.hi, hi)
            self.sum, self.sq = self.sum + z.sum(0), self.sq + (z * z).sum(0)
            self.n = self.n + ok.sum(0)

    def merge(self, other: _Moments) -> None:
        """Add the values ``other`` has seen."""
        if other.n is None:
            return
        if self.n is None:
            self.lo, self.hi, self.sum, self.sq, self.n = (
                other.lo,
                other.hi,
                other.sum,
                other.sq,
                other.n,
            )
            return
        self.lo, self.hi = np.minimum(self.lo, other.lo), np.maximum(self.hi, other.hi)
        self.sum, self.sq, self.n = self.sum + other.sum, self.sq + other.sq, self.n + other.n

    def stats(self, count: int, shape: tuple[int, ...]) -> dict[str, list]:
        """LeRobot's stats entry (NaN, where a dimension had no finite value, as null)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self.sum / self.n
            std = np.sqrt(np.maximum(self.sq / self.n - mean * mean, 0.0))

        def out(v: np.ndarray) -> list:
            obj = np.asarray(v, dtype=np.float64).astype(object)
            obj[~np.isfinite(np.asarray(v, dtype=np.float64))] = None
            return obj.reshape(shape).tolist()

        return {
            "min": out(self.lo),
            "max": out(self.hi),
            "mean": out(mean),
            "std": out(std),
            "count": [int(count)],
        }


def _image_column(ep: Episode, sample: set[int], moments: _Moments) -> pa.Array:
    """The episode's frames as Image structs (the stored PNG bytes); sampled frames to stats."""
    blobs, paths = [], []
    for k in range(len(ep)):
        rel = f"{FRAMES_DIR}/{frame_name(k)}"
        data = ep.read_file(rel)
        if k in sample:
            img = decode_png(data, ep.path / rel, labels=False, shape=ep.image_shape)
            moments.add(img.reshape(-1, 3) / 255.0)  # per channel, over every pixel
        blobs.append(data)
        paths.append(f"frame-{k:06d}.png")
    return pa.StructArray.from_arrays(
        [pa.array(blobs, pa.binary()), pa.array(paths, pa.string())], names=["bytes", "path"]
    )


def check_lerobot_packages() -> None:
    """Refuse at once when pandas (for ``meta/tasks.parquet``) is not installed."""
    try:
        import pandas  # noqa: F401
    except ImportError:
        raise ConfigError("the LeRobot export needs pandas: pip install -e '.[export]'") from None


def _tasks_table(folder: Path) -> None:
    check_lerobot_packages()
    import pandas as pd

    path = folder / TASKS_PATH
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        pd.DataFrame({"task_index": [0]}, index=[TASK]).to_parquet(tmp)


def export_lerobot(
    ds: Dataset,
    folder: Path,
    on_episode: Callable[[int], None] | None = None,
    *,
    data_file_size_mb: float = DATA_FILE_SIZE_MB,
) -> dict[str, Any]:
    """Write ``ds`` as a LeRobot v3 dataset into the empty ``folder``; returns counts.

    ``on_episode(frames)`` is called after each episode (progress); a data file is closed and
    the next begun once it holds ``data_file_size_mb`` (LeRobot's rule, at episode boundaries).
    """
    _tasks_table(folder)
    height, width = int(ds.camera["height"]), int(ds.camera["width"])
    feats = features(height, width)
    schema = arrow_schema(feats)
    numeric = [k for k, f in feats.items() if f["dtype"] != "image"]
    totals = {k: _Moments() for k in numeric}
    image_totals, images_sampled = _Moments(), 0
    chunk, file, file_bytes, writer = 0, 0, 0, None
    episodes: list[dict[str, Any]] = []
    start = 0
    try:
        for ep in ds:
            n = len(ep)
            cols = episode_columns(ep, start)
            picks = np.linspace(0, n - 1, min(n, IMAGE_STATS_FRAMES)).round().astype(int)
            sample = {int(i) for i in picks}
            ep_image = _Moments()
            image = _image_column(ep, sample, ep_image)
            arrays = {IMAGE_KEY: image}
            arrays.update({k: _to_arrow(v, schema.field(k).type) for k, v in cols.items()})
            table = pa.Table.from_arrays([arrays[f.name] for f in schema], schema=schema)
            if writer is None:
                path = folder / DATA_PATH.format(chunk_index=chunk, file_index=file)
                path.parent.mkdir(parents=True, exist_ok=True)
                writer = pq.ParquetWriter(path, schema, compression="snappy")
            writer.write_table(table)
            file_bytes += table.nbytes
            record: dict[str, Any] = {
                "episode_index": ep.index,
                "tasks": [TASK],
                "length": n,
                "data/chunk_index": chunk,
                "data/file_index": file,
                "dataset_from_index": start,
                "dataset_to_index": start + n,
                "meta/episodes/chunk_index": 0,
                "meta/episodes/file_index": 0,
                "outcome": ep.outcome,
            }
            for k in numeric:
                m = _Moments()
                m.add(cols[k])
                totals[k].add(cols[k])
                for stat, v in m.stats(n, tuple(feats[k]["shape"])).items():
                    record[f"stats/{k}/{stat}"] = v
            for stat, v in ep_image.stats(len(sample), (3, 1, 1)).items():
                record[f"stats/{IMAGE_KEY}/{stat}"] = v
            image_totals.merge(ep_image)
            images_sampled += len(sample)
            episodes.append(record)
            start += n
            if file_bytes >= data_file_size_mb * 1024 * 1024:
                writer.close()
                writer, file_bytes = None, 0
                chunk, file = (chunk + 1, 0) if file == CHUNKS_SIZE - 1 else (chunk, file + 1)
            if on_episode is not None:
                on_episode(n)
    finally:
        if writer is not None:
            writer.close()
    ep_path = folder / EPISODES_PATH.format(chunk_index=0, file_index=0)
    ep_path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(ep_path) as tmp:
        pq.write_table(pa.Table.from_pylist(episodes), tmp, compression="snappy")
    stats = {k: totals[k].stats(start, tuple(feats[k]["shape"])) for k in numeric}
    stats[IMAGE_KEY] = image_totals.stats(images_sampled, (3, 1, 1))
    write_json(folder / STATS_PATH, stats, indent=4, allow_nan=False)
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": len(ds),
        "total_frames": start,
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": data_file_size_mb,
        "video_files_size_in_mb": 200,
        "fps": ds.metadata["fps"],
        "splits": {"train": f"0:{len(ds)}"},
        "data_path": DATA_PATH,
        "video_path": None,
        "features": feats,
        "lfe_source": {"name": ds.name, "seed": ds.seed, "outcome_codes": OUTCOME_NAMES},
    }
    write_json(folder / INFO_PATH, info, indent=4, allow_nan=False)  # last: marks a whole export
    files = {(e["data/chunk_index"], e["data/file_index"]) for e in episodes}
    return {"frames": start, "episodes": len(ds), "data_files": len(files)}


def _to_arrow(values: np.ndarray, typ: pa.DataType) -> pa.Array:
    if pa.types.is_fixed_size_list(typ):
        flat = pa.array(np.ascontiguousarray(values).ravel(), typ.value_type)
        return pa.FixedSizeListArray.from_arrays(flat, typ.list_size)
    return pa.array(values, typ)
