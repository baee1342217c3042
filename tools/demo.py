"""``lfe demo``: the whole pipeline at a small scale on the default scene (``make demo``).

1. Build a state map with the paper's algorithm on the fast runner (the builder's defaults:
   both-in-view levels, then partial-view levels; the map drives with no rule of ours).
2. Replay it in closed loop with vision in the loop (rendered frames -> perception -> map)
   from seeded held-out ``visible`` and ``anywhere`` placements and print the success rates
   and what chose the actions (shares of periods: state, map-derived hold, rule).
3. Record the first episodes to a Rerun file and write the first one's onboard frames as
   lossless PNGs.
4. Table 1 at the small scale (``lfe reproduce --scale small --out OUT/reproduce``: every
   method on the same held-out placements, vision in the loop; cached, so a re-run is quick).

Examples::

    lfe demo --out out/demo
    lfe demo --out out/demo --starts 100 --episodes 60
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
    p.add_argument("--starts", type=int, help="start placements per level (builder default)")
    p.add_argument("--levels", type=int, help="levels at most (builder default)")
    p.add_argument("--episodes", type=int, default=40, help="closed-loop episodes with vision")
    p.add_argument("--record", type=int, default=2, help="episodes to record")
    p.add_argument("--no-table", action="store_true", help="skip step 4 (Table 1, small)")
    p.set_defaults(func=main)


def run_demo(
    out: Path,
    *,
    seed: int = 0,
    starts: int | None = None,
    levels: int | None = None,
    episodes: int = 40,
    record: int = 2,
    table: bool = True,
    say=print,
) -> dict:
    """Run the small pipeline into ``out`` and return what it measured and wrote."""
    from lfe_vision.tools.build_states import build
    from lfe_vision.tools.replay import replay

    from lfe_vision.states.statemap import StateMap
    from sim_render import PlacementSampler, SceneConfig
    from sim_render.harness.episodes import EpisodeSpec, episode_steps
    from sim_render.harness.protocol import HELD_OUT_SEED
    from sim_render.harness.recording import record_episodes

    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    say("1/4 building a state map (the builder's defaults where not given)")
    built = build(
        out / "state_map.json",
        starts=starts,
        max_levels=levels,
        seed=seed,
        progress=lambda s: say("    " + s),
    )
    say(
        f"    {built['n_states']} states {built['views']}, {built['search_steps']:,} search "
        f"steps, coverage {built['coverage']:.1%}, stopped: {built['stopped_because']}"
    )
    summaries = {}
    for kind in ("visible", "anywhere"):
        say(f"2/4 replaying {episodes} {kind} episodes with vision in the loop")
        summaries[kind] = replay(
            out / "state_map.json",
            episodes=episodes,
            placements=kind,
            progress=lambda d, n: say(f"    {d}/{n} episodes"),
        )
        summaries[kind].pop("episodes_detail")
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
        "views": built["views"],
        "replay": summaries,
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
    print(
        f"state map: {res['n_states']} states {res['views']}, {res['search_steps']:,} search "
        f"steps -> {res['state_map']}"
    )
    for kind, r in res["replay"].items():
        lo, hi = r["ci95"]
        print(
            f"vision in the loop, {kind}: {r['successes']}/{r['episodes']} scored = "
            f"{r['success_rate']:.1%} (95% CI {lo:.1%}-{hi:.1%}); periods: state "
            f"{r['state_share']:.1%}, hold {r['hold_share']:.1%}, rule {r['fallback_share']:.1%}; "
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
