"""Closed-loop episodes with vision in the loop: rendered frames -> perception -> controller.

Each episode: reset at a placement, then every control period render the onboard frame (the
one ``sensor_delay`` periods old when the scene has latency), pass it through the optional
frame hook (image disturbances: ``lfe_tools.rollouts.disturbances``), let the controller choose an
action from it, and step the simulator, until the goal, a failure or the step limit. Episodes
run in chunks as jobs of the one execution interface (``lfe_tools.running.execution``):
spawned local worker processes (every worker builds its own GL context) or Ray tasks, and the
result is the same whatever the backend and the number of workers (each episode is seeded by
its index).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from lfe_tools.running.execution import Backend, default_workers, run_jobs
from lfe_tools.running.shutdown import sigterm_as_interrupt
from lfe_vision.errors import ConfigError
from lfe_vision.evaluation import reason_shares, summarize_episodes
from lfe_vision.progress import Progress, Steps
from sim_render.config import SceneConfig
from sim_render.placement import Placement

#: Second seed word of an episode's appearance stream (``[seed, LOOK_STREAM]``): the preset's
#: per-episode factors and the camera model's noise, apart from the frame hook's stream.
LOOK_STREAM = 25


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything a worker needs to run episodes (picklable)."""

    config: SceneConfig
    state_map: dict  # a saved policy of any format (lfe_vision.policies), e.g. StateMap.to_dict()
    perception: dict | None = (
        None  # PerceptionConfig.to_dict() (incl. Kalman smoothing); None = defaults
    )
    policy: dict | None = None  # PolicyConfig fields
    frame_hook: str | None = None  # "module:function" applied to each frame (disturbances)
    options: dict = field(default_factory=dict)
    # With a config, ``frame_hook`` names a factory called once per episode with it, returning
    # the hook (so hooks may keep per-episode memory), e.g.
    # "lfe_tools.rollouts.disturbances:FrameDisturber.from_dict" with Disturbances.to_dict().
    frame_hook_config: dict | None = None
    appearance: str = "studio"  # sim_render.presets name: the look and the camera model


@dataclass(frozen=True)
class EpisodeResult:
    """One episode's outcome."""

    index: int
    outcome: str
    steps: int
    states_visited: int
    unknown_share: float
    reasons: tuple[int, int, int] = (0, 0, 0)  # periods per control.REASONS (state, hold, fallback)


def _controller(spec: EpisodeSpec):
    from lfe_vision.perception import Perception, PerceptionConfig
    from lfe_vision.policies import controller_from_dict

    perception = Perception(
        PerceptionConfig.from_dict(spec.perception) if spec.perception else None
    )
    return controller_from_dict(spec.state_map, perception, spec.policy)


def _hook(spec: EpisodeSpec) -> Callable[[np.ndarray, np.random.Generator], np.ndarray] | None:
    if not spec.frame_hook:
        return None
    import importlib

    module, name = spec.frame_hook.split(":")
    target = importlib.import_module(module)
    for part in name.split("."):
        target = getattr(target, part)
    if spec.frame_hook_config is not None:
        return target(spec.frame_hook_config)
    return target


def episode_steps(
    spec: EpisodeSpec, placement: Placement, seed: int, sim=None, renderer=None, controller=None
) -> Iterator[dict[str, Any]]:
    """Run one episode, yielding a record per control period (frame, action, info, poses)."""
    from sim_render.render import Renderer
    from sim_render.rig import rig_for
    from sim_render.sim import SoccerSim

    sim = sim or SoccerSim(spec.config, spec.appearance)
    renderer = renderer or Renderer(sim.model, spec.config)
    controller = controller or _controller(spec)
    hook = _hook(spec)
    rng = np.random.default_rng(seed)
    look_rng = np.random.default_rng([seed, LOOK_STREAM])
    sensor = rig_for(sim).draw(look_rng).sensor
    sim.reset(placement, seed=seed)
    controller.reset()
    frames: deque[np.ndarray] = deque(maxlen=spec.config.sensor_delay + 1)
    while True:
        frames.append(sensor.apply(renderer.render(sim.data), look_rng, sim.image_speed))
        frame = frames[0]
        if hook is not None:
            frame = hook(frame, rng)
        action, info = controller.act(frame)
        record = {
            "frame": frame,
            "action": action,
            "info": info,
            "robot": sim.robot,
            "ball": sim.ball.copy(),
            "step": sim.steps,
        }
        res = sim.step(action, observe=False)
        record["outcome"] = res.outcome
        yield record
        if res.outcome.done:
            return


def _reason_index(info: dict[str, Any]) -> int:
    """Index into ``control.REASONS`` of a controller's ``info`` (state when it does not say)."""
    from lfe_vision.control import REASONS

    reason = info.get("reason")
    if reason is None:
        return 0 if info["state"] >= 0 else 1
    return REASONS.index(reason)


def _run_chunk(spec: EpisodeSpec, jobs: list[tuple[int, Placement, int]]) -> list[EpisodeResult]:
    from sim_render.render import Renderer
    from sim_render.sim import SoccerSim

    sim = SoccerSim(spec.config, spec.appearance)
    controller = _controller(spec)
    out = []
    with Renderer(sim.model, spec.config) as renderer:
        for index, placement, seed in jobs:
            states, unknown, last = set(), 0, None
            reasons = [0, 0, 0]
            for rec in episode_steps(spec, placement, seed, sim, renderer, controller):
                s = rec["info"]["state"]
                if s >= 0:
                    states.add(s)
                else:
                    unknown += 1
                reasons[_reason_index(rec["info"])] += 1
                last = rec
            steps = int(last["step"]) + 1
            out.append(
                EpisodeResult(
                    index,
                    last["outcome"].name,
                    steps,
                    len(states),
                    unknown / steps,
                    tuple(reasons),
                )
            )
    return out


#: Episodes per job: a worker reuses one simulator, renderer and controller for a chunk.
CHUNK = 10


def episode_chunks(
    placements: list[Placement], seed: int
) -> list[list[tuple[int, Placement, int]]]:
    """The jobs of ``run_episodes``: ``(index, placement, episode seed)`` in chunks of ``CHUNK``.

    Episode ``i``'s seed depends on ``seed`` and ``i`` only, so whoever runs the chunks (one
    ``run_episodes``, or a scheduler mixing several evaluations) gets the same episodes.
    """
    n = len(placements)
    seeds = np.random.SeedSequence(seed).generate_state(max(n, 1))[:n]
    jobs = [(i, p, int(s)) for i, (p, s) in enumerate(zip(placements, seeds, strict=True))]
    return [jobs[k : k + CHUNK] for k in range(0, n, CHUNK)]


@sigterm_as_interrupt()  # SIGTERM stops the workers like Ctrl-C (KeyboardInterrupt)
def run_episodes(
    spec: EpisodeSpec,
    placements: list[Placement],
    *,
    seed: int = 0,
    workers: int | None = None,
    progress: Progress | None = None,
    backend: Backend | None = None,
) -> dict[str, Any]:
    """Run one rendered episode per placement (parallel); summarise success and failures.

    The episodes run in chunks of ``CHUNK`` as jobs of ``execution.run_jobs`` on ``backend``
    (None: local worker processes, ``workers`` of them, default all cores; one local worker
    runs them in this process). ``workers`` with a ray backend that gives none bounds the
    tasks in flight. Episode ``i`` is seeded by ``seed`` and ``i``, so the results do not
    depend on the backend or the number of workers. ``progress``: one line (``episodes: 10/40
    episodes, ETA 12 s``) after each chunk.
    """
    n = len(placements)
    if workers is not None and workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers!r}")
    backend = backend or Backend("local")
    backend = replace(backend, workers=backend.workers or workers)
    chunks = episode_chunks(placements, seed)
    results: list[EpisodeResult] = []
    steps = Steps(progress, n, label="episodes", unit="episodes")

    def arrived(_: int, part: list[EpisodeResult]) -> None:
        results.extend(part)
        steps.advance(len(part))

    local_workers = backend.workers or default_workers()
    if backend.name == "local" and min(local_workers, n or 1) == 1:
        for k, chunk in enumerate(chunks):
            arrived(k, _run_chunk(spec, chunk))
    elif chunks:
        run_jobs(
            _star,
            [(spec, c) for c in chunks],
            backend=backend,
            names=[f"episodes {c[0][0]}-{c[-1][0]}" for c in chunks],
            on_result=arrived,
        )
    results.sort(key=lambda r: r.index)
    summary = summarize_episodes([r.outcome for r in results], [r.steps for r in results])
    summary["mean_states_visited"] = (
        float(np.mean([r.states_visited for r in results])) if results else float("nan")
    )
    summary["mean_unknown_share"] = (
        float(np.mean([r.unknown_share for r in results])) if results else float("nan")
    )
    summary.update(reason_shares(np.sum([r.reasons for r in results], axis=0) if results else [0]))
    summary["episodes_detail"] = [r.__dict__ for r in results]
    return summary


def _star(job: tuple[EpisodeSpec, list[tuple[int, Placement, int]]]) -> list[EpisodeResult]:
    """One job of ``run_episodes``: a chunk of episodes (module level: workers import it)."""
    return _run_chunk(*job)
