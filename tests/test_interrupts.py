"""Every long command is killable: SIGTERM at a random moment, then resume, gives the same result.

Each case runs a long ``lfe`` command at a tiny scale twice: once without interruption, and
once sent SIGTERM at a random moment after its first checkpoint (a safe point has passed, so
there is something to keep), then started again with the command it printed. The interrupted
run must exit 130 with ``interrupted`` and the resume command on stderr and no traceback;
the resumed run's result must equal the uninterrupted one's, apart from provenance and wall
times. The delay is drawn afresh each run and named in every failure message.
"""

from __future__ import annotations

import json
import random
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # several runs of each command: make test, not make test-fast

LFE = str(Path(sys.executable).parent / "lfe")
#: Keys that differ between two runs of the same work: timings and what wrote the file.
VOLATILE = ("seconds", "wall", "provenance", "started", "elapsed", "steps_per_second", "rrd")


def stable(obj):
    """``obj`` without the keys of ``VOLATILE`` (at any depth)."""
    if isinstance(obj, dict):
        return {k: stable(v) for k, v in obj.items() if not any(w in k for w in VOLATILE)}
    if isinstance(obj, list):
        return [stable(v) for v in obj]
    return obj


def run(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """``lfe argv`` in ``cwd`` (outputs are given relative: both runs write the same names)."""
    cwd.mkdir(parents=True, exist_ok=True)
    res = subprocess.run([LFE, *argv], capture_output=True, text=True, cwd=cwd)
    assert res.returncode == 0, res.stderr[-3000:]
    return res


def interrupt_and_resume(
    argv: list[str], cwd: Path, started: Callable[[Path], bool], *, latest: float = 1.0
) -> tuple[Path, float]:
    """Run ``lfe argv`` in a folder of ``cwd``, SIGTERM it after ``started``, resume it there.

    The signal comes a random delay in [0, ``latest``] s after ``started(folder)`` first holds
    (a checkpoint exists). A run that finished before the signal interrupted nothing: it is
    discarded and tried again in a new folder with half the longest delay. Returns the folder
    of the resumed run and the delay.
    """
    for attempt in range(4):
        folder = cwd / f"run{attempt}"
        folder.mkdir(parents=True)
        delay = random.uniform(0.0, latest)
        proc = subprocess.Popen(
            [LFE, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=folder
        )
        while not started(folder):
            assert proc.poll() is None, f"ended before its first checkpoint: {proc.communicate()}"
            time.sleep(0.05)
        time.sleep(delay)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=600)
        if proc.returncode == 0:  # finished before the signal: nothing was interrupted
            latest /= 2
            continue
        what = f"SIGTERM {delay:.2f} s after the first checkpoint"
        assert proc.returncode == 130, f"{what}: exit {proc.returncode}\n{err[-3000:]}"
        assert "Traceback" not in err, f"{what}:\n{err[-3000:]}"
        lines = err.strip().splitlines()
        assert lines[-2].endswith(": interrupted"), f"{what}:\n{err[-1000:]}"
        assert "finished work is kept; resume with: " in lines[-1], f"{what}:\n{err[-1000:]}"
        again = shlex.split(lines[-1].split("resume with: ", 1)[1])
        assert again[0] == "lfe"
        run(again[1:], folder)
        return folder, delay
    pytest.fail(f"every run finished before SIGTERM (last delay drawn up to {latest:.2f} s)")


def test_build_states(tmp_path: Path) -> None:
    common = ["--starts", "12", "--max-levels", "3", "--coverage-samples", "8", "--seed", "2"]
    argv = ["build-states", "--out", "map.json", *common]
    run(argv, tmp_path / "a")
    b, delay = interrupt_and_resume(
        argv, tmp_path / "b", lambda f: (f / "map.partial.json").exists(), latest=2.0
    )
    a_doc, b_doc = (json.loads((d / "map.json").read_text()) for d in (tmp_path / "a", b))
    assert stable(a_doc) == stable(b_doc), f"SIGTERM {delay:.2f} s after the first level"


def test_qlearn(tmp_path: Path) -> None:
    common = ["--steps", "4000", "--eval-interval", "1000", "--eval-episodes", "4"]
    common += ["--test-episodes", "4", "--batch", "4", "--threads", "1", "--seed", "1"]
    argv = ["qlearn", "--out", "q.json", *common]
    run(argv, tmp_path / "a")
    b, delay = interrupt_and_resume(
        argv, tmp_path / "b", lambda f: any(f.glob("q.ckpt*.npz")), latest=1.5
    )
    a_doc, b_doc = (json.loads((d / "q.json").read_text()) for d in (tmp_path / "a", b))
    assert stable(a_doc) == stable(b_doc), f"SIGTERM {delay:.2f} s after the first checkpoint"


def test_robustness(tmp_path: Path) -> None:
    import numpy as np

    from lfe_vision.actions import Action
    from lfe_vision.states.statemap import State, StateMap

    smap = StateMap([State(np.array([5.0, 0, 4.5, 0, 0]), np.eye(5) * 0.3, int(Action.FF), 1, 7.0)])
    path = smap.save(tmp_path / "map.json")
    common = ["--state-map", str(path), "--quick", "--disturbances", "frame_drop", "blur"]
    common += ["--episodes", "2", "--base-episodes", "2", "--max-steps", "30", "--workers", "1"]
    argv = ["robustness", *common, "--out", "rob"]
    run(argv, tmp_path / "a")
    b, delay = interrupt_and_resume(
        argv, tmp_path / "b", lambda f: any(f.glob("rob/cells/*.json")), latest=2.0
    )
    a_doc, b_doc = (
        json.loads((d / "rob" / "robustness.json").read_text()) for d in (tmp_path / "a", b)
    )
    assert stable(a_doc) == stable(b_doc), f"SIGTERM {delay:.2f} s after the first cell"


@pytest.mark.peers
def test_peers(tmp_path: Path) -> None:
    """Interrupted and resumed, the run ends; its curve up to the checkpoint is the first run's.

    Not the same result: a resumed SB3 run starts its worlds' episodes afresh (the checkpoint
    holds no environment state), so later points may differ (docs/reliability.md).
    """
    common = ["ppo", "--steps", "6000", "--envs", "2", "--eval-interval", "1000"]
    common += ["--eval-episodes", "4", "--test-episodes", "2", "--threads", "1"]
    argv = ["peers", *common, "--out", "p"]
    run(argv, tmp_path / "a")
    b, delay = interrupt_and_resume(
        argv, tmp_path / "b", lambda f: (f / "p" / "checkpoint" / "state.json").exists()
    )
    a_rep, b_rep = (json.loads((d / "p" / "report.json").read_text()) for d in (tmp_path / "a", b))
    assert b_rep["steps"] == a_rep["steps"] or b_rep["steps"] >= 6000 - 2 * 4
    assert b_rep["curve"][:1] == a_rep["curve"][:1], f"SIGTERM {delay:.2f} s after a checkpoint"
