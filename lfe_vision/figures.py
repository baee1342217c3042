"""The paper's Figure 5: the state-space division after level 1 and after level 2.

The paper shows the states in the (ball size, ball position, goal size) space where the goal's
position and orientation (x4, x5) are both zero: "in front of the goal". We sample that slice
on a regular grid of feature vectors (ball size and goal size on log grids, ball position on a
linear one, ``x4 = x5 = 0``), classify every vector with ``StateMap.classify(..., max_level=L)``
(the states of levels 1..L only) and draw the ones inside a state as a 3-D scatter coloured by
the state's action, in the paper's raw pixel axes. ``log_figure5`` logs the same division to a
Rerun recording as ``Ellipsoids3D`` (the ellipsoids sliced at ``z4 = z5 = 0``, in the
transformed axes of ``states/transform.py``; ``goal_pos = 0`` is ``z4 = 0`` exactly).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lfe_vision.actions import N_ACTIONS, Action
from lfe_vision.jsonfile import write_figure, write_json
from lfe_vision.states.statemap import UNKNOWN, StateMap

#: One colour (RGB 0..255) per action, in action-id order: FF FS FB SF SS SB BF BS BB.
ACTION_COLOURS: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180),  # FF blue
    (255, 127, 14),  # FS orange
    (214, 39, 40),  # FB red
    (44, 160, 44),  # SF green
    (127, 127, 127),  # SS grey
    (148, 103, 189),  # SB purple
    (140, 86, 75),  # BF brown
    (227, 119, 194),  # BS pink
    (23, 190, 207),  # BB cyan
)


@dataclass(frozen=True)
class SliceGrid:
    """The sampled slice: ranges (px) and points per axis of the regular grid."""

    ball_size: tuple[float, float] = (5.0, 270.0)
    ball_pos: tuple[float, float] = (-270.0, 270.0)
    goal_size: tuple[float, float] = (8.0, 260.0)
    n: int = 36

    def vectors(self) -> np.ndarray:
        """Feature vectors (n^3, 5) of the grid, with ``goal_pos = goal_orient = 0``."""
        bs = np.geomspace(*self.ball_size, self.n)
        bp = np.linspace(*self.ball_pos, self.n)
        gs = np.geomspace(*self.goal_size, self.n)
        g = np.stack(np.meshgrid(bs, bp, gs, indexing="ij"), axis=-1).reshape(-1, 3)
        return np.column_stack([g, np.zeros((len(g), 2))])


def division(
    state_map: StateMap, max_level: int, grid: SliceGrid | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Grid vectors of the slice and the action of the state each falls in (-1: none)."""
    x = (grid or SliceGrid()).vectors()
    states = state_map.classify(x, max_level=max_level)
    if not len(state_map):
        return x, np.full(len(x), -1)
    actions = np.where(states == UNKNOWN, -1, state_map.actions[np.maximum(states, 0)])
    return x, actions


def plot_figure5(
    state_map: StateMap,
    path: str | Path,
    max_level: int,
    *,
    grid: SliceGrid | None = None,
    title: str | None = None,
) -> dict[str, Any]:
    """Write the division after ``max_level`` levels as a PNG; return what it shows.

    Returns ``{"path", "level", "points", "inside", "actions": {name: grid points}}``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    x, act = division(state_map, max_level, grid)
    fig = plt.figure(figsize=(7.0, 6.0), dpi=100)
    ax = fig.add_subplot(projection="3d")
    counts: dict[str, int] = {}
    for a in range(N_ACTIONS):
        sel = act == a
        if not sel.any():
            continue
        counts[Action(a).name] = int(sel.sum())
        n_states = int(((state_map.actions == a) & (state_map.levels <= max_level)).sum())
        ax.scatter(
            x[sel, 0],
            x[sel, 1],
            x[sel, 2],
            s=4,
            color=np.array(ACTION_COLOURS[a]) / 255.0,
            alpha=1.0,
            depthshade=False,
            linewidths=0,
            label=f"{Action(a).name} ({n_states} state{'s' if n_states != 1 else ''})",
        )
    g = grid or SliceGrid()
    ax.set_xlim(*g.ball_size)
    ax.set_ylim(*g.ball_pos)
    ax.set_zlim(*g.goal_size)
    ax.set_xlabel("ball size x1 [px]")
    ax.set_ylabel("ball position x2 [px]")
    ax.set_zlabel("goal size x3 [px]")
    n_lv = int((state_map.levels <= max_level).sum())
    ax.set_title(
        title
        or f"State space after level {max_level} ({n_lv} states), goal position and orientation 0",
        fontsize=10,
    )
    if counts:
        ax.legend(loc="upper left", fontsize=8, markerscale=3)
    fig.tight_layout()
    write_figure(fig, path)
    plt.close(fig)
    return {
        "path": str(path),
        "level": max_level,
        "points": int(len(x)),
        "inside": int((act >= 0).sum()),
        "actions": counts,
    }


def write_figure5(
    state_map: StateMap,
    out_dir: str | Path,
    *,
    levels: tuple[int, ...] = (1, 2),
    grid: SliceGrid | None = None,
) -> dict[str, Any]:
    """Figure 5 (a) and (b): ``figure5_level{L}.png`` per level and ``figure5.json``."""
    out_dir = Path(out_dir)
    panels = [
        plot_figure5(state_map, out_dir / f"figure5_level{lv}.png", lv, grid=grid) for lv in levels
    ]
    summary = {"slice": {"goal_pos": 0.0, "goal_orient": 0.0}, "panels": panels}
    write_json(out_dir / "figure5.json", summary, indent=1)
    return summary


def log_figure5(state_map: StateMap, path: str | Path, *, levels: tuple[int, ...] = (1, 2)):
    """A Rerun recording with ``figure5/level_L`` = the states of levels <= L as Ellipsoids3D."""
    from lfe_vision.rrd import rrd_file
    from lfe_vision.viz import state_slices

    path = Path(path)
    with rrd_file(path, "lfe_figure5", recording_id="figure5") as rec:
        for lv in levels:
            sub = StateMap([s for s in state_map.states if s.level <= lv])
            slices = state_slices(sub) if len(sub) else None
            if slices is not None:
                rec.log(f"figure5/level_{lv}", slices, static=True)
    return path
