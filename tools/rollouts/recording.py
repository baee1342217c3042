"""Rerun recordings of closed-loop episodes with vision in the loop (``lfe replay --rrd``).

Per episode ``ep_NNN`` (timeline ``step``): the onboard frame, the perceived features as time
series, the state index and its level, the action as text, the robot and ball on a top-down
field map with the robot's trajectory. Static: the state ellipsoids sliced at goal position
and orientation zero (``states/slices``, axes = transformed ball size, ball position, goal
size: the paper's Figure 5).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import rerun as rr

from lfe_tools.rollouts.episodes import EpisodeSpec, _controller, episode_steps
from lfe_vision.features import FEATURE_NAMES
from lfe_vision.rrd import rrd_file
from lfe_vision.states.statemap import StateMap
from lfe_vision.viz import field_lines, state_slices
from sim_render.config import SceneConfig
from sim_render.placement import PlacementSampler


def record_episodes(
    state_map: StateMap,
    path: str | Path,
    *,
    episodes: int = 3,
    placements: str = "visible",
    seed: int = 0,
    perception: Path | None = None,
    config: SceneConfig | None = None,
    policy: dict | None = None,
) -> Path:
    """Run ``episodes`` rendered episodes in this process and record them to ``path``.

    ``policy``: PolicyConfig fields overriding the map's own.
    """
    from lfe_vision.perception import PerceptionConfig

    cfg = config or SceneConfig()
    path = Path(path)
    pcfg = PerceptionConfig.load(perception).to_dict() if perception else None
    spec = EpisodeSpec(cfg, state_map.to_dict(), pcfg, policy=policy)
    with rrd_file(path, "lfe_replay", recording_id=f"replay-{seed}") as rec:
        _log_episodes(rec, state_map, spec, placements, episodes, seed)
    return path


def _log_episodes(
    rec: rr.RecordingStream,
    state_map: StateMap,
    spec: EpisodeSpec,
    placements: str,
    episodes: int,
    seed: int,
) -> None:
    """Run the episodes and log each step: camera, features, state, action, the field map."""
    from sim_render.render import Renderer
    from sim_render.sim import SoccerSim

    cfg = spec.config
    slices = state_slices(state_map)
    if slices is not None:
        rec.log("states/slices", slices, static=True)
    lines = rr.LineStrips2D(
        field_lines(cfg.field_length, cfg.field_width, cfg.goal_width), colors=[(200, 200, 200)]
    )
    places = PlacementSampler(cfg, placements).sample(episodes, seed=seed)
    seeds = np.random.SeedSequence(seed).generate_state(max(episodes, 1))[:episodes]
    sim = SoccerSim(cfg)
    controller = _controller(spec)
    with Renderer(sim.model, cfg) as renderer:
        for k, (place, s) in enumerate(zip(places, seeds, strict=True)):
            base = f"ep_{k:03d}"
            rec.log(f"{base}/field/lines", lines, static=True)
            trail: list[list[float]] = []
            last = None
            for r in episode_steps(spec, place, int(s), sim, renderer, controller):
                rec.set_time("step", sequence=int(r["step"]))
                rec.log(f"{base}/camera", rr.Image(r["frame"]).compress(jpeg_quality=85))
                f = r["info"]["features"]
                for name, value in zip(FEATURE_NAMES, f.vector(), strict=True):
                    if math.isfinite(value):
                        rec.log(f"{base}/features/{name}", rr.Scalars(float(value)))
                rec.log(f"{base}/state/index", rr.Scalars(float(r["info"]["state"])))
                if r["info"]["level"] is not None:
                    rec.log(f"{base}/state/level", rr.Scalars(float(r["info"]["level"])))
                rec.log(f"{base}/action", rr.TextLog(f"{r['action'].name} ({r['info']['reason']})"))
                x, y, yaw = (float(v) for v in r["robot"])
                trail.append([x, y])
                rec.log(
                    f"{base}/field/robot",
                    rr.Points2D([[x, y]], radii=[0.12], colors=[(240, 240, 240)]),
                )
                rec.log(
                    f"{base}/field/heading",
                    rr.LineStrips2D(
                        [[[x, y], [x + 0.25 * math.cos(yaw), y + 0.25 * math.sin(yaw)]]]
                    ),
                )
                rec.log(
                    f"{base}/field/ball",
                    rr.Points2D(
                        [r["ball"][:2].tolist()], radii=[cfg.ball_radius], colors=[(230, 40, 30)]
                    ),
                )
                rec.log(
                    f"{base}/field/trajectory", rr.LineStrips2D([trail], colors=[(120, 180, 255)])
                )
                last = r
            rec.log(
                f"{base}/events",
                rr.TextLog(f"{last['outcome'].name} after {int(last['step']) + 1} steps"),
            )
