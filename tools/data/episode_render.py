"""One episode of a dataset: its seeds, the policy that drives it, its frames and table.

Determinism: episode ``i`` depends only on the recipe and ``i``. Its random streams come from
``numpy.random.SeedSequence(recipe.seed, spawn_key=(i,))`` (= ``SeedSequence(seed).spawn(n)[i]``),
spawned into five children: placement, execution noise, policy, appearance, pixel noise. PNG
(zlib) and Parquet encoding are deterministic, so the same recipe gives the same bytes whatever
the number of workers or interruptions.

Float columns are stored rounded to ``STORED_DECIMALS`` (1e-6 m, rad, px): the ground truth
comes from NumPy's trigonometry, whose last bits differ between CPUs (SIMD code paths, seen:
8e-13 px), and rounding keeps the bytes the same on every machine.

Frames and ground truth are of the same instant (the world state after ``step`` periods); the
scene's ``sensor_delay`` matters only to a controller in closed loop, not to stored data.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lfe_tools.data.dataset_jobs import publish_folder
from lfe_tools.data.recipe import PolicySpec, Recipe
from lfe_vision.actions import Action
from lfe_vision.dataset.format import (
    FRAMES_DIR,
    OUTCOME_NAMES,
    PARQUET_COMPRESSION,
    SEGMENTATION_DIR,
    STEP_COLUMN_NAMES,
    STEP_SCHEMA,
    STEPS_FILE,
    encode_frame,
    encode_labels,
    episode_name,
    frame_name,
    sha256_bytes,
    sha256_file,
)
from lfe_vision.errors import ConfigError
from lfe_vision.features import FEATURE_NAMES, SideTracker
from lfe_vision.jsonfile import as_json
from sim_render.appearance import Appearance, AppearanceApplier, add_pixel_noise
from sim_render.config import SceneConfig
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
