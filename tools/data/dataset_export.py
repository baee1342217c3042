"""``lfe dataset export``: a dataset as COCO or LeRobot v3, locked while it is written.

The export itself is ``lfe_vision.dataset.export.export_dataset`` (checked source, a folder
swapped in whole); this entry point adds the output lock (``lfe_vision.outputs``): the lock file
is ``.OUT.lock`` beside ``OUT``, not inside it, since ``OUT`` appears only when it is whole.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lfe_vision.dataset.export import FORMATS, check_new_output, export_dataset, format_export
from lfe_vision.outputs import output_lock
from lfe_vision.progress import Progress

__all__ = ["FORMATS", "export", "format_export"]


def export(
    source: str | Path,
    format: str,
    out: str | Path,
    *,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Export ``source`` as ``format`` into the new folder ``out`` (see the module docstring)."""
    out = check_new_output(out)
    with output_lock(out, kind="file"):
        return export_dataset(source, format, out, progress=progress)
