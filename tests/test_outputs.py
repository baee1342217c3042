"""Locked outputs and filesystem faults: one writer per output, one-line errors naming the path."""

from __future__ import annotations

import errno
import functools
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from lfe_vision.errors import OutputError, OutputLockedError, StateMapError
from lfe_vision.jsonfile import write_json
from lfe_vision.outputs import DIR_LOCK, check_output, lock_path, locks_outputs, output_lock

ROOT = Path(__file__).resolve().parents[1]

HOLDER = textwrap.dedent(
    """
    import sys, time
    from lfe_vision.outputs import output_lock

    with output_lock(sys.argv[1], sys.argv[2], kind=sys.argv[3]):
        print("locked", flush=True)
        time.sleep(60)
    """
)

CLI = textwrap.dedent(
    """
    import sys
    from lfe_tools.cli import lfe as cli

    if __name__ == "__main__":
        cli.SUBCOMMANDS = (sys.argv[1],)  # only the one under test
        sys.exit(cli.main(sys.argv[1:]))
    """
)


def _hold(tmp_path: Path, target: Path, command: str, kind: str) -> subprocess.Popen:
    script = tmp_path / "holder.py"
    script.write_text(HOLDER)
    proc = subprocess.Popen(
        [sys.executable, str(script), str(target), command, kind],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    assert proc.stdout.readline().strip() == "locked"
    return proc


def _lfe(tmp_path: Path, *args: str, **kwargs) -> subprocess.Popen:
    script = tmp_path / "lfe_main.py"
    script.write_text(CLI)
    return subprocess.Popen(
        [sys.executable, str(script), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        **kwargs,
    )


# -- the lock -------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["file", "dir"])
def test_a_second_writer_is_refused_naming_the_holder(tmp_path: Path, kind: str) -> None:
    target = tmp_path / ("out.json" if kind == "file" else "out")
    command = "lfe dataset make r.toml --out out"
    proc = _hold(tmp_path, target, command, kind)
    try:
        assert lock_path(target, kind) == (
            target / DIR_LOCK if kind == "dir" else tmp_path / ".out.json.lock"
        )
        held = json.loads(lock_path(target, kind).read_text())
        assert held["pid"] == proc.pid and held["command"] == command
        with pytest.raises(OutputLockedError) as info:
            with output_lock(target, "lfe other", kind=kind):
                pytest.fail("took a held lock")
        # refused while the holder still holds it (the holder never lets go: a waiting
        # writer would never have returned)
        assert proc.poll() is None
        assert json.loads(lock_path(target, kind).read_text())["pid"] == proc.pid
        message = str(info.value)
        assert f"{target} is being written by pid {proc.pid} ({command})" in message
        assert "wait for it or choose another --out" in message
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize("kind", ["file", "dir"])
def test_a_holder_killed_with_sigkill_no_longer_blocks(
    tmp_path: Path, kind: str, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / ("out.json" if kind == "file" else "out")
    proc = _hold(tmp_path, target, "lfe qlearn --out out.json", kind)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert lock_path(target, kind).exists()  # a stale lock file stays behind ...
    capsys.readouterr()
    with output_lock(target, "lfe next", kind=kind) as lock:  # ... and is taken over
        assert json.loads(lock.read_text())["pid"] == os.getpid()
    # ... saying so, naming the dead holder
    err = capsys.readouterr().err
    assert f"removed the stale lock {lock_path(target, kind)} of pid {proc.pid}" in err, err
    assert "lfe qlearn --out out.json" in err
    assert not lock_path(target, kind).exists()  # a clean release removes it
    with output_lock(target, "lfe again", kind=kind):  # no stale lock now: nothing said
        pass
    assert "stale" not in capsys.readouterr().err


def test_nested_locks_of_one_process_and_the_decorator(tmp_path: Path) -> None:
    seen = []

    @locks_outputs(out="dir", rrd="file")
    def command(out: Path, *, rrd: Path | None = None) -> str:
        with output_lock(out, kind="dir"):  # the same process may take it again
            seen.append(lock_path(out, "dir").exists())
        seen.append(lock_path(out, "dir").exists())
        return "done"

    assert command(tmp_path / "o") == "done"
    assert command(tmp_path / "o", rrd=tmp_path / "r.rrd") == "done"
    assert seen == [True, True, True, True]
    assert not lock_path(tmp_path / "o", "dir").exists()
    assert not lock_path(tmp_path / "r.rrd").exists()
    with pytest.raises(TypeError, match="no arguments"):
        locks_outputs(missing="dir")(lambda out: None)


# -- two runs of lfe dataset make into one folder -------------------------------------------------

RECIPE = {
    "name": "locked",
    "seed": 5,
    "episodes": 6,
    "frames": 8,
    "segmentation": True,
    "policy": {"kind": "random", "hold": 2},
    "randomise": {"light": 0.2, "colour": 0.1},
}


@pytest.mark.slow
def test_a_concurrent_resume_is_refused_and_the_first_run_completes(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    from lfe_tools.cli import lfe as cli
    from lfe_vision.dataset import verify_dataset

    recipe = tmp_path / "locked.json"
    recipe.write_text(json.dumps(RECIPE))
    out = tmp_path / "ds"
    args = ["dataset", "make", str(recipe), "--out", str(out), "--workers", "1", "--resume"]
    first = _lfe(tmp_path, *args)
    try:
        deadline = time.monotonic() + 60
        while not (out / DIR_LOCK).exists() or not (out / DIR_LOCK).read_text():
            assert first.poll() is None, first.communicate()
            assert time.monotonic() < deadline, "the first run never took the lock"
            time.sleep(0.02)
        monkeypatch.setattr(cli, "SUBCOMMANDS", ("dataset",))
        assert cli.main(args) == 2
        err = capsys.readouterr().err.strip()
        assert first.poll() is None, "the first run ended before the second was refused"
        assert "\n" not in err and err.startswith("lfe dataset: error: ")
        assert f"{out} is being written by pid {first.pid} (lfe dataset make" in err
        _, first_err = first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 0, first_err
    report = verify_dataset(out)
    assert report.ok, report.problems
    assert report.episodes == RECIPE["episodes"]
    assert not (out / DIR_LOCK).exists()


# -- checks before long work ----------------------------------------------------------------------


def _file(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("x")
    return path


@pytest.mark.parametrize(
    ("layout", "target", "kind", "match"),
    [
        ("f", "f/map.json", "file", r"cannot write .*f/map\.json: .*/f is a file, not a folder"),
        ("f", "f/a/b/map.json", "file", r"/f is a file, not a folder"),
        ("f", "f/out", "dir", r"cannot write .*f/out: .*/f is a file, not a folder"),
        ("d/", "d", "file", r"cannot write .*/d: it is a folder, and a file is expected"),
        ("f", "f", "dir", r"cannot write .*/f: it is a file, and a folder is expected"),
    ],
)
def test_check_output_names_the_path_and_the_reason(
    tmp_path: Path, layout: str, target: str, kind: str, match: str
) -> None:
    if layout.endswith("/"):
        (tmp_path / layout).mkdir()
    else:
        _file(tmp_path / layout)
    with pytest.raises(OutputError, match=match):
        check_output(tmp_path / target, kind=kind)
    with pytest.raises(OutputError, match=match):  # the lock checks first
        with output_lock(tmp_path / target, kind=kind):
            pass


@pytest.mark.parametrize("code", [errno.EROFS, errno.EACCES, errno.ENOSPC])
def test_a_folder_refusing_new_files_is_found_by_the_probe(
    tmp_path: Path, monkeypatch, code: int
) -> None:
    real_open = os.open

    def refusing(path, *args, **kwargs):
        if ".lfe-probe." in os.fspath(path):
            raise OSError(code, os.strerror(code), os.fspath(path))
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(os, "open", refusing)
    with pytest.raises(OutputError, match=rf"cannot write .*map\.json: .* \({os.strerror(code)}\)"):
        check_output(tmp_path / "sub" / "map.json")
    with pytest.raises(OutputError, match=r"cannot write .*/ds: .*refuses new files"):
        check_output(tmp_path / "ds", kind="dir")
    monkeypatch.undo()
    assert check_output(tmp_path / "sub" / "map.json") == tmp_path / "sub" / "map.json"
    assert [p.name for p in (tmp_path / "sub").iterdir()] == []  # the probe leaves nothing


def test_a_folder_that_cannot_be_created_is_named(tmp_path: Path, monkeypatch) -> None:
    def denied(self, *args, **kwargs):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(self))

    monkeypatch.setattr(Path, "mkdir", denied)
    with pytest.raises(OutputError, match=r"cannot create the folder .*/new for .*/new/m\.json"):
        check_output(tmp_path / "new" / "m.json")


# -- failures during a write ----------------------------------------------------------------------


@pytest.mark.parametrize("where", ["write", "replace"])
def test_enospc_during_write_json_keeps_the_old_file_and_no_temporary(
    tmp_path: Path, monkeypatch, where: str
) -> None:
    path = write_json(tmp_path / "r.json", {"good": True})
    full = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def fail(*args, **kwargs):
        raise full

    if where == "write":
        monkeypatch.setattr(Path, "write_text", fail)
    else:
        monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError) as info:
        write_json(path, {"good": False})
    assert info.value is full
    monkeypatch.undo()
    assert json.loads(path.read_text()) == {"good": True}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_the_cli_turns_an_os_error_into_one_line(monkeypatch, capsys, tmp_path: Path) -> None:
    from lfe_tools.cli import build_states
    from lfe_tools.cli import lfe as cli

    @functools.wraps(build_states.build)  # the stand-in keeps the signature (and its defaults)
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp_path / "map.json"))

    monkeypatch.setattr(cli, "SUBCOMMANDS", ("build-states",))
    monkeypatch.setattr(build_states, "build", full)
    assert cli.main(["build-states", "--out", str(tmp_path / "map.json")]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"lfe build-states: error: cannot write {tmp_path / 'map.json'}: No space left on device\n"
    )


def test_build_states_under_a_file_fails_at_once_in_one_line(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    from lfe_tools.cli import lfe as cli
    from lfe_vision.states.builder import StateSpaceBuilder

    blocker = _file(tmp_path / "blocker")

    def no_trials(*args, **kwargs):
        raise AssertionError("the build started before the output was checked")

    monkeypatch.setattr(StateSpaceBuilder, "fit", no_trials)
    monkeypatch.setattr(cli, "SUBCOMMANDS", ("build-states",))
    assert cli.main(["build-states", "--out", str(blocker / "map.json")]) == 2
    assert f"{blocker} is a file, not a folder" in capsys.readouterr().err
    proc = _lfe(tmp_path, "build-states", "--out", str(blocker / "map.json"))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, err
    assert "Traceback" not in err
    assert err.count("\n") == 1 and err.startswith("lfe build-states: error: cannot write ")
    assert f"{blocker} is a file, not a folder" in err
    assert blocker.read_text() == "x"


# -- truncated checkpoints ------------------------------------------------------------------------


def _build_checkpoint(tmp_path: Path) -> tuple[Path, object]:
    from lfe_vision.states.builder import StateSpaceBuilder
    from lfe_vision.states.statemap import StateMap

    builder = StateSpaceBuilder()
    path = tmp_path / "map.partial.json"
    builder._save_checkpoint(path, StateMap(), [], 0, 0.0, False)
    npz = path.with_suffix(".npz")
    return npz, lambda: builder._resume(path)


def _q_checkpoint(tmp_path: Path) -> tuple[Path, object]:
    from lfe_vision.baselines.qlearning import QLearner

    path = tmp_path / "q.ckpt.npz"
    with open(path, "wb") as fh:
        np.savez(fh, q=np.zeros((4, 9)), meta=np.frombuffer(b"{}", dtype=np.uint8))
    learner = QLearner()
    return path, lambda: learner._load_checkpoint(path, None)


@pytest.mark.parametrize("make", [_build_checkpoint, _q_checkpoint], ids=["build", "qlearn"])
@pytest.mark.parametrize("keep", [0, 10, 0.5])
def test_a_truncated_checkpoint_is_the_loaders_error(tmp_path: Path, make, keep) -> None:
    npz, load = make(tmp_path)
    data = npz.read_bytes()
    npz.write_bytes(data[: int(keep * len(data)) if isinstance(keep, float) else keep])
    with pytest.raises(StateMapError, match=r"without --resume") as info:
        load()
    assert npz.name in str(info.value)


@pytest.mark.parametrize(
    ("argv", "target", "kind"),
    [
        (["bench", "sim", "--quick", "--repeats", "1", "--out", "{t}"], "bench.json", "file"),
        (["demo", "--out", "{t}"], "demo", "dir"),
        (
            ["dataset", "view", str(ROOT / "datasets/reference/reference_clean"), "--rrd", "{t}"],
            "view.rrd",
            "file",
        ),
    ],
    ids=["bench", "demo", "dataset-view"],
)
def test_every_other_writer_is_locked_too(tmp_path, capsys, monkeypatch, argv, target, kind):
    """``lfe bench --out``, ``lfe demo --out`` and ``lfe dataset view --rrd`` take the lock."""
    from lfe_tools.cli import lfe as cli

    path = tmp_path / target
    holder = _hold(tmp_path, path, "lfe holder", kind)
    try:
        monkeypatch.setattr(cli, "SUBCOMMANDS", (argv[0],))
        assert cli.main([a.format(t=path) for a in argv]) == 2
        # refused before any work: nothing but the holder's lock was written
        if kind == "dir":
            assert [p.name for p in path.iterdir()] == [DIR_LOCK]
        else:
            assert not path.exists()
    finally:
        holder.kill()
        holder.wait()
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"lfe {argv[0]}: error: ")
    assert f"{path} is being written by pid {holder.pid} (lfe holder)" in err
