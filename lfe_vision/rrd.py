"""Rerun recording files (``.rrd``), written the project's one way: atomically.

``with rrd_file(path, "lfe_replay", recording_id="replay-7") as rec: rec.log(...)`` streams
the recording into a unique temporary file beside ``path`` (``lfe_vision.jsonfile.atomic_path``)
and, once the block ends and everything is flushed, renames it over ``path``. An interrupted or
failed recording therefore leaves the previous file in place and no partial one.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from lfe_vision.jsonfile import atomic_path


@contextmanager
def rrd_file(path: str | Path, application_id: str, *, recording_id: str) -> Iterator[Any]:
    """A ``rerun.RecordingStream`` saved to ``path`` when the block ends (parents created)."""
    import rerun as rr

    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        rec.save(str(tmp))
        try:
            yield rec
            rec.flush()  # blocks until every message is in the file
        finally:
            rec.disconnect()
