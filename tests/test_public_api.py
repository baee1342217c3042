"""The public API: what ``lfe_vision`` exports, what each package says is public, and that
importing it stays light (the rooms' import rules are tests/test_rooms.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import lfe_vision

ROOT = Path(__file__).resolve().parents[1]


def test_the_names_a_user_builds_with_import_from_the_top():
    from lfe_vision import (
        Action,
        Controller,
        Features,
        Perception,
        PerceptionConfig,
        PolicyConfig,
        StateMap,
        StateSpaceBuilder,
    )
    from lfe_vision.control import Controller as C
    from lfe_vision.perception.pipeline import Perception as P
    from lfe_vision.states.builder import StateSpaceBuilder as B

    assert (Controller, Perception, StateSpaceBuilder) == (C, P, B)
    assert {"Perception", "StateMap", "Features", "Action", "LfeError"} <= set(lfe_vision.__all__)
    for name in lfe_vision.__all__:
        assert getattr(lfe_vision, name) is not None
    assert PerceptionConfig().to_dict()["format"]
    assert PolicyConfig.from_dict(PolicyConfig().to_dict()) == PolicyConfig()
    assert len(StateMap()) == 0
    assert np.isnan(Features().vector()).all()  # nothing measured: every feature unknown
    assert [a.name for a in Action][:3] == ["FF", "FS", "FB"]
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        lfe_vision.Nope  # noqa: B018


@pytest.mark.parametrize(
    "package",
    [
        "lfe_vision.perception",
        "lfe_vision.states",
        "lfe_vision.baselines",
        "lfe_vision.dataset",
        "sim_render",
        "lfe_tools.api",
    ],
)
def test_packages_state_their_public_names(package):
    import importlib

    mod = importlib.import_module(package)
    assert "Public" in (mod.__doc__ or "")
    for name in mod.__all__:
        assert getattr(mod, name) is not None, name


def test_import_lfe_vision_does_not_import_opencv_or_scipy():
    code = (
        "import sys, lfe_vision, lfe_vision.features, lfe_vision.actions, lfe_vision.errors\n"
        "heavy = sorted(m for m in ('cv2', 'scipy') if m in sys.modules)\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.strip() == ""


def test_one_side_tracker_per_robot_and_vectorised():
    from lfe_vision.features import Features, Side, SideMemory, SideTracker

    nan = np.nan
    frames = np.array(
        [[30, -10, 50, 20, 0], [nan, nan, 50, -5, 0], [nan, nan, nan, nan, nan]], dtype=float
    )
    tracker, memory = SideTracker(), SideMemory(1)
    for x in frames:
        f = tracker.update(Features.from_vector(x))
        memory.update(x[None])
        assert (int(f.ball_side), int(f.goal_side)) == (memory.ball[0], memory.goal[0])
    assert (tracker.ball_side, tracker.goal_side) == (Side.LEFT, Side.LEFT)
    many = SideMemory(3, [None, (1, -1), type("P", (), {"seen_sides": (-1, 1)})()])
    assert many.ball.tolist() == [0, 1, -1] and many.goal.tolist() == [0, -1, 1]
    many.update(frames[:1], np.array([2]))
    assert many.ball.tolist() == [0, 1, -1] and many.goal.tolist() == [0, -1, 1]
    many.reset(slice(None))
    assert many.ball.tolist() == [0, 0, 0]


def test_frozen_records_of_arrays_compare_by_identity():
    from lfe_vision.states.statemap import State

    s = State(np.zeros(5), np.eye(5), 0, 1, 7.0)
    assert s == s
    s == State(np.zeros(5), np.eye(5), 0, 1, 7.0)  # noqa: B015  (must not raise)
