"""Render a dataset from a recipe: parallel, resumable, byte-identical for any worker count.

``make_dataset(recipe, out, workers=N, resume=...)`` renders the recipe's episodes in ``N``
spawned worker processes (each creates its own MuJoCo renderer; never fork after GL init;
jobs of ``execution.run_jobs`` on its local backend, or Ray tasks with ``backend``) and
writes each episode atomically: into ``out/.tmp/ep_NNNNN`` first, then one rename to
``out/episodes/ep_NNNNN``. A killed run therefore leaves only whole episodes (plus ``.tmp``,
which the next run removes); ``resume=True`` renders the missing ones. ``dataset.json`` is written
at the start (``"complete": false``) and rewritten at the end with every episode's record.

Determinism: episode ``i`` depends only on the recipe and ``i``. Its random streams come from
``numpy.random.SeedSequence(recipe.seed, spawn_key=(i,))`` (= ``SeedSequence(seed).spawn(n)[i]``),
spawned into five children: placement, execution noise, policy, appearance, pixel noise. PNG
(zlib) and Parquet encoding are deterministic, and the metadata holds no times or paths, so the
same recipe gives the same bytes whatever the number of workers or interruptions.

Float columns are stored rounded to ``STORED_DECIMALS`` (1e-6 m, rad, px): the ground truth
comes from NumPy's trigonometry, whose last bits differ between CPUs (SIMD code paths, seen:
8e-13 px), and rounding keeps the bytes the same on every machine.

Frames and ground truth are of the same instant (the world state after ``step`` periods); the
scene's ``sensor_delay`` matters only to a controller in closed loop, not to stored data.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import lfe_vision
from lfe_tools.data.dataset_jobs import make_episodes, publish_folder, worker_renderer
from lfe_tools.data.recipe import PolicySpec, Recipe
from lfe_tools.running.execution import Backend, JobError, default_workers, run_jobs
from lfe_tools.running.shutdown import sigterm_as_interrupt
from lfe_vision.actions import Action
from lfe_vision.checkpoint import differences
from lfe_vision.dataset.format import (
    EPISODE_FILE,
    EPISODES_DIR,
    FORMAT_NAME,
    FORMAT_VERSION,
    FRAMES_DIR,
    METADATA_FILE,
    OUTCOME_NAMES,
    PARQUET_COMPRESSION,
    PNG_COMPRESSION,
    SEGMENTATION_DIR,
    SEGMENTATION_LABELS,
    STEP_COLUMN_NAMES,
    STEP_SCHEMA,
    STEPS_FILE,
    TMP_DIR,
    dump_json,
    encode_frame,
    encode_labels,
    episode_name,
    file_problem,
    frame_name,
    load_json,
    sha256_bytes,
    sha256_file,
    write_bytes_atomic,
)
from lfe_vision.errors import ConfigError, DatasetError, RenderError
from lfe_vision.features import FEATURE_NAMES, SideTracker
from lfe_vision.fileformat import check_header
from lfe_vision.jsonfile import as_json
from lfe_vision.outputs import DIR_LOCK, locks_outputs
from lfe_vision.progress import Progress, Steps
from sim_render.appearance import Appearance, AppearanceApplier, add_pixel_noise
from sim_render.camera import CameraIntrinsics
from sim_render.config import SceneConfig
from sim_render.gl import mujoco
from sim_render.placement import PlacementSampler
from sim_render.rig import rig_for
from sim_render.sim import Outcome, SoccerSim

#: Order of the child seed sequences of one episode.
SEED_STREAMS = ("placement", "execution", "policy", "appearance", "pixel_noise")
#: Spawn key word of the appearance preset's stream, ``SeedSequence(seed, spawn_key=(index,
#: LOOK_KEY))``: distractor positions, randomized factors and the camera model's noise.
LOOK_KEY = 25
#: Decimals kept in the float columns of ``steps.parquet`` (module docstring).
STORED_DECIMALS = 6


def _stored(values: list[Any], dtype: pa.DataType) -> Any:
    """A column as stored: floats rounded to ``STORED_DECIMALS``, other types unchanged."""
    if pa.types.is_floating(dtype):
        return np.round(np.asarray(values, dtype=np.float64), STORED_DECIMALS)
    return values


Policy = Callable[[int, np.ndarray], int]  # (frame index, frame the robot sees) -> action


def episode_seeds(seed: int, index: int) -> dict[str, np.random.SeedSequence]:
    """The named random streams of episode ``index`` (see the module docstring)."""
    children = np.random.SeedSequence(seed, spawn_key=(index,)).spawn(len(SEED_STREAMS))
    return dict(zip(SEED_STREAMS, children, strict=True))


def make_policy(spec: PolicySpec, rng: np.random.Generator) -> Policy:
    """A function ``(frame index, frame) -> action id`` for ``spec`` (the point to add kinds)."""
    if spec.kind == "repeat":
        action = int(Action[spec.action])
        return lambda k, frame: action
    if spec.kind == "state_map":  # any saved policy, through the one policy registry
        from lfe_vision.perception import Perception
        from lfe_vision.policies import controller_from_dict, load_policy_dict

        controller = controller_from_dict(load_policy_dict(spec.path), Perception())
        return lambda k, frame: int(controller.act(frame)[0])
    if spec.kind == "random":
        choices = np.array([int(Action[a]) for a in spec.actions])
        state = {"action": int(choices[0])}

        def random_policy(k: int, frame: np.ndarray) -> int:
            if k % spec.hold == 0:
                state["action"] = int(rng.choice(choices))
            return state["action"]

        return random_policy
    raise ConfigError(f"policy.kind {spec.kind!r} is not available yet")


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


class EpisodeRenderer:
    """Renders episodes of one recipe; owns a simulator and a GL renderer (one per process)."""

    def __init__(self, recipe: Recipe) -> None:
        from sim_render.render import Renderer

        self.recipe = recipe
        self.config: SceneConfig = recipe.scene_config()
        self.sim = SoccerSim(self.config, recipe.appearance)
        self.renderer = Renderer(self.sim.model, self.config)
        self.rig = rig_for(self.sim)
        self.applier = AppearanceApplier(self.sim.model)
        self.sampler = PlacementSampler(
            self.config, recipe.placement.kind, recipe.placement.difficulty
        )

    def close(self) -> None:
        """Free the GL context."""
        self.renderer.close()

    def render(self, index: int, folder: Path) -> dict[str, Any]:
        """Render episode ``index`` into ``folder`` (created); return its record (not written)."""
        r = self.recipe
        seeds = episode_seeds(r.seed, index)
        placement = self.sampler.sample(1, seed=int(seeds["placement"].generate_state(1)[0]))[0]
        exec_seed = int(seeds["execution"].generate_state(1)[0])
        policy = make_policy(r.policy, np.random.default_rng(seeds["policy"]))
        look = Appearance.sample(
            np.random.default_rng(seeds["appearance"]),
            light=r.randomise.light,
            colour=r.randomise.colour,
            noise_sigma=r.randomise.noise_sigma,
        )
        noise_rng = np.random.default_rng(seeds["pixel_noise"])
        # The preset's own stream (not one of SEED_STREAMS: studio episodes draw nothing).
        look_rng = np.random.default_rng(
            np.random.SeedSequence(r.seed, spawn_key=(index, LOOK_KEY))
        )
        episode_look = self.rig.draw(look_rng)
        if self.sim.appearance.varies:
            self.applier.rebase()
        self.applier.apply(look)
        sim = self.sim
        sim.reset(placement, seed=exec_seed)
        sides = SideTracker()
        (folder / FRAMES_DIR).mkdir(parents=True)
        if r.segmentation:
            (folder / SEGMENTATION_DIR).mkdir()
        files: dict[str, dict[str, Any]] = {}

        def put(rel: str, data: bytes) -> None:
            (folder / rel).write_bytes(data)
            files[rel] = {"sha256": sha256_bytes(data), "bytes": len(data)}

        columns: dict[str, list] = {name: [] for name in STEP_COLUMN_NAMES}
        outcome = Outcome.RUNNING
        k = 0
        while True:
            frame = add_pixel_noise(self.renderer.render(sim.data), look.noise_sigma, noise_rng)
            frame = episode_look.sensor.apply(frame, look_rng, sim.image_speed)
            put(f"{FRAMES_DIR}/{frame_name(k)}", encode_frame(frame))
            if r.segmentation:
                put(
                    f"{SEGMENTATION_DIR}/{frame_name(k)}",
                    encode_labels(self.renderer.segmentation(sim.data)),
                )
            feats = sides.update(sim.camera.compute(sim.robot, sim.ball).features(0))
            last = outcome.done or k == r.frames - 1
            action = -1 if last else policy(k, frame)
            final = outcome if outcome.done else Outcome.TIMEOUT
            row = {
                "episode": index,
                "step": k,
                "time": float(sim.data.time),
                "action": action,
                "outcome": int(final) if last else int(Outcome.RUNNING),
                "robot_x": sim.robot[0],
                "robot_y": sim.robot[1],
                "robot_yaw": sim.robot[2],
                "ball_x": sim.ball[0],
                "ball_y": sim.ball[1],
                "ball_z": sim.ball[2],
                "ball_vx": sim.ball_velocity[0],
                "ball_vy": sim.ball_velocity[1],
                "ball_vz": sim.ball_velocity[2],
                "ball_visible": feats.ball_visible,
                "goal_visible": feats.goal_visible,
                "ball_side": int(feats.ball_side),
                "goal_side": int(feats.goal_side),
            }
            for name in FEATURE_NAMES:
                row[name] = getattr(feats, name)
            for name in STEP_COLUMN_NAMES:
                columns[name].append(row[name])
            if last:
                break
            outcome = sim.step(action).outcome
            k += 1
        table = pa.table(
            {f.name: pa.array(_stored(columns[f.name], f.type), type=f.type) for f in STEP_SCHEMA},
            schema=STEP_SCHEMA,
        )
        pq.write_table(table, folder / STEPS_FILE, compression=PARQUET_COMPRESSION)
        files[STEPS_FILE] = {
            "sha256": sha256_file(folder / STEPS_FILE),
            "bytes": (folder / STEPS_FILE).stat().st_size,
        }
        record = {
            "index": index,
            "name": episode_name(index),
            "n_frames": k + 1,
            "outcome": OUTCOME_NAMES[int(final)],
            "seed": {"entropy": r.seed, "spawn_key": [index], "streams": list(SEED_STREAMS)},
            "placement": placement.to_dict(),
            "appearance": dataclasses.asdict(look),
            **({"look": episode_look.record} if episode_look.record else {}),
            "segmentation": r.segmentation,
            "files": dict(sorted(files.items())),
        }
        return as_json(record)


def write_episode(
    renderer: EpisodeRenderer, root: Path, index: int, parent_pid: int | None = None
) -> dict[str, Any]:
    """Render episode ``index`` under ``root/.tmp`` and rename it into ``root/episodes``.

    ``parent_pid``: in a worker, the pid of the process that started it; when that process is
    gone (the run was killed) the episode is left in ``.tmp`` instead of being published.
    """
    name = episode_name(index)

    def fill(tmp: Path) -> dict[str, Any]:
        record = renderer.render(index, tmp)
        if parent_pid is not None and os.getppid() != parent_pid:
            raise SystemExit(f"parent {parent_pid} is gone; {name} left unpublished")
        return record

    return publish_folder(root, name, fill)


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
