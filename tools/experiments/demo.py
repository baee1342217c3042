"""The toolkit's jobs on the default scene in a few minutes (``lfe demo``, ``make demo``).

1. A small rendered dataset, driven by the state map, made by the dataset writer and checked by
   the verifier (``lfe dataset make`` / ``lfe dataset verify``).
2. The robot shooting in closed loop with vision in the loop (rendered frames -> perception ->
   map) from held-out ``visible`` and ``anywhere`` placements, with the map without memory and
   the one over memory (``rollouts.replay``). The maps are the committed full-scale ones in
   ``datasets/maps`` (``COMMITTED``), or, with ``build=True``, ones built here.
3. The first episodes as a Rerun recording, and the first one as a strip of PNG frames with the
   perceived features drawn on them (``lfe_vision.perception.viz.draw_perception``).
4. The committed full-scale Table 1 headline (``docs/results/table1_full.json``, through
   ``table1.headline_markdown``) and the commands that reproduce it.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

from lfe_vision.outputs import locks_outputs
from lfe_vision.progress import Progress

_ROOT = Path(__file__).resolve().parents[2]

#: The committed full-scale maps the demo drives with, by name: ``lfe build-states --out
#: datasets/maps/default.json`` (the builder's defaults, seed 0) and ``lfe build-states --memory
#: --max-levels 16 --out datasets/maps/memory.json`` (the memory study's setting, seed 0).
COMMITTED = {
    "memoryless": _ROOT / "datasets" / "maps" / "default.json",
    "memory": _ROOT / "datasets" / "maps" / "memory.json",
}

#: The committed full-scale Table 1 whose headline the demo prints.
TABLE1_FULL = _ROOT / "docs" / "results" / "table1_full.json"

#: How the committed figures are reproduced (printed under them).
REPRODUCE = (
    "reproduce: `make table1-small` (Table 1 at the small scale, minutes); "
    "`make table1-full` (the full scale, every seed and peer: about 15 hours here, resumable; "
    "docs/results.md)"
)

#: Levels of a map over memory built here (``build=True``; the memory study's setting).
MEMORY_LEVELS = 16

#: Frames of the PNG strip (evenly spaced over the first recorded episode).
STRIP_FRAMES = 6


def demo_recipe(state_map: Path, *, episodes: int, frames: int) -> Any:
    """The demo dataset's recipe: ``visible`` starts, driven by ``state_map``, with segmentation."""
    from lfe_tools.data.recipe import PlacementSpec, PolicySpec, Recipe

    return Recipe(
        name="demo",
        description="the demo's episodes: visible starts driven by the state map, segmentation",
        seed=1,
        episodes=episodes,
        frames=frames,
        segmentation=True,
        placement=PlacementSpec(kind="visible", difficulty=(0.0, 0.7)),
        policy=PolicySpec(kind="state_map", path=str(state_map)),
    )


@locks_outputs(out="dir")
def run_demo(
    out: Path,
    *,
    episodes: int = 12,
    record: int = 2,
    dataset_episodes: int = 2,
    dataset_frames: int = 40,
    memory: bool = True,
    build: bool = False,
    starts: int | None = None,
    levels: int | None = None,
    seed: int = 0,
    say: Progress = print,
) -> dict[str, Any]:
    """Run the demo into ``out`` (module docstring) and return what it measured and wrote.

    ``build``: build the maps here (``starts``, ``levels``, ``seed``; None: the builder's
    defaults) instead of driving with the committed ones.
    """
    from lfe_tools.data.dataset_writer import make_dataset
    from lfe_tools.experiments.table1 import headline_markdown
    from lfe_tools.rollouts.protocol import HELD_OUT_SEED
    from lfe_tools.rollouts.recording import record_episodes
    from lfe_tools.rollouts.replay import replay
    from lfe_vision.dataset.verify import verify_dataset
    from lfe_vision.errors import ConfigError
    from lfe_vision.jsonfile import read_json
    from lfe_vision.states.statemap import StateMap

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    names = ["memoryless", "memory"] if memory else ["memoryless"]
    total = 4 + (len(names) if build else 0)
    step = 0

    def header(text: str) -> None:
        nonlocal step
        step += 1
        say(f"{step}/{total} {text} ({time.perf_counter() - t0:.0f} s so far)")

    maps: dict[str, dict[str, Any]] = {}
    for name in names:
        if build:
            from lfe_tools.training.build import build as build_map

            header(f"building the {name} map here (builder defaults where not given)")
            path = out / f"state_map_{name}.json"
            build_map(
                path,
                starts=starts,
                max_levels=levels or (MEMORY_LEVELS if name == "memory" else None),
                seed=seed,
                memory=name == "memory" or None,
                progress=lambda s: say("    " + s),
            )
            source = f"built here ({starts or 'default'} starts per level)"
        else:
            path = COMMITTED[name]
            if not path.is_file():
                raise ConfigError(f"the committed {name} map {path} is missing; use --build")
            source = f"committed, full scale ({path.relative_to(_ROOT)})"
        smap = StateMap.load(path)
        maps[name] = {
            "state_map": str(path),
            "source": source,
            "n_states": len(smap),
            "views": smap.view_counts(),
            "search_steps": int(smap.metadata["search_steps"]),
        }

    header(f"making a rendered dataset ({dataset_episodes} episodes) and verifying it")
    shutil.rmtree(out / "dataset", ignore_errors=True)  # an earlier demo's: made anew
    made = make_dataset(
        demo_recipe(
            Path(maps["memoryless"]["state_map"]), episodes=dataset_episodes, frames=dataset_frames
        ),
        out / "dataset",
        progress=lambda s: say("    " + s),
    )
    report = verify_dataset(out / "dataset")
    dataset = {**made.to_dict(), "verified": report.to_dict()}

    header(f"closed loop with vision in the loop: {episodes} episodes from each kind, each map")
    for name, m in maps.items():
        m["replay"] = {}
        for kind in ("visible", "anywhere"):
            r = replay(
                Path(m["state_map"]),
                episodes=episodes,
                placements=kind,
                progress=lambda s, tag=f"{name}, {kind}": say(f"    {tag}: {s}"),
            )
            m["replay"][kind] = r
            lo, hi = r["ci95"]
            say(f"    {name}, {kind}: {r['success_rate']:.1%} (95% CI {lo:.1%}-{hi:.1%})")

    header(f"recording {record} episodes (Rerun) and a strip of {STRIP_FRAMES} frames (PNG)")
    smap = StateMap.load(maps["memoryless"]["state_map"])
    rrd = record_episodes(smap, out / "replay.rrd", episodes=record, seed=HELD_OUT_SEED)
    first = maps["memoryless"]["replay"]["visible"]["episodes_detail"][0]
    strip = write_strip(smap, out / "frames", seed=HELD_OUT_SEED, length=first["steps"])

    header("the committed full-scale Table 1 headline")
    table1 = read_json(TABLE1_FULL, what="Table 1 results", error=ConfigError)
    return {
        "dataset": dataset,
        "maps": maps,
        "rrd": str(rrd),
        "strip": strip,
        "headline": headline_markdown(table1),
        "headline_source": str(TABLE1_FULL.relative_to(_ROOT)),
        "seconds": time.perf_counter() - t0,
    }


def write_strip(
    smap: Any, folder: Path, *, seed: int, frames: int = STRIP_FRAMES, length: int | None = None
) -> dict:
    """The first ``visible`` episode of ``seed`` (the recording's and the replay's first), drawn.

    Writes ``frames`` evenly spaced onboard frames with the perceived features on them as
    ``step_NNNN.png`` and side by side (halved) as ``strip.png``; returns the steps drawn, the
    episode's outcome and length, and the paths. ``length``: the episode's periods if known
    (else it is run once more to count them; only the drawn frames are kept).
    """
    import cv2
    import numpy as np

    from lfe_tools.rollouts.episodes import EpisodeSpec, episode_chunks, episode_steps
    from lfe_vision.jsonfile import write_bytes_atomic
    from lfe_vision.perception import Perception
    from lfe_vision.perception.viz import draw_perception
    from sim_render import PlacementSampler, SceneConfig

    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.png"):
        old.unlink()
    cfg = SceneConfig()
    spec = EpisodeSpec(cfg, smap.to_dict())
    places = PlacementSampler(cfg, "visible").sample(1, seed=seed)
    ((_, place, episode_seed),) = episode_chunks(places, seed)[0]
    if length is None:
        length = sum(1 for _ in episode_steps(spec, place, episode_seed))
    picks = {int(k) for k in np.linspace(0, length - 1, min(frames, length))}
    perception = Perception()
    drawn, paths, steps, n, outcome = [], [], [], 0, None
    for k, r in enumerate(episode_steps(spec, place, episode_seed)):
        n, outcome = k + 1, r["outcome"].name
        if k not in picks:
            continue
        caption, dbg = _caption(r), perception.debug(r["frame"])
        image = draw_perception(r["frame"], dbg, caption)
        path = folder / f"step_{r['step']:04d}.png"
        _, png = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        write_bytes_atomic(path, png.tobytes())
        paths.append(str(path))
        steps.append(int(r["step"]))
        drawn.append(draw_perception(r["frame"], dbg, caption, scale=0.5))
    strip_path = folder / "strip.png"
    _, png = cv2.imencode(".png", cv2.cvtColor(np.hstack(drawn), cv2.COLOR_RGB2BGR))
    write_bytes_atomic(strip_path, png.tobytes())
    return {
        "steps": steps,
        "outcome": outcome,
        "episode_steps": n,
        "frames": paths,
        "strip": str(strip_path),
    }


def _caption(r: dict[str, Any]) -> tuple[str, ...]:
    """What a strip frame says: the step, the action and what chose it, the perceived features."""
    f, info = r["info"]["features"], r["info"]
    action = r["action"].name
    why = f"state {info['state']}" if info["reason"] == "state" else info["reason"]
    ball = f"ball size {f.ball_size:.0f} at {f.ball_pos:+.0f}" if f.ball_visible else "no ball"
    goal = (
        f"goal size {f.goal_size:.0f} at {f.goal_pos:+.0f}, orient {f.goal_orient:+.2f}"
        if f.goal_visible
        else "no goal"
    )
    return (f"step {r['step']}: {action} by {why}", ball, goal)


def format_demo(res: dict[str, Any]) -> str:
    """What ``lfe demo`` prints at the end: what was made, measured and where it is."""
    ds = res["dataset"]
    v = ds["verified"]
    lines = [
        f"dataset: {ds['episodes']} episodes, {ds['frames_written']} frames -> {ds['path']}; "
        f"verified: {'ok' if v['ok'] else 'PROBLEMS ' + '; '.join(v['problems'])} "
        f"({v['files_checked']} files checked)"
    ]
    for name, m in res["maps"].items():
        lines.append(
            f"{name} map: {m['n_states']} states {m['views']}, {m['search_steps']:,} search "
            f"steps, {m['source']}"
        )
        for kind, r in m["replay"].items():
            lo, hi = r["ci95"]
            lines.append(
                f"  vision in the loop, {kind}: {r['successes']}/{r['episodes']} scored = "
                f"{r['success_rate']:.1%} (95% CI {lo:.1%}-{hi:.1%}); failures "
                f"{r['failure_causes'] or 'none'}"
            )
    if "memory" in res["maps"]:
        mem, plain = res["maps"]["memory"]["replay"], res["maps"]["memoryless"]["replay"]
        lines.append(
            "success with vision in the loop, without / with memory: "
            + "; ".join(
                f"{kind} {plain[kind]['success_rate']:.1%} / {mem[kind]['success_rate']:.1%}"
                for kind in plain
            )
        )
    s = res["strip"]
    lines.append(
        f"recording: {res['rrd']} (view with: rerun {res['rrd']}); strip of the first episode "
        f"({s['outcome']} after {s['episode_steps']} steps): {s['strip']} and "
        f"{len(s['frames'])} frames beside it"
    )
    lines.append(f"Table 1 at full scale (committed, {res['headline_source']}):")
    lines.append(res["headline"])
    lines.append(REPRODUCE)
    lines.append(f"took {res['seconds']:.0f} s")
    return "\n".join(lines)
