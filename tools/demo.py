"""``lfe demo``: the whole pipeline at a small scale on the default scene (``make demo``).

1. Build a state map with the paper's algorithm on the fast runner (a few levels, small).
2. Replay it in closed loop with vision in the loop (rendered frames -> perception -> map)
   from seeded held-out ``visible`` placements and print the success rate.
3. Record the first episodes to a Rerun file and write the first one's onboard frames as
   lossless PNGs.
4. Table 1 at the small scale (``lfe reproduce --scale small --out OUT/reproduce``: every
   method on the same held-out placements, vision in the loop; cached, so a re-run is quick).

Examples::

    lfe demo --out out/demo
    lfe demo --out out/demo --starts 200 --episodes 60
    rerun out/demo/replay.rrd      # view the recording
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    p = sub.add_parser(
        "demo", help="the whole pipeline, small", description=__doc__.splitlines()[0]
    )
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    p.add_argument("--seed", type=int, default=0, help="builder seed")
    p.add_argument("--starts", type=int, default=120, help="start placements per level")
    p.add_argument("--levels", type=int, default=4, help="levels at most")
    p.add_argument("--episodes", type=int, default=40, help="closed-loop episodes with vision")
    p.add_argument("--record", type=int, default=2, help="episodes to record")
    p.add_argument("--no-table", action="store_true", help="skip step 4 (Table 1, small)")
    p.set_defaults(func=main)


def run_demo(
    out: Path,
    *,
    seed: int = 0,
    starts: int = 120,
    levels: int = 4,
    episodes: int = 40,
    record: int = 2,
    table: bool = True,
    say=print,
) -> dict:
    """Run the small pipeline into ``out`` and return what it measured and wrote."""
    from lfe_vision.tools.build_states import build
    from lfe_vision.tools.replay import HELD_OUT_SEED, replay

    from lfe_vision.states.statemap import StateMap
    from sim_render import PlacementSampler, SceneConfig
    from sim_render.episodes import EpisodeSpec, episode_steps
    from sim_render.recording import record_episodes

    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    say(f"1/4 building a state map ({starts} starts per level, up to {levels} levels)")
    built = build(
        out / "state_map.json",
        starts=starts,
        max_levels=levels,
        seed=seed,
        progress=lambda s: say("    " + s),
    )
    say(
        f"    {built['n_states']} states, {built['search_steps']:,} search steps, "
        f"coverage {built['coverage']:.1%} (states {built['state_coverage']:.1%}), "
        f"stopped: {built['stopped_because']}"
    )
    say(f"2/4 replaying {episodes} episodes with vision in the loop")
    summary = replay(
        out / "state_map.json",
        episodes=episodes,
        progress=lambda d, n: say(f"    {d}/{n} episodes"),
    )
    summary.pop("episodes_detail")
    say(f"3/4 recording {record} episodes")
    smap = StateMap.load(out / "state_map.json")
    rrd = record_episodes(smap, out / "replay.rrd", episodes=record, seed=HELD_OUT_SEED)
    frames = out / "frames"
    frames.mkdir(exist_ok=True)
    for old in frames.glob("*.png"):
        old.unlink()
    cfg = SceneConfig()
    place = PlacementSampler(cfg, "visible").sample(1, seed=HELD_OUT_SEED)[0]
    n_frames = 0
    for rec in episode_steps(EpisodeSpec(cfg, smap.to_dict()), place, 0):
        cv2.imwrite(
            str(frames / f"onboard_{rec['step']:04d}.png"),
            cv2.cvtColor(rec["frame"], cv2.COLOR_RGB2BGR),
        )
        n_frames += 1
    table1 = None
    if table:
        from lfe_vision.tools.reproduce import reproduce

        say("4/4 Table 1 at the small scale (every method, vision in the loop)")
        table1 = reproduce(
            out / "reproduce", scale="small", restart=True, say=lambda s: say("    " + s)
        )
    return {
        "table1": table1,
        "state_map": str(out / "state_map.json"),
        "n_states": built["n_states"],
        "search_steps": built["search_steps"],
        "replay": summary,
        "rrd": str(rrd),
        "frames": n_frames,
        "frames_dir": str(frames),
        "seconds": time.perf_counter() - t0,
    }


def main(args: argparse.Namespace) -> int:
    """Run the demo and print the summary."""
    res = run_demo(
        args.out,
        seed=args.seed,
        starts=args.starts,
        levels=args.levels,
        episodes=args.episodes,
        record=args.record,
        table=not args.no_table,
        say=lambda s: print(s, file=sys.stderr, flush=True),
    )
    r = res["replay"]
    lo, hi = r["ci95"]
    print(
        f"state map: {res['n_states']} states, {res['search_steps']:,} search steps "
        f"-> {res['state_map']}"
    )
    print(
        f"vision in the loop: {r['successes']}/{r['episodes']} scored = {r['success_rate']:.1%} "
        f"(95% CI {lo:.1%}-{hi:.1%}), mean {r['mean_steps']:.0f} steps; "
        f"failures {r['failure_causes'] or 'none'}"
    )
    print(
        f"recording: {res['rrd']} (view with: rerun {res['rrd']}); "
        f"{res['frames']} PNG frames in {res['frames_dir']}"
    )
    if res["table1"] is not None:
        print(f"Table 1, small scale ({args.out / 'reproduce' / 'table1.md'}):")
        print(res["table1"]["markdown"])
    print(f"took {res['seconds']:.0f} s")
    return 0
