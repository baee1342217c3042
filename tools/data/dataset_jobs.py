"""Dataset episodes as independent jobs: rendered anywhere, written by the driver.

``lfe dataset make --backend ray`` renders each episode in a job (``render_episode_files``) that
returns the episode's encoded files (PNG bytes, the step table) instead of writing them into the
dataset folder, and the driver publishes them (``publish_episode``) the way local workers do,
through the one ``publish_folder``: into ``out/.tmp/ep_NNNNN``, then one rename to
``out/episodes/ep_NNNNN``. The bytes are those of ``EpisodeRenderer.render`` itself (the job
renders into a private temporary folder on its own machine and reads the files back), so the
dataset is byte-identical to the local backend's and needs no shared filesystem. Each worker
process keeps one ``EpisodeRenderer`` per recipe.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from lfe_tools.data.recipe import Recipe
from lfe_tools.running.execution import Backend, JobError, run_jobs
from lfe_vision.checkpoint import replace_folder
from lfe_vision.dataset.format import (
    EPISODE_FILE,
    EPISODES_DIR,
    TMP_DIR,
    dump_json,
    episode_name,
    file_problem,
)
from lfe_vision.errors import DatasetError

#: One renderer per worker process: (recipe as JSON, renderer).
_RENDERER: dict[str, Any] = {}

#: A job: (renderer class, e.g. ``episode_render.EpisodeRenderer``; recipe dict; episode index).
#: The class travels with the job (by reference) so that this module need not import the writer.
EpisodeJob = tuple[type, dict[str, Any], int]


def worker_renderer(factory: type, recipe: dict[str, Any]) -> Any:
    """This worker process's renderer for ``recipe``: the one per-worker cache.

    Made on first use; replaced (the old one closed) when another recipe or class arrives.
    """
    key = json.dumps([factory.__module__, factory.__qualname__, recipe], sort_keys=True)
    if _RENDERER.get("key") != key:
        if _RENDERER.get("renderer") is not None:
            _RENDERER["renderer"].close()
        _RENDERER.update(key=None, renderer=None)
        _RENDERER.update(key=key, renderer=factory(Recipe.from_dict(recipe)))
    return _RENDERER["renderer"]


def render_episode_files(job: EpisodeJob) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Render one episode (a job, run in a worker); return its record and its files' bytes."""
    factory, recipe, index = job
    renderer = worker_renderer(factory, recipe)
    scratch = "/dev/shm" if os.path.isdir("/dev/shm") else None
    with tempfile.TemporaryDirectory(prefix="lfe-episode-", dir=scratch) as tmp:
        folder = Path(tmp) / episode_name(index)
        record = renderer.render(index, folder)
        files = {rel: (folder / rel).read_bytes() for rel in record["files"]}
    return record, files


def publish_folder(root: Path, name: str, fill: Callable[[Path], dict[str, Any]]) -> dict[str, Any]:
    """Publish episode ``name`` in the dataset folder ``root``: the one way an episode appears.

    The project's one folder swap (``lfe_vision.checkpoint.replace_folder``) with the scratch
    folder ``root/.tmp/NAME``: ``fill(folder)`` writes the episode's files into that fresh folder
    and returns its record, the record is written beside them (``episode.json``), and the
    folder becomes ``root/episodes/NAME`` in one rename. When ``fill`` raises, nothing is
    published and the scratch folder is removed.
    """

    def fill_and_record(tmp: Path) -> dict[str, Any]:
        record = fill(tmp)
        (tmp / EPISODE_FILE).write_bytes(dump_json(record))
        return record

    (root / EPISODES_DIR).mkdir(parents=True, exist_ok=True)
    scratch = root / TMP_DIR / name
    return replace_folder(root / EPISODES_DIR / name, fill_and_record, scratch=scratch)


def publish_episode(root: Path, record: dict[str, Any], files: dict[str, bytes]) -> dict[str, Any]:
    """Write one episode's files atomically under ``root`` (checked against its record)."""
    name = record["name"]
    if set(files) != set(record["files"]):
        raise DatasetError(f"{name}: the files received are not those of its record")
    for rel, data in files.items():
        if (problem := file_problem(data, record["files"][rel])) is not None:
            raise DatasetError(f"{name}/{rel}: the received bytes do not match: {problem}")

    def fill(tmp: Path) -> dict[str, Any]:
        for rel, data in sorted(files.items()):
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_bytes(data)
        return record

    return publish_folder(root, name, fill)


def make_episodes(
    factory: type,
    recipe: Recipe,
    out: Path,
    todo: list[int],
    backend: Backend,
    on_record: Callable[[dict[str, Any]], None],
) -> None:
    """Render the episodes ``todo`` on ``backend`` and publish each in ``out`` as it arrives.

    ``factory``: the renderer class (``EpisodeRenderer(recipe)`` with ``render(index, folder)``).

    Raises:
        JobError: an episode failed; the episodes already published stay (``--resume``).
    """
    recipe_dict = recipe.to_dict()

    def arrived(i: int, result: tuple[dict[str, Any], dict[str, bytes]]) -> None:
        on_record(publish_episode(out, *result))

    try:
        run_jobs(
            render_episode_files,
            [(factory, recipe_dict, index) for index in todo],
            backend=backend,
            names=[episode_name(index) for index in todo],
            on_result=arrived,
        )
    except JobError as exc:
        raise JobError(
            f"{exc}; the finished episodes are kept in {out}: run the same command with --resume"
        ) from None
