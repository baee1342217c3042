"""Words every room shares: episode outcomes, placement kinds, segmentation labels.

Defined once here and imported by the simulator (which produces them), the dataset format
(which stores them as numbers) and the tools (which report them), so a code means the same
everywhere.
"""

from __future__ import annotations

import enum


class Outcome(enum.IntEnum):
    """How an episode stands after a control period (the dataset's ``outcome`` column)."""

    RUNNING = 0
    SCORED = 1
    BALL_OUT = 2
    ROBOT_OUT = 3
    TIMEOUT = 4
    STALLED = 5  # used by trial runners: a repeated action that no longer changes anything

    @property
    def done(self) -> bool:
        """True for every outcome but RUNNING."""
        return self is not Outcome.RUNNING


#: Outcome code -> its name in files (lower case).
OUTCOME_NAMES: dict[int, str] = {int(o): o.name.lower() for o in Outcome}

#: Where an evaluation episode starts (``sim_render.PlacementSampler``): ball and goal in view
#: (``visible``), robot turned away from them (``turned``), on a circle round the ball
#: (``orbit``), or anywhere on the field (``anywhere``).
PLACEMENT_KINDS: tuple[str, ...] = ("visible", "turned", "orbit", "anywhere")
#: Where the state builder's trials may start (a level's schedule entry): the placement kinds,
#: and starts reached by driving from one (``spun``, ``detour``, ``return``, ``unseen``; see
#: ``lfe_vision.states.builder``), in the order of a level schedule from easy to hard.
START_KINDS: tuple[str, ...] = (
    "visible", "turned", "orbit", "spun", "detour", "return", "unseen", "anywhere",
)  # fmt: skip


class Segmentation(enum.IntEnum):
    """Labels of a segmentation image (uint8 per pixel)."""

    BACKGROUND = 0  # floor, lines, walls, clutter
    BALL = 1
    POLE_LEFT = 2  # the goal post at +y
    POLE_RIGHT = 3
    CROSSBAR = 4
    DISTRACTOR = 5  # objects coloured like the ball or the goal


#: Segmentation label -> its name in files (lower case).
SEGMENTATION_LABELS: dict[int, str] = {int(s): s.name.lower() for s in Segmentation}

__all__ = [
    "OUTCOME_NAMES",
    "PLACEMENT_KINDS",
    "SEGMENTATION_LABELS",
    "START_KINDS",
    "Outcome",
    "Segmentation",
]
