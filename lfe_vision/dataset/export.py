"""Export a dataset to a format today's tools read: COCO (detectors) or LeRobot v3 (policies).

``export_dataset(src, fmt, out)``: the source is checked first, every file against its recorded
size and SHA-256 (``verify_dataset(images=False)``), and a damaged one is refused with one
``DatasetError`` line before anything is written. The export is then written into ``OUT.new``
and swapped in whole (``lfe_vision.checkpoint.replace_folder``): an interrupted or failed export
leaves no ``OUT`` (at most ``OUT.new``, which the next export removes). ``OUT`` must not exist:
an export never writes into, or replaces, a folder it did not make in this call.

The formats: ``export_coco`` (``lfe_vision.dataset.export_coco``) and ``export_lerobot``
(``lfe_vision.dataset.export_lerobot``). Both stream episode by episode and are deterministic:
the same source gives the same bytes, in every file.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from lfe_vision.checkpoint import replace_folder
from lfe_vision.dataset.reader import Dataset
from lfe_vision.dataset.verify import verify_dataset
from lfe_vision.errors import ConfigError, DatasetError
from lfe_vision.progress import Progress, Steps

#: Export formats.
FORMATS = ("coco", "lerobot")


def check_new_output(out: str | Path) -> Path:
    """``out`` as a path; ``DatasetError`` when it exists (an export makes a new folder)."""
    out = Path(out)
    if out.exists() or out.is_symlink():
        raise DatasetError(f"{out} already exists; remove it or choose another --out")
    return out


def checked_source(path: str | Path) -> Dataset:
    """Open the dataset at ``path`` after checking every file; one-line ``DatasetError`` if not."""
    report = verify_dataset(path, images=False)
    if not report.ok:
        first = report.problems[0]
        more = f" (and {len(report.problems) - 1} more)" if len(report.problems) > 1 else ""
        raise DatasetError(
            f"{path}: damaged dataset, nothing exported: {first}{more}; "
            f"`lfe dataset verify {path}` lists every problem"
        )
    return Dataset.open(path)


def export_dataset(
    source: str | Path,
    fmt: str,
    out: str | Path,
    *,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Export the dataset ``source`` as ``fmt`` (``FORMATS``) into the new folder ``out``.

    Returns a summary: format, paths, episodes, frames, seconds, frames per second and the
    format's own counts.

    Raises:
        ConfigError: unknown format, or its optional packages are missing.
        DatasetError: ``out`` exists, or the source is damaged (before anything is written).
    """
    if fmt not in FORMATS:
        raise ConfigError(f"unknown export format {fmt!r}; known: {list(FORMATS)}")
    out = check_new_output(out)
    start = time.perf_counter()
    ds = checked_source(source)
    if fmt == "coco":
        from lfe_vision.dataset.export_coco import check_coco_source
        from lfe_vision.dataset.export_coco import export_coco as write

        check_coco_source(ds)
    else:
        from lfe_vision.dataset.export_lerobot import check_lerobot_packages
        from lfe_vision.dataset.export_lerobot import export_lerobot as write

        check_lerobot_packages()
    bar = Steps(progress, len(ds), label="export", unit="episodes", every=2.0)
    frames = 0

    def exported(n: int) -> None:
        nonlocal frames
        frames += n
        fps = frames / bar.elapsed if bar.elapsed > 0 else 0.0
        bar.advance(note=f"{frames} frames exported, {fps:.1f} frames/s")

    counts = replace_folder(out, lambda folder: write(ds, folder, exported))
    seconds = time.perf_counter() - start
    return {
        "format": fmt,
        "source": str(source),
        "out": str(out),
        "episodes": len(ds),
        "frames": ds.n_frames,
        "seconds": round(seconds, 3),
        "frames_per_second": round(ds.n_frames / seconds, 1) if seconds > 0 else None,
        **counts,
    }


def format_export(result: dict[str, Any]) -> str:
    """The line ``lfe dataset export`` prints."""
    return (
        f"exported {result['episodes']} episodes, {result['frames']} frames as "
        f"{result['format']} to {result['out']} in {result['seconds']:.1f} s "
        f"({result['frames_per_second']} frames/s)"
    )
