"""Shared pieces of the Rerun recordings: the top-down field map and the state ellipsoids."""

from __future__ import annotations

import numpy as np
import rerun as rr
from scipy.spatial.transform import Rotation

from lfe_vision.actions import Action
from lfe_vision.states.slices import slice_ellipsoid
from lfe_vision.states.statemap import StateMap
from lfe_vision.states.transform import Z_NAMES

#: One colour per level (S1, S2, ...), cycling.
LEVEL_COLOURS = [
    (230, 60, 50),
    (240, 160, 40),
    (220, 220, 60),
    (80, 200, 90),
    (60, 160, 230),
    (150, 90, 220),
]


def field_lines(
    field_length: float, field_width: float, goal_width: float, goal_depth: float = 0.2
) -> list[np.ndarray]:
    """Outline, half-way line and goal of the field (metres, x towards the goal)."""
    fl, fw, gw = 0.5 * field_length, 0.5 * field_width, 0.5 * goal_width
    outline = np.array([[-fl, -fw], [fl, -fw], [fl, fw], [-fl, fw], [-fl, -fw]])
    half = np.array([[0.0, -fw], [0.0, fw]])
    goal = np.array([[fl, -gw], [fl + goal_depth, -gw], [fl + goal_depth, gw], [fl, gw]])
    return [outline, half, goal]


def state_slices(
    state_map: StateMap, fixed: dict[int, float] | None = None
) -> rr.Ellipsoids3D | None:
    """Ellipsoids3D of every both-in-view state sliced at ``fixed`` transformed coordinates.

    The default slice is the paper's Figure 5: goal position and orientation zero, leaving the
    transformed (ball size, ball position, goal size) axes ``Z_NAMES[:3]``. States of partial
    views live in fewer components and have no place in this 5-D slice.
    """
    fixed = {3: 0.0, 4: 0.0} if fixed is None else fixed
    centers, halves, quats, colours, labels = [], [], [], [], []
    for s in state_map.states:
        if s.key != 0:
            continue
        sl = slice_ellipsoid(s.mean, s.covariance, s.boundary, fixed)
        if sl is None:
            continue
        centers.append(sl.center)
        halves.append(sl.half_sizes)
        quats.append(Rotation.from_matrix(sl.axes).as_quat())  # x, y, z, w
        colours.append(LEVEL_COLOURS[(s.level - 1) % len(LEVEL_COLOURS)])
        labels.append(f"S{s.level} {Action(s.action).name}")
    if not centers:
        return None
    return rr.Ellipsoids3D(
        centers=np.array(centers),
        half_sizes=np.array(halves),
        quaternions=[rr.Quaternion(xyzw=q) for q in quats],
        colors=colours,
        labels=labels,
        fill_mode="solid",
    )


__all__ = ["LEVEL_COLOURS", "Z_NAMES", "field_lines", "state_slices"]
