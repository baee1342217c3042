"""``lfe demo``: the main job on the built-in default scene (what ``make demo`` runs).

For now: drive the robot from a seeded ``visible`` placement with the scripted yardstick
controller (true positions), render every control period from the onboard camera and the
overview camera, and write the clip as lossless PNG frames and a Rerun recording with the
frames, the ground-truth features over time and a top-down field map.

Examples::

    lfe demo --out out/demo
    lfe demo --out out/demo --seed 3 --max-steps 200
    rerun out/demo/demo.rrd      # view the recording
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import cv2


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    p = sub.add_parser(
        "demo", help="render a clip from the default scene", description=__doc__.splitlines()[0]
    )
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    p.add_argument("--seed", type=int, default=1, help="placement seed")
    p.add_argument("--max-steps", type=int, default=300, help="control periods at most")
    p.set_defaults(func=main)


def render_clip(out: Path, *, seed: int = 1, max_steps: int = 300) -> dict:
    """Render the yardstick clip into ``out``; return a summary with the files written."""
    import rerun as rr

    from lfe_vision.features import FEATURE_NAMES
    from sim_render import PlacementSampler, SceneConfig, SoccerSim
    from sim_render.oracle import YardstickController
    from sim_render.render import Renderer

    cfg = SceneConfig()
    sim = SoccerSim(cfg)
    place = PlacementSampler(cfg, "visible").sample(1, seed=seed)[0]
    controller = YardstickController(cfg)
    frames_dir = out / "frames"
    frames_dir.mkdir(parents=True, exist_ok=True)
    for old in frames_dir.glob("*.png"):
        old.unlink()
    rrd = out / "demo.rrd"
    rec = rr.RecordingStream("lfe_demo", recording_id=f"demo-{seed}")
    rec.save(rrd)
    fl, fw, gw = 0.5 * cfg.field_length, 0.5 * cfg.field_width, 0.5 * cfg.goal_width
    rec.log(
        "field/lines",
        rr.LineStrips2D(
            [
                [[-fl, -fw], [fl, -fw], [fl, fw], [-fl, fw], [-fl, -fw]],
                [[0, -fw], [0, fw]],
                [[fl, -gw], [fl + 0.2, -gw], [fl + 0.2, gw], [fl, gw]],
            ],
            colors=[(200, 200, 200)],
        ),
        static=True,
    )
    t0 = time.perf_counter()
    features = sim.reset(place, seed=seed)
    outcome = None
    with Renderer(sim.model, cfg) as renderer:
        for k in range(max_steps + 1):
            frame = renderer.render(sim.data)
            cv2.imwrite(
                str(frames_dir / f"onboard_{k:04d}.png"), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR)
            )
            rec.set_time("step", sequence=k)
            rec.set_time("sim_time", duration=k * cfg.control_period)
            rec.log("camera/onboard", rr.Image(frame).compress(jpeg_quality=90))
            rec.log(
                "camera/overview", rr.Image(renderer.overview(sim.data)).compress(jpeg_quality=80)
            )
            for name, value in zip(FEATURE_NAMES, features.vector(), strict=True):
                if math.isfinite(value):
                    rec.log(f"features/{name}", rr.Scalars(float(value)))
            x, y, yaw = (float(v) for v in sim.robot)
            rec.log("field/robot", rr.Points2D([[x, y]], radii=[0.12], colors=[(240, 240, 240)]))
            rec.log(
                "field/robot_heading",
                rr.LineStrips2D([[[x, y], [x + 0.25 * math.cos(yaw), y + 0.25 * math.sin(yaw)]]]),
            )
            rec.log(
                "field/ball",
                rr.Points2D(
                    [sim.ball[:2].tolist()], radii=[cfg.ball_radius], colors=[(230, 40, 30)]
                ),
            )
            if outcome is not None or k == max_steps:
                break
            action = int(controller.act(sim.robot[None], sim.ball[None])[0])
            res = sim.step(action)
            rec.log("action", rr.TextLog(res.action.name))
            features = res.features
            if res.outcome.done:
                outcome = res.outcome
        rec.log(
            "events",
            rr.TextLog(
                f"outcome: {outcome.name if outcome else 'RUNNING'} after {sim.steps} steps"
            ),
        )
    rec.flush(timeout_sec=30.0)
    return {
        "placement": place.to_dict(),
        "outcome": outcome.name if outcome else "RUNNING",
        "steps": sim.steps,
        "frames": len(list(frames_dir.glob("onboard_*.png"))),
        "frames_dir": str(frames_dir),
        "rrd": str(rrd),
        "seconds": time.perf_counter() - t0,
    }


def main(args: argparse.Namespace) -> int:
    """Run the demo and print what it wrote."""
    summary = render_clip(args.out, seed=args.seed, max_steps=args.max_steps)
    print(
        f"yardstick from a seeded visible placement: {summary['outcome']} "
        f"after {summary['steps']} steps"
    )
    print(f"wrote {summary['frames']} PNG frames to {summary['frames_dir']}")
    print(f"wrote {summary['rrd']}  (view it with: rerun {summary['rrd']})")
    print(f"took {summary['seconds']:.1f} s")
    return 0
