"""Render a dataset from a recipe: parallel, resumable, byte-identical for any worker count.

``make_dataset(recipe, out, workers=N, resume=...)`` renders the recipe's episodes
(``episode_render``) in ``N`` spawned worker processes (each creates its own MuJoCo renderer;
never fork after GL init; jobs of ``execution.run_jobs`` on its local backend, or Ray tasks with
``backend``) and writes each episode atomically: into ``out/.tmp/ep_NNNNN`` first, then one
rename to ``out/episodes/ep_NNNNN``. A killed run therefore leaves only whole episodes (plus
``.tmp``, which the next run removes); ``resume=True`` renders the missing ones.
``dataset.json`` is written at the start (``"complete": false``) and rewritten at the end with
every episode's record; it holds no times or paths, so the same recipe gives the same bytes.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa

import lfe_vision
from lfe_tools.data.dataset_jobs import make_episodes, worker_renderer
from lfe_tools.data.episode_render import EpisodeRenderer, write_episode
from lfe_tools.data.recipe import Recipe
from lfe_tools.running.execution import Backend, JobError, default_workers, run_jobs
from lfe_tools.running.shutdown import sigterm_as_interrupt
from lfe_vision.checkpoint import differences
from lfe_vision.dataset.format import (
    EPISODE_FILE,
    EPISODES_DIR,
    FORMAT_NAME,
    FORMAT_VERSION,
    METADATA_FILE,
    PARQUET_COMPRESSION,
    PNG_COMPRESSION,
    SEGMENTATION_LABELS,
    TMP_DIR,
    dump_json,
    episode_name,
    file_problem,
    load_json,
    write_bytes_atomic,
)
from lfe_vision.errors import ConfigError, DatasetError, RenderError
from lfe_vision.fileformat import check_header
from lfe_vision.jsonfile import as_json
from lfe_vision.outputs import DIR_LOCK, locks_outputs
from lfe_vision.progress import Progress, Steps
from sim_render.camera import CameraIntrinsics
from sim_render.gl import mujoco


def _labels(recipe: Recipe) -> dict[str, str]:
    """The segmentation labels a dataset of ``recipe`` can hold (distractor with distractors)."""
    from sim_render.presets import preset
    from sim_render.render import SEG_DISTRACTOR

    has = bool(preset(recipe.appearance).distractors)
    return {str(k): v for k, v in SEGMENTATION_LABELS.items() if k != SEG_DISTRACTOR or has}


def dataset_metadata(
    recipe: Recipe, episodes: list[dict[str, Any]], *, complete: bool
) -> dict[str, Any]:
    """The content of ``dataset.json`` (no times, paths or worker counts: deterministic)."""
    config = recipe.scene_config()
    intr = CameraIntrinsics.from_config(config)
    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "complete": complete,
        "name": recipe.name,
        "description": recipe.description,
        "seed": recipe.seed,
        "recipe": recipe.to_dict(),
        "scene_config": as_json(config.to_dict()),
        "camera": {
            "focal_px": intr.focal_px,
            "width": intr.width,
            "height": intr.height,
            "fovy_deg": intr.fovy_deg,
            "cx": intr.width / 2 - 0.5,
            "cy": intr.height / 2 - 0.5,
            "convention": "pixel (col, row) = (cx + u, cy - v); u right, v up, from the centre",
        },
        "fps": 1.0 / config.control_period,
        "frame_encoding": {
            "codec": "png",
            "channels": "rgb",
            "zlib_level": PNG_COMPRESSION,
            "strategy": "rle",
            "filter": "sub",
        },
        "table_encoding": {"format": "parquet", "compression": PARQUET_COMPRESSION},
        "segmentation_labels": _labels(recipe),
        "software": {
            "lfe_vision": lfe_vision.__version__,
            "mujoco": mujoco.__version__,
            "opencv": cv2.__version__,
            "numpy": np.__version__,
            "pyarrow": pa.__version__,
        },
        "n_episodes": len(episodes),
        "n_frames": sum(r["n_frames"] for r in episodes),
        "episodes": episodes,
    }


# Worker processes ---------------------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def _init_worker(recipe: dict[str, Any], root: str, parent_pid: int) -> None:
    # After execution's own set-up: die with the parent (SIGKILL too), Ctrl-C left to it.
    _WORKER.update(recipe=recipe, root=Path(root), parent=parent_pid)


def _work(index: int) -> dict[str, Any]:
    renderer = worker_renderer(EpisodeRenderer, _WORKER["recipe"])
    return write_episode(renderer, _WORKER["root"], index, _WORKER["parent"])


# The driver ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class MakeResult:
    """What ``make_dataset`` did."""

    path: Path
    episodes: int  # in the dataset
    written: int  # rendered by this run
    skipped: int  # already complete (resume)
    frames_written: int
    seconds: float
    workers: int

    @property
    def frames_per_second(self) -> float:
        """Frames written per second of wall time (0 when nothing was written)."""
        return self.frames_written / self.seconds if self.seconds > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        d = dataclasses.asdict(self)
        d["path"] = str(self.path)
        d["frames_per_second"] = round(self.frames_per_second, 2)
        return d


def format_make(result: MakeResult) -> str:
    """The one-line summary ``lfe dataset make`` prints."""
    r = result
    return (
        f"{r.path}: {r.episodes} episodes ({r.written} rendered, {r.skipped} already "
        f"complete), {r.frames_written} frames in {r.seconds:.1f} s ({r.frames_per_second:.1f} "
        f"frames/s, {r.workers} workers)"
    )


def _episode_intact(folder: Path, record: dict[str, Any]) -> bool:
    return all(file_problem(folder / rel, entry) is None for rel, entry in record["files"].items())


def _prepare(
    recipe: Recipe, out: Path, resume: bool, progress: Progress | None
) -> dict[int, dict[str, Any]]:
    """Check ``out`` and return the records of episodes already complete there."""
    meta_path = out / METADATA_FILE
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out}: exists and is not a folder")
    if meta_path.exists():
        if not resume:
            raise DatasetError(
                f"{out} already holds a dataset; pass --resume to finish it or choose another --out"
            )
        meta = load_json(meta_path, "dataset metadata to resume")
        check_header(
            meta,
            FORMAT_NAME,
            FORMAT_VERSION,
            what="dataset metadata to resume",
            error=DatasetError,
            source=meta_path,
            version_key="format_version",
        )
        if meta.get("recipe") != recipe.to_dict():
            raise DatasetError(
                f"{out} was made from a different recipe "
                f"({'; '.join(differences(meta.get('recipe'), recipe.to_dict()))}); "
                "use another --out"
            )
    elif out.exists() and any(p.name != DIR_LOCK for p in out.iterdir()):
        raise DatasetError(
            f"{out} is not empty and holds no {METADATA_FILE}; refusing to write into it"
        )
    (out / EPISODES_DIR).mkdir(parents=True, exist_ok=True)
    if (out / TMP_DIR).exists():
        shutil.rmtree(out / TMP_DIR)
    done: dict[int, dict[str, Any]] = {}
    for index in range(recipe.episodes):
        folder = out / EPISODES_DIR / episode_name(index)
        if not folder.exists():
            continue
        try:
            record = load_json(folder / EPISODE_FILE, "episode record")
            ok = (
                isinstance(record, dict)
                and record.get("index") == index
                and _episode_intact(folder, record)
            )
        except (DatasetError, KeyError, TypeError, AttributeError):
            ok = False
        if ok:
            done[index] = record
        else:
            if progress is not None:
                progress(f"make: {folder} is damaged; rendering it again")
            shutil.rmtree(folder)
    if not meta_path.exists() or not resume:
        write_bytes_atomic(meta_path, dump_json(dataset_metadata(recipe, [], complete=False)))
    return done


@sigterm_as_interrupt()  # SIGTERM stops like Ctrl-C: finished episodes kept, resume hint
@locks_outputs(out="dir")  # before _prepare, which removes .tmp: one writer per folder
def make_dataset(
    recipe: Recipe,
    out: str | Path,
    *,
    workers: int | None = None,
    resume: bool = False,
    progress: Progress | None = None,
    backend: Any = None,
) -> MakeResult:
    """Render ``recipe`` into the folder ``out``.

    Args:
        recipe: what to render (already validated).
        out: the dataset folder; created, or finished when ``resume`` is true.
        workers: worker processes (default: all cores); 1 renders in this process.
        resume: keep the complete episodes already in ``out`` and render the rest.
        progress: called with one line per episode written, at most every two seconds
            (``lfe_vision.progress``; None: quiet).
        backend: an ``execution.Backend``; with ``name="ray"`` the episodes are Ray tasks that
            return their files and this process writes them (same bytes; ``dataset_jobs``).
            None or ``local``: the worker processes above (``run_jobs``' local backend; the
            workers write the episodes themselves).

    Raises:
        DatasetError: ``out`` holds something else, or (with ``resume``) another recipe's data.
        RenderError: a worker process died (finished episodes stay; resume).
        KeyboardInterrupt: on Ctrl-C or SIGTERM, after stopping the workers; finished episodes
            stay, half-written ones are removed.
    """
    out = Path(out)
    n_workers = default_workers() if workers is None else int(workers)
    if n_workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers!r}")
    start = time.perf_counter()
    records = _prepare(recipe, out, resume, progress)
    todo = [i for i in range(recipe.episodes) if i not in records]
    n_workers = max(1, min(n_workers, len(todo)))
    bar = Steps(
        progress, recipe.episodes, label="make", unit="episodes", done=len(records), every=2.0
    )
    frames = 0

    def written_note() -> str:
        fps = frames / bar.elapsed if bar.elapsed > 0 else 0.0
        return f"{frames} frames written, {fps:.1f} frames/s"
    try:
        if todo and backend is not None and backend.name == "ray":

            def arrived(record: dict[str, Any]) -> None:
                nonlocal frames
                records[record["index"]] = record
                frames += record["n_frames"]
                bar.advance(note=written_note())

            on = dataclasses.replace(backend, workers=backend.workers or workers)
            make_episodes(EpisodeRenderer, recipe, out, todo, on, arrived)
        elif todo and n_workers == 1:
            renderer = EpisodeRenderer(recipe)
            try:
                for index in todo:
                    records[index] = write_episode(renderer, out, index)
                    frames += records[index]["n_frames"]
                    bar.advance(note=written_note())
            finally:
                renderer.close()
        elif todo:
            # Local workers write their episodes themselves (the Ray path returns the bytes).
            # Ctrl-C or an error stops them at once; their half-written episodes stay in
            # .tmp, which the next run removes.
            def written(_: int, record: dict[str, Any]) -> None:
                nonlocal frames
                records[record["index"]] = record
                frames += record["n_frames"]
                bar.advance(note=written_note())

            try:
                run_jobs(
                    _work,
                    todo,
                    backend=Backend("local", workers=n_workers),
                    names=[episode_name(i) for i in todo],
                    on_result=written,
                    initializer=_init_worker,
                    initargs=(recipe.to_dict(), str(out), os.getpid()),
                )
            except JobError as exc:
                raise RenderError(
                    f"{exc}; the finished episodes are kept in {out}: run the same command "
                    "with --resume"
                ) from None
    except KeyboardInterrupt:
        shutil.rmtree(out / TMP_DIR, ignore_errors=True)  # the workers are stopped: no writer
        if progress is not None:
            progress(
                f"make: interrupted; {len(records)}/{recipe.episodes} episodes are complete "
                f"in {out}; run the same command with --resume to finish"
            )
        raise
    ordered = [records[i] for i in range(recipe.episodes)]
    write_bytes_atomic(
        out / METADATA_FILE, dump_json(dataset_metadata(recipe, ordered, complete=True))
    )
    shutil.rmtree(out / TMP_DIR, ignore_errors=True)
    return MakeResult(
        out,
        recipe.episodes,
        len(todo),
        recipe.episodes - len(todo),
        frames,
        time.perf_counter() - start,
        n_workers,
    )
