"""Read a rendered dataset: ``Dataset.open(DIR)``, episodes, lazy frames, the step table.

``Dataset.open`` reads and checks the metadata file only (format name and version, completeness,
episode records); it raises ``DatasetError`` naming ``dataset.json`` when that is wrong. Episode
data is read lazily, when asked for, and every file read is checked against its recorded SHA-256
(``check=True``), so a truncated or corrupted frame or table raises ``DatasetError`` naming that
file, while the other episodes stay readable. ``verify_dataset`` checks everything at once.

Example::

    ds = Dataset.open("datasets/reference/reference_clean")
    ep = ds[0]
    frame = ep.frames[5]            # (480, 512, 3) uint8 RGB, decoded on access
    steps = ep.steps()              # numpy structured array, one row per frame
    table = ds.table()              # all episodes as one pyarrow table
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, overload

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lfe_vision.dataset.format import (
    EPISODES_DIR,
    FORMAT_NAME,
    FORMAT_VERSION,
    FRAMES_DIR,
    METADATA_FILE,
    OUTCOME_NAMES,
    SEGMENTATION_DIR,
    STEP_COLUMN_NAMES,
    STEP_DTYPE,
    STEP_SCHEMA,
    STEPS_FILE,
    decode_png,
    episode_name,
    file_problem,
    frame_name,
    load_json,
    steps_to_numpy,
)
from lfe_vision.errors import DatasetError
from lfe_vision.features import FEATURE_NAMES, Features, Side
from lfe_vision.fileformat import header_problem

#: Keys every metadata file has.
METADATA_KEYS = (
    "format",
    "format_version",
    "complete",
    "name",
    "seed",
    "recipe",
    "scene_config",
    "camera",
    "software",
    "fps",
    "segmentation_labels",
    "n_episodes",
    "n_frames",
    "episodes",
)
#: Keys every episode record has.
EPISODE_KEYS = (
    "index",
    "name",
    "n_frames",
    "outcome",
    "seed",
    "placement",
    "appearance",
    "segmentation",
    "files",
)


@dataclass(frozen=True)
class MetadataCheck:
    """What ``check_metadata`` found: problems, whether they are fatal, unusable episode records."""

    problems: tuple[str, ...]
    fatal: bool = False
    bad_records: frozenset[int] = frozenset()


def check_metadata(meta: Any) -> MetadataCheck:
    """Check a parsed metadata object; ``fatal`` means nothing else can be checked."""
    problem = header_problem(
        meta,
        FORMAT_NAME,
        FORMAT_VERSION,
        what=f"{FORMAT_NAME} metadata file",
        version_key="format_version",
    )
    if problem is not None:
        return MetadataCheck((problem,), True)
    missing = [f"missing key {k!r}" for k in METADATA_KEYS if k not in meta]
    if missing:
        return MetadataCheck(tuple(missing), True)
    problems = []
    if meta["complete"] is not True:
        problems.append(
            "incomplete dataset: `lfe dataset make` was interrupted; run it again with --resume"
        )
    cam = meta["camera"]
    if not isinstance(cam, dict) or not all(
        isinstance(cam.get(k), int) and cam[k] > 0 for k in ("width", "height")
    ):
        return MetadataCheck(
            (*problems, f"camera must hold positive int width and height, got {cam!r}"), True
        )
    episodes = meta["episodes"]
    if not isinstance(episodes, list):
        return MetadataCheck(
            (*problems, f"episodes must be a list, got {type(episodes).__name__}"), True
        )
    if meta["n_episodes"] != len(episodes):
        problems.append(f"n_episodes = {meta['n_episodes']!r} but {len(episodes)} episode records")
    total = 0
    bad: set[int] = set()
    for pos, rec in enumerate(episodes):
        msg = _record_problem(pos, rec)
        if msg:
            problems.append(f"episodes[{pos}]: {msg}")
            bad.add(pos)
        else:
            total += rec["n_frames"]
    if meta["n_frames"] != total and not bad:
        problems.append(f"n_frames = {meta['n_frames']!r} but the episodes hold {total}")
    return MetadataCheck(tuple(problems), False, frozenset(bad))


def _record_problem(pos: int, rec: Any) -> str | None:
    """What is wrong with one episode record, or None."""
    if not isinstance(rec, dict):
        return "expected an object"
    missing = [k for k in EPISODE_KEYS if k not in rec]
    if missing:
        return f"missing key(s) {missing}"
    if rec["index"] != pos or rec["name"] != episode_name(pos):
        return f"index/name {rec['index']!r}/{rec['name']!r}, expected {pos}/{episode_name(pos)!r}"
    n = rec["n_frames"]
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        return f"n_frames must be a positive int, got {n!r}"
    if rec["outcome"] not in OUTCOME_NAMES.values():
        return f"unknown outcome {rec['outcome']!r}"
    files = rec["files"]
    if not isinstance(files, dict) or not all(
        isinstance(v, dict) and isinstance(v.get("sha256"), str) and isinstance(v.get("bytes"), int)
        for v in files.values()
    ):
        return "files must map names to {sha256, bytes}"
    expected = expected_files(n, bool(rec["segmentation"]))
    absent = [f for f in expected if f not in files]
    if absent:
        return f"no checksum recorded for {absent[:3]}{'...' if len(absent) > 3 else ''}"
    extra = sorted(set(files) - set(expected))
    if extra:
        return f"unexpected files recorded {extra[:3]}"
    return None


def expected_files(n_frames: int, segmentation: bool) -> list[str]:
    """Relative paths (inside an episode folder) of every data file an episode must have."""
    names = [f"{FRAMES_DIR}/{frame_name(k)}" for k in range(n_frames)]
    if segmentation:
        names += [f"{SEGMENTATION_DIR}/{frame_name(k)}" for k in range(n_frames)]
    return [*names, STEPS_FILE]


def read_steps_table(data: bytes, path: Path, n_frames: int) -> pa.Table:
    """Parse and check a step table's bytes; raise DatasetError naming ``path`` when it is bad.

    Read on the calling thread only (``ParquetFile.read(use_threads=False)``, no pre-buffering):
    ``pq.read_table`` scans through Arrow's thread pools, and a pool thread could drop the last
    reference to ``data`` (a Python object, so it takes the GIL) after the read had returned. If
    the interpreter was finalising by then, that thread was ended inside a C++ destructor and
    the process aborted with ``terminate called without an active exception`` (exit 134) after
    the command had succeeded (Apache Arrow issue 34314; docs/reliability.md, "Exit status").
    """
    try:
        with pq.ParquetFile(pa.BufferReader(data), pre_buffer=False) as parquet:
            table = parquet.read(use_threads=False)
    except Exception as exc:  # pyarrow raises several types for broken files
        raise DatasetError(f"{path}: not a readable Parquet table ({exc})") from None
    problems = table_problems(table, n_frames)
    if problems:
        raise DatasetError(f"{path}: {'; '.join(problems)}")
    return table


def table_problems(table: pa.Table, n_frames: int) -> list[str]:
    """Everything wrong with a step table's columns and rows."""
    problems = []
    names = table.schema.names
    missing = [c for c in STEP_COLUMN_NAMES if c not in names]
    extra = [c for c in names if c not in STEP_COLUMN_NAMES]
    if missing:
        problems.append(f"missing column(s) {missing}")
    if extra:
        problems.append(f"unexpected column(s) {extra}")
    for field in STEP_SCHEMA:
        if field.name in names and table.schema.field(field.name).type != field.type:
            problems.append(
                f"column {field.name!r} has type {table.schema.field(field.name).type}, "
                f"expected {field.type}"
            )
    if problems:
        return problems
    if table.num_rows != n_frames:
        return [f"{table.num_rows} rows, expected {n_frames} (one per frame)"]
    steps = table.column("step").to_numpy()
    if not np.array_equal(steps, np.arange(n_frames)):
        problems.append("column 'step' is not 0, 1, ..., n-1")
    for name in STEP_COLUMN_NAMES:
        if table.column(name).null_count:
            problems.append(f"column {name!r} has nulls")
    return problems


class FrameSequence(Sequence[np.ndarray]):
    """Lazy frames of one episode: ``seq[k]`` reads and decodes frame ``k`` (negative k allowed)."""

    def __init__(self, episode: Episode, folder: str, labels: bool) -> None:
        self._episode = episode
        self._folder = folder
        self._labels = labels

    def __len__(self) -> int:
        return len(self._episode)

    @overload
    def __getitem__(self, k: int) -> np.ndarray: ...
    @overload
    def __getitem__(self, k: slice) -> list[np.ndarray]: ...
    def __getitem__(self, k: int | slice) -> np.ndarray | list[np.ndarray]:
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        n = len(self)
        if not -n <= k < n:
            raise IndexError(f"frame {k} out of range for an episode of {n} frames")
        k %= n
        rel = f"{self._folder}/{frame_name(k)}"
        ep = self._episode
        return decode_png(
            ep.read_file(rel), ep.path / rel, labels=self._labels, shape=ep.image_shape
        )

    def __iter__(self) -> Iterator[np.ndarray]:
        for k in range(len(self)):
            yield self[k]


class Episode:
    """One episode of a dataset: metadata from its record, data read lazily from its folder."""

    def __init__(
        self,
        root: Path,
        record: dict[str, Any],
        image_shape: tuple[int, int],
        *,
        check: bool = True,
    ) -> None:
        self.root = root
        self.record = record
        self.image_shape = image_shape
        self.check = check
        self._table: pa.Table | None = None

    # Metadata -------------------------------------------------------------------------------
    @property
    def index(self) -> int:
        """Position in the dataset."""
        return int(self.record["index"])

    @property
    def name(self) -> str:
        """Folder name (``ep_00000``)."""
        return str(self.record["name"])

    @property
    def path(self) -> Path:
        """The episode's folder."""
        return self.root / EPISODES_DIR / self.name

    @property
    def outcome(self) -> str:
        """How the episode ended (an ``OUTCOME_NAMES`` value)."""
        return str(self.record["outcome"])

    @property
    def placement(self) -> dict[str, Any]:
        """The initial placement (robot pose, ball position)."""
        return dict(self.record["placement"])

    @property
    def appearance(self) -> dict[str, Any]:
        """Light, colour and noise settings this episode was rendered with."""
        return dict(self.record["appearance"])

    @property
    def has_segmentation(self) -> bool:
        """True when the episode stores a segmentation track."""
        return bool(self.record["segmentation"])

    def __len__(self) -> int:
        return int(self.record["n_frames"])

    def __repr__(self) -> str:
        return f"Episode({self.name!r}, frames={len(self)}, outcome={self.outcome!r})"

    # Data -----------------------------------------------------------------------------------
    def read_file(self, rel: str) -> bytes:
        """Bytes of a file of this episode, checked against its recorded size and SHA-256."""
        entry = self.record["files"].get(rel)
        path = self.path / rel
        if entry is None:
            raise DatasetError(f"{path}: not part of episode {self.name}")
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise DatasetError(f"{path}: missing") from None
        except OSError as exc:
            raise DatasetError(f"{path}: cannot be read ({exc})") from None
        if self.check and (problem := file_problem(data, entry)) is not None:
            raise DatasetError(f"{path}: {problem}")
        return data

    @property
    def frames(self) -> FrameSequence:
        """The RGB frames, (H, W, 3) uint8, decoded lazily."""
        return FrameSequence(self, FRAMES_DIR, labels=False)

    @property
    def segmentation(self) -> FrameSequence | None:
        """The segmentation labels, (H, W) uint8 (``SEGMENTATION_LABELS``), or None when absent."""
        return FrameSequence(self, SEGMENTATION_DIR, labels=True) if self.has_segmentation else None

    def frame(self, k: int) -> np.ndarray:
        """Frame ``k`` (random access)."""
        return self.frames[k]

    def table(self) -> pa.Table:
        """The step table (one row per frame) as a pyarrow table (read once, then cached)."""
        if self._table is None:
            data = self.read_file(STEPS_FILE)
            self._table = read_steps_table(data, self.path / STEPS_FILE, len(self))
        return self._table

    def steps(self) -> np.ndarray:
        """The step table as a numpy structured array (``STEP_DTYPE``)."""
        return steps_to_numpy(self.table())

    def ground_truth(self) -> np.ndarray:
        """(n_frames, 5) ground-truth feature vectors, NaN where an object is hidden."""
        t = self.table()
        return np.stack([t.column(n).to_numpy() for n in FEATURE_NAMES], axis=1)

    def features(self, k: int) -> Features:
        """Ground-truth ``Features`` of frame ``k`` (with the stored last-seen sides)."""
        row = self.steps()[k]
        return Features.from_vector(
            np.array([row[n] for n in FEATURE_NAMES]),
            ball_side=Side(int(row["ball_side"])),
            goal_side=Side(int(row["goal_side"])),
        )


class Dataset:
    """A rendered dataset folder (see ``datasets/README.md``)."""

    def __init__(self, root: Path, metadata: dict[str, Any], *, check: bool = True) -> None:
        self.root = root
        self.metadata = metadata
        cam = metadata["camera"]
        shape = (int(cam["height"]), int(cam["width"]))
        self._episodes = tuple(
            Episode(root, rec, shape, check=check) for rec in metadata["episodes"]
        )

    @classmethod
    def open(cls, path: str | Path, *, check: bool = True) -> Dataset:
        """Open a dataset folder, checking its metadata file.

        Args:
            path: the dataset folder.
            check: verify every file read against its recorded size and SHA-256.

        Raises:
            DatasetError: naming the metadata file when it is missing, malformed, of another format
                version, or the dataset is incomplete.
        """
        if not isinstance(path, (str, Path)):
            raise DatasetError(f"a dataset is opened from a folder path, got {path!r}")
        root = Path(path)
        if not root.is_dir():
            raise DatasetError(f"{root}: no such dataset folder")
        meta_path = root / METADATA_FILE
        meta = load_json(meta_path, "dataset metadata")
        found = check_metadata(meta)
        if found.problems:
            raise DatasetError(f"{meta_path}: {'; '.join(found.problems)}")
        return cls(root, meta, check=check)

    # Metadata -------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        """The recipe's name."""
        return str(self.metadata["name"])

    @property
    def recipe(self) -> dict[str, Any]:
        """The (normalised) recipe the dataset was rendered from."""
        return self.metadata["recipe"]

    @property
    def scene_config(self) -> dict[str, Any]:
        """The ``SceneConfig`` fields (``sim_render.SceneConfig.from_dict`` rebuilds it)."""
        return self.metadata["scene_config"]

    @property
    def camera(self) -> dict[str, Any]:
        """Camera intrinsics: focal_px, width, height, fovy_deg, cx, cy."""
        return self.metadata["camera"]

    @property
    def seed(self) -> int:
        """The recipe's seed."""
        return int(self.metadata["seed"])

    @property
    def n_frames(self) -> int:
        """Frames in all episodes."""
        return int(self.metadata["n_frames"])

    @property
    def episodes(self) -> tuple[Episode, ...]:
        """All episodes (handles; their data is read on access)."""
        return self._episodes

    def __len__(self) -> int:
        return len(self._episodes)

    def __getitem__(self, i: int) -> Episode:
        n = len(self._episodes)
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)):
            raise DatasetError(f"{self.root}: episode index must be an int, got {i!r}")
        if not -n <= i < n:
            raise DatasetError(
                f"{self.root}: episode {int(i)} is out of range; the dataset has {n} episodes"
                + (f" (0..{n - 1})" if n else "")
            )
        return self._episodes[int(i)]

    def __iter__(self) -> Iterator[Episode]:
        return iter(self._episodes)

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r}, episodes={len(self)}, frames={self.n_frames})"

    def table(self) -> pa.Table:
        """The step tables of all episodes, concatenated (column ``episode`` tells them apart)."""
        return pa.concat_tables([ep.table() for ep in self._episodes])

    def steps(self) -> np.ndarray:
        """All step tables as one numpy structured array."""
        return steps_to_numpy(self.table())


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class FrameArrays:
    """Frames of a dataset loaded into arrays (the shape of ``sim_render.frameset.FrameSet``)."""

    frames: np.ndarray  # (N, H, W, 3) uint8 RGB
    segmentation: np.ndarray | None  # (N, H, W) uint8 labels
    truth: np.ndarray  # (N, 5) float64, NaN where hidden
    ball_visible: np.ndarray  # (N,) bool
    goal_visible: np.ndarray  # (N,) bool
    index: np.ndarray  # (N, 2) int: (episode, frame) of each row
    seed: int  # the dataset's seed

    def __len__(self) -> int:
        return len(self.frames)


def load_arrays(
    ds: Dataset, *, frames: int | None = None, segmentation: bool = False
) -> FrameArrays:
    """Load ``frames`` frames of ``ds`` (all when None), evenly spread over the whole dataset.

    Args:
        ds: an open dataset.
        frames: how many frames to load (at most the dataset's count); None loads every frame.
        segmentation: also load the label images (raises when the dataset has none).

    Raises:
        DatasetError: no segmentation track when one is asked for, or a broken file.
    """
    if segmentation and not all(ep.has_segmentation for ep in ds):
        raise DatasetError(
            f"{ds.root}: has no segmentation track (its recipe says "
            "segmentation = false); render one with segmentation = true"
        )
    pairs = [(ep.index, k) for ep in ds for k in range(len(ep))]
    if frames is not None:
        if frames < 1:
            raise DatasetError(f"frames must be >= 1, got {frames}")
        if frames < len(pairs):
            pick = np.unique(np.linspace(0, len(pairs) - 1, frames).round().astype(int))
            pairs = [pairs[i] for i in pick]
    steps = {ep.index: ep.steps() for ep in {ds[e] for e, _ in pairs}}
    imgs = np.stack([ds[e].frames[k] for e, k in pairs])
    seg = np.stack([ds[e].segmentation[k] for e, k in pairs]) if segmentation else None
    rows = np.array([steps[e][k] for e, k in pairs], dtype=STEP_DTYPE)
    truth = np.stack([rows[n] for n in FEATURE_NAMES], axis=1).astype(np.float64)
    return FrameArrays(
        imgs,
        seg,
        truth,
        rows["ball_visible"].copy(),
        rows["goal_visible"].copy(),
        np.array(pairs, dtype=np.int64).reshape(-1, 2),
        ds.seed,
    )
