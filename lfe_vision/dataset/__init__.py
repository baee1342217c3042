"""Rendered datasets: the format (``datasets/README.md``), reader, verification and summaries.

Pure numpy / pyarrow / OpenCV; never imports ``sim_render`` (the writer lives there, in
``lfe_tools.data.dataset_writer``).

Public: what ``__all__`` lists: ``Dataset.open(path)`` and its ``Episode`` / ``FrameSequence``
/ ``FrameArrays`` views, ``load_arrays``, ``verify_dataset`` (``VerifyReport``, ``Problem``),
``dataset_info``, ``DatasetError`` and the format constants. ``replay`` and ``view`` (perception
replays, Rerun views) are importable modules, not re-exported here.
"""

from lfe_vision.dataset.format import (
    FORMAT_NAME,
    FORMAT_VERSION,
    OUTCOME_NAMES,
    SEGMENTATION_LABELS,
    STEP_COLUMN_NAMES,
    STEP_COLUMNS,
    STEP_DTYPE,
    STEP_SCHEMA,
)
from lfe_vision.dataset.reader import Dataset, Episode, FrameArrays, FrameSequence, load_arrays
from lfe_vision.dataset.summary import dataset_info
from lfe_vision.dataset.verify import Problem, VerifyReport, verify_dataset
from lfe_vision.errors import DatasetError

__all__ = [
    "Dataset",
    "DatasetError",
    "Episode",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "FrameArrays",
    "FrameSequence",
    "OUTCOME_NAMES",
    "Problem",
    "SEGMENTATION_LABELS",
    "STEP_COLUMNS",
    "STEP_COLUMN_NAMES",
    "STEP_DTYPE",
    "STEP_SCHEMA",
    "VerifyReport",
    "dataset_info",
    "load_arrays",
    "verify_dataset",
]
