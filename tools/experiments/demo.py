"""The whole pipeline at a small scale on the default scene (``lfe demo``, ``make demo``).

Build a state map (``training.build``) and one with states over memory (``memory=True``, what
left the view: ``lfe_vision.memory``), replay both with vision in the loop from held-out
``visible`` and ``anywhere`` placements (``rollouts.replay``), record the first episodes and
write the first one's onboard frames as PNGs, then Table 1 at the small scale
(``experiments.reproduce``).
"""

from __future__ import annotations

import time
from pathlib import Path

from lfe_vision.outputs import locks_outputs

#: Levels of the demo's build over memory (``MEMORY_SCHEDULE`` has 15 entries; the memory
#: study's setting) and its starts per level: a small scale (the full one takes minutes more;
#: its measured figures are docs/results.md's "Memory").
MEMORY_LEVELS = 16
MEMORY_STARTS = 30


@locks_outputs(out="dir")
def run_demo(
    out: Path,
    *,
    seed: int = 0,
    starts: int | None = None,
    levels: int | None = None,
    episodes: int = 40,
    record: int = 2,
    memory: bool = True,
    table: bool = True,
    say=print,
) -> dict:
    """Run the small pipeline into ``out`` and return what it measured and wrote."""
    from lfe_tools.rollouts.protocol import HELD_OUT_SEED
    from lfe_tools.rollouts.recording import record_episodes
    from lfe_tools.rollouts.replay import replay
    from lfe_tools.training.build import build
    from lfe_vision.states.statemap import StateMap

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    say("1/5 building a state map (the builder's defaults where not given)")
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
    maps = {"memoryless": out / "state_map.json"}
    memory_built = None
    if memory:
        say(
            f"2/5 building a state map over memory at a small scale ({starts or MEMORY_STARTS} "
            "starts per level; MEMORY_SCHEDULE: driven and unseen starts)"
        )
        maps["memory"] = out / "state_map_memory.json"
        memory_built = build(
            maps["memory"],
            starts=starts or MEMORY_STARTS,
            max_levels=levels or MEMORY_LEVELS,
            seed=seed,
            memory=True,
            progress=lambda s: say("    " + s),
        )
        say(
            f"    {memory_built['n_states']} states {memory_built['views']}, "
            f"{memory_built['search_steps']:,} search steps"
        )
    replays: dict[str, dict] = {}
    for name, path in maps.items():
        replays[name] = {}
        for kind in ("visible", "anywhere"):
            say(f"3/5 replaying the {name} map: {episodes} {kind} episodes, vision in the loop")
            replays[name][kind] = replay(
                path,
                episodes=episodes,
                placements=kind,
                progress=lambda d, n: say(f"    {d}/{n} episodes"),
            )
            replays[name][kind].pop("episodes_detail")
    summaries = replays["memoryless"]
    say(f"4/5 recording {record} episodes")
    smap = StateMap.load(out / "state_map.json")
    rrd = record_episodes(smap, out / "replay.rrd", episodes=record, seed=HELD_OUT_SEED)
    frames = out / "frames"
    n_frames = write_onboard_frames(smap, frames, seed=HELD_OUT_SEED)
    table1 = None
    if table:
        from lfe_tools.experiments.reproduce import reproduce

        say("5/5 Table 1 at the small scale (every method, vision in the loop)")
        table1 = reproduce(
            out / "reproduce", scale="small", restart=True, say=lambda s: say("    " + s)
        )
    return {
        "table1": table1,
        "table1_path": str(out / "reproduce" / "table1.md"),
        "state_map": str(out / "state_map.json"),
        "n_states": built["n_states"],
        "search_steps": built["search_steps"],
        "views": built["views"],
        "replay": summaries,
        "memory": None
        if memory_built is None
        else {
            "state_map": str(maps["memory"]),
            "n_states": memory_built["n_states"],
            "starts": starts or MEMORY_STARTS,
            "search_steps": memory_built["search_steps"],
            "views": memory_built["views"],
            "replay": replays["memory"],
        },
        "rrd": str(rrd),
        "frames": n_frames,
        "frames_dir": str(frames),
        "seconds": time.perf_counter() - t0,
    }


def write_onboard_frames(smap, folder: Path, *, seed: int) -> int:
    """One ``visible`` episode's onboard frames as lossless PNGs in ``folder``; returns how many."""
    import cv2

    from lfe_tools.rollouts.episodes import EpisodeSpec, episode_steps
    from lfe_vision.jsonfile import write_bytes_atomic
    from sim_render import PlacementSampler, SceneConfig

    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.png"):
        old.unlink()
    cfg = SceneConfig()
    place = PlacementSampler(cfg, "visible").sample(1, seed=seed)[0]
    n_frames = 0
    for rec in episode_steps(EpisodeSpec(cfg, smap.to_dict()), place, 0):
        _, png = cv2.imencode(".png", cv2.cvtColor(rec["frame"], cv2.COLOR_RGB2BGR))
        write_bytes_atomic(folder / f"onboard_{rec['step']:04d}.png", png.tobytes())
        n_frames += 1
    return n_frames


def format_demo(res: dict) -> str:
    """What ``lfe demo`` prints at the end."""
    lines = [
        f"state map: {res['n_states']} states {res['views']}, {res['search_steps']:,} search "
        f"steps -> {res['state_map']}"
    ]
    for kind, r in res["replay"].items():
        lo, hi = r["ci95"]
        lines.append(
            f"vision in the loop, {kind}: {r['successes']}/{r['episodes']} scored = "
            f"{r['success_rate']:.1%} (95% CI {lo:.1%}-{hi:.1%}); periods: state "
            f"{r['state_share']:.1%}, hold {r['hold_share']:.1%}, rule {r['fallback_share']:.1%}; "
            f"failures {r['failure_causes'] or 'none'}"
        )
    mem = res.get("memory")
    if mem is not None:
        lines.append(
            f"state map over memory ({mem['starts']} starts per level): {mem['n_states']} "
            f"states {mem['views']}, {mem['search_steps']:,} search steps -> {mem['state_map']}"
        )
        lines.append(
            "success with vision in the loop, without / with memory: "
            + "; ".join(
                f"{kind} {res['replay'][kind]['success_rate']:.1%} / "
                f"{mem['replay'][kind]['success_rate']:.1%}"
                for kind in res["replay"]
            )
        )
    lines.append(
        f"recording: {res['rrd']} (view with: rerun {res['rrd']}); "
        f"{res['frames']} PNG frames in {res['frames_dir']}"
    )
    if res["table1"] is not None:
        lines.append(f"Table 1, small scale ({res['table1_path']}):")
        lines.append(res["table1"]["markdown"])
    lines.append(f"took {res['seconds']:.0f} s")
    return "\n".join(lines)
