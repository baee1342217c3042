"""``lfe bench sim``: rendering and physics speed of the simulator.

Reports the median over ``--repeats`` runs of

- ``render_fps``: 512x480 RGB frames per second from the onboard camera, one process;
- ``batch_steps_per_s``: physics steps per second of batched repeated-action trials
  (``run_repeated_trials``, all cores, ground-truth features included);
- ``closed_loop_steps_per_s``: the same for ``BatchSim`` stepped one control period at a time;
- ``single_steps_per_s``: the plain ``SoccerSim.step`` loop (ground truth included), measured in
  the same run, and ``batch_vs_single`` = batch / single;
- ``vector_env_steps_per_s``: environment steps per second (one per world and period) of the
  native Gymnasium vector environment ``ShootVectorEnv`` over ``VECTOR_ENVS`` worlds,
  ``sync_vector_env_steps_per_s``: the same for ``gymnasium.vector.SyncVectorEnv`` over as many
  ``ShootEnv`` (same seeds, same random actions, autoresets included), and ``vector_vs_sync``
  = vector / sync.
"""

from __future__ import annotations

import platform
import statistics
import time
from typing import Any

import numpy as np

#: Worlds of the vector-environment comparison.
VECTOR_ENVS = 16


def _median_rate(fn, repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        work = fn()
        rates.append(work / (time.perf_counter() - t0))
    return statistics.median(rates)


def _median_rates(fns: list, repeats: int) -> list[float]:
    """Median rate of each of ``fns``, run in turn within every repeat (a load drift hits all)."""
    from lfe_tools.benchmarks.benchmarks import interleaved

    times = interleaved(dict(enumerate(fns)), repeats)
    return [times[i]["rate"] for i in range(len(fns))]


def run(settings: Any) -> dict:
    """Measure and return the benchmark record.

    ``settings``: anything with ``repeats`` and ``quick`` (an ``argparse.Namespace``).
    """
    from sim_render import PlacementSampler, SceneConfig, SoccerSim
    from sim_render.batch import BatchSim, default_threads, run_repeated_trials
    from sim_render.gl import mujoco
    from sim_render.render import Renderer
    from sim_render.sim import ROBOT_QPOS

    cfg = SceneConfig()
    quick = getattr(settings, "quick", False)
    repeats = max(1, int(settings.repeats))
    sim = SoccerSim(cfg)
    places = PlacementSampler(cfg, "visible").sample(64 if quick else 256, seed=0)
    renderer = Renderer(sim.model, cfg)
    sim.reset(places[0])
    buf = np.empty((cfg.image_height, cfg.image_width, 3), dtype=np.uint8)
    n_frames = 50 if quick else 200
    renderer.render(sim.data, out=buf)

    def render() -> int:
        for i in range(n_frames):
            sim.data.qpos[ROBOT_QPOS.stop - 1] = 0.002 * i  # turn (yaw) a little each frame
            mujoco.mj_kinematics(sim.model, sim.data)
            mujoco.mj_camlight(sim.model, sim.data)
            renderer.render(sim.data, out=buf)
        return n_frames

    actions = np.arange(len(places)) % 9
    trial_steps = 60 if quick else 200

    def batch() -> int:
        tb = run_repeated_trials(places, actions, config=cfg, max_steps=trial_steps)
        return tb.steps_total * cfg.physics_substeps

    closed = BatchSim(cfg)

    def closed_loop() -> int:
        closed.reset(places)
        rng = np.random.default_rng(0)
        steps = 0
        for _ in range(trial_steps):
            active = int(closed.active.sum())
            if not active:
                break
            closed.step(rng.integers(0, 9, closed.n))
            steps += active
        return steps * cfg.physics_substeps

    n_single = 200 if quick else 1000

    def single() -> int:
        k = 0
        sim.reset(places[0])
        for i in range(n_single):
            if sim.step(int(actions[i % len(actions)])).outcome.done:
                k += 1
                sim.reset(places[k % len(places)])
        return n_single * cfg.physics_substeps

    import gymnasium as gym

    from sim_render.gym_env import ShootEnv
    from sim_render.gym_vector import ShootVectorEnv

    vec_steps = 100 if quick else 400
    plan = np.random.default_rng(0).integers(0, 9, (vec_steps, VECTOR_ENVS))
    vector = ShootVectorEnv(VECTOR_ENVS, cfg)
    sync = gym.vector.SyncVectorEnv([lambda: ShootEnv(cfg) for _ in range(VECTOR_ENVS)])

    def env_steps(envs) -> int:
        envs.reset(seed=0)
        for actions in plan:
            envs.step(actions)
        return vec_steps * VECTOR_ENVS

    vector_rate, sync_rate = _median_rates(
        [lambda: env_steps(vector), lambda: env_steps(sync)], repeats
    )
    result = {
        "render_fps": _median_rate(render, repeats),
        "batch_steps_per_s": _median_rate(batch, repeats),
        "closed_loop_steps_per_s": _median_rate(closed_loop, repeats),
        "single_steps_per_s": _median_rate(single, repeats),
        "vector_env_steps_per_s": vector_rate,
        "sync_vector_env_steps_per_s": sync_rate,
        "vector_envs": VECTOR_ENVS,
        "threads": default_threads(),
        "physics_substeps": cfg.physics_substeps,
        "repeats": repeats,
        "quick": quick,
        "mujoco": mujoco.__version__,
        "python": platform.python_version(),
    }
    closed.close()
    renderer.close()
    vector.close()
    sync.close()
    result["batch_vs_single"] = result["batch_steps_per_s"] / result["single_steps_per_s"]
    result["vector_vs_sync"] = (
        result["vector_env_steps_per_s"] / result["sync_vector_env_steps_per_s"]
    )
    result["targets"] = {
        "render_fps>=250": result["render_fps"] >= 250,
        "batch_steps_per_s>=100000": result["batch_steps_per_s"] >= 100_000,
        "batch_vs_single>=1.5": result["batch_vs_single"] >= 1.5,
        "vector_vs_sync>=5": result["vector_vs_sync"] >= 5,
    }
    return result
