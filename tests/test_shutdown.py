"""Clean shutdown: workers die with their parent; SIGTERM behaves like Ctrl-C.

A ``lfe dataset make`` run with 2 workers is killed (only its main process, not its process
group, so nothing but the kernel's parent-death signal can end the workers): a few seconds
later none of its children (workers, resource tracker) is alive. After SIGTERM the run says it
was interrupted (exit 130), keeps only whole episodes, leaves no temporary work, and
``--resume`` gives a dataset byte-identical to an uninterrupted run.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import live_processes, tree_bytes

from lfe_tools.data.dataset_writer import make_dataset
from lfe_tools.data.recipe import Recipe
from lfe_tools.running import shutdown
from lfe_vision.dataset import Dataset
from lfe_vision.dataset.format import EPISODE_FILE, TMP_DIR, load_json, sha256_file

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = """
import sys
from lfe_tools.cli import lfe as cli

if __name__ == "__main__":
    cli.SUBCOMMANDS = ("dataset",)
    sys.exit(cli.main(sys.argv[1:]))
"""

RECIPE = {
    "name": "shutdown",
    "seed": 5,
    "episodes": 8,
    "frames": 10,
    "segmentation": True,
    "policy": {"kind": "random", "hold": 3},
    "randomise": {"light": 0.2, "colour": 0.1},
}


def _children(pid: int) -> set[int]:
    """Pids of the live processes whose parent is ``pid``."""
    return {child for child, (parent, _) in live_processes().items() if parent == pid}


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.add(pid)
    return alive


def _start(tmp_path: Path, out: Path) -> subprocess.Popen:
    script = tmp_path / "lfe_main.py"
    script.write_text(SCRIPT)
    recipe = tmp_path / "shutdown.json"
    recipe.write_text(json.dumps(RECIPE))
    argv = [sys.executable, str(script), "dataset", "make", str(recipe), "--out", str(out)]
    return subprocess.Popen(
        [*argv, "--workers", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own group: killpg in the cleanup reaches every stray
        cwd=ROOT,
    )


def _wait_for_workers_and_an_episode(proc: subprocess.Popen, out: Path) -> set[int]:
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        kids = _children(proc.pid)
        episodes = out / "episodes"
        if len(kids) >= 2 and episodes.is_dir() and any(episodes.iterdir()):
            return kids  # the 2 workers (and the resource tracker)
        time.sleep(0.02)
    raise AssertionError(f"no episode with 2 workers in time: {_children(proc.pid)}")


def _wait_gone(pids: set[int], seconds: float) -> set[int]:
    deadline = time.monotonic() + seconds
    while _alive(pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    return _alive(pids)


def _kill_run(tmp_path: Path, out: Path, sig: int) -> tuple[subprocess.Popen, str, set[int]]:
    proc = _start(tmp_path, out)
    try:
        kids = _wait_for_workers_and_an_episode(proc, out)
        os.kill(proc.pid, sig)  # the main process only
        proc.wait(timeout=60)
        left = _wait_gone(kids, 60.0)  # before reading stderr: a stray worker would hold it open
        if left:
            os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=30)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    return proc, err, left


def _whole_episodes(out: Path) -> list[str]:
    names = sorted(p.name for p in (out / "episodes").iterdir())
    for name in names:
        record = load_json(out / "episodes" / name / EPISODE_FILE)
        for rel, entry in record["files"].items():
            assert sha256_file(out / "episodes" / name / rel) == entry["sha256"]
    return names


@pytest.mark.slow
def test_sigkill_of_the_parent_ends_its_workers(tmp_path: Path) -> None:
    out = tmp_path / "killed"
    proc, _, left = _kill_run(tmp_path, out, signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL
    assert not left, f"still alive 5 s after the parent died: {left}"
    assert 1 <= len(_whole_episodes(out)) < RECIPE["episodes"]


@pytest.mark.slow
def test_sigterm_is_ctrl_c_and_resume_equals_an_uninterrupted_run(tmp_path: Path) -> None:
    out = tmp_path / "terminated"
    proc, err, left = _kill_run(tmp_path, out, signal.SIGTERM)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "lfe dataset: interrupted" in err and "--resume" in err
    assert not left, f"still alive 5 s after SIGTERM: {left}"
    names = _whole_episodes(out)
    assert 1 <= len(names) < RECIPE["episodes"]
    assert not (out / TMP_DIR).exists()
    assert not load_json(out / "dataset.json")["complete"]
    result = make_dataset(Recipe.from_dict(RECIPE), out, workers=1, resume=True, progress=None)
    assert result.skipped == len(names)
    fresh = tmp_path / "fresh"
    make_dataset(Recipe.from_dict(RECIPE), fresh, workers=1, progress=None)
    Dataset.open(out)
    assert tree_bytes(out) == tree_bytes(fresh)


def test_sigterm_as_interrupt_raises_keyboard_interrupt_and_restores_the_handler() -> None:
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt), shutdown.sigterm_as_interrupt():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1)
    assert signal.getsignal(signal.SIGTERM) is before


def test_die_with_parent_exits_when_the_parent_is_already_gone() -> None:
    code = "from lfe_tools.running.shutdown import die_with_parent; die_with_parent(1); print('x')"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 1 and res.stdout == ""


POOL_SCRIPT = """
import multiprocessing as mp, os, sys, time
from lfe_tools.running.shutdown import die_with_parent

def busy(_):  # a long task: an idle worker would also end on its queue's EOF
    sys.stdout.write(f"{os.getpid()}\\n")
    sys.stdout.flush()
    time.sleep(120)

if __name__ == "__main__":
    ctx = mp.get_context("spawn")
    with ctx.Pool(2, initializer=die_with_parent, initargs=(os.getpid(),)) as pool:
        pool.map_async(busy, range(2), chunksize=1)
        time.sleep(120)
"""


def test_spawn_pool_workers_die_when_the_parent_is_killed(tmp_path: Path) -> None:
    """The ``episodes`` pool's initializer: its workers end with a SIGKILLed parent."""
    script = tmp_path / "pool.py"
    script.write_text(POOL_SCRIPT)
    proc = subprocess.Popen(
        [sys.executable, str(script)],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
        cwd=ROOT,
    )
    try:
        workers: set[int] = set()
        while len(workers) < 2:
            workers |= {int(t) for t in proc.stdout.readline().split()}
        assert workers and workers <= _children(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        assert not _wait_gone(workers, 60.0)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
        proc.stdout.close()


LATE_SIGTERM = """
import atexit, os, signal, sys, time
from lfe_tools.cli import lfe as cli

def late_sigterm():  # the command has ended and its status is decided: teardown is under way
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(5)
    sys.stderr.write("teardown went on after SIGTERM\\n")

def last_stage_sigterm():  # runs after the script's own hooks: the interpreter's last stage
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(0.5)
    sys.stderr.write("last stage went on after SIGTERM\\n")

if __name__ == "__main__":
    if sys.argv[1] == "last":
        atexit.register(last_stage_sigterm)  # registered before the script's: runs after them
    main = cli.main

    def main_then_hook(*args, **kwargs):  # registered after the script's hooks: runs before
        if sys.argv[1] == "atexit":
            atexit.register(late_sigterm)
        return main(*args, **kwargs)

    cli.main = main_then_hook
    sys.argv = ["lfe", *sys.argv[2:]]
    cli.console_main()
"""


@pytest.mark.parametrize(
    ("argv", "expected"),
    [(["dataset", "info", "no-such-dataset"], 2), (["dataset", "--help"], 0)],
    ids=["error", "help"],
)
def test_sigterm_after_the_command_ended_exits_with_its_status(tmp_path, argv, expected) -> None:
    """A SIGTERM during teardown neither kills the process by signal nor waits for teardown;
    in the interpreter's last stage (after the script's own ``atexit`` hook, where Python puts
    its signal handlers back to the default action) it is ignored, and the run still ends with
    its own status, never "killed by SIGTERM"."""
    script = tmp_path / "late.py"
    script.write_text(LATE_SIGTERM)
    for stage in ("atexit", "last"):
        res = subprocess.run(
            [sys.executable, str(script), stage, *argv], capture_output=True, text=True, cwd=tmp_path
        )
        assert res.returncode == expected, (stage, res.stderr[-2000:])
        assert "teardown went on" not in res.stderr and "Traceback" not in res.stderr
        assert ("last stage went on" in res.stderr) == (stage == "last"), res.stderr[-2000:]
