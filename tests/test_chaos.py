"""Chaos on the long pipeline: SIGKILL ``lfe reproduce`` at random moments, resume, same table.

``make test-chaos`` (marker ``chaos``; minutes, so not in ``make test``). A tiny Table 1 is run
once without interruption; a second run into another folder is killed with SIGKILL
``KILLS`` times, each a random delay after it (re)started, and started again with the same
command after each kill, then left to finish. Its ``table1.json`` must equal the
uninterrupted one's apart from provenance and wall times. After a SIGKILL nothing runs in
the killed process, so this checks what is on disk: every checkpoint and cached row whole,
the stale lock taken over (with its message), the rendering worker gone with its parent.
The delays are drawn afresh and named in any failure.
"""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_interrupts import stable  # tests/ is on sys.path (pytest's prepend import mode)

pytestmark = pytest.mark.chaos
LFE = str(Path(sys.executable).parent / "lfe")
KILLS = 5
ARGV = ["reproduce", "--out", "t1", "--scale", "tiny", "--no-peers", "--workers", "1"]


def test_sigkilled_reproduce_resumes_to_the_uninterrupted_table(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    t0 = time.perf_counter()
    res = subprocess.run([LFE, *ARGV], capture_output=True, text=True, cwd=a)
    assert res.returncode == 0, res.stderr[-3000:]
    whole = time.perf_counter() - t0
    # Kills spread over less than one run's length (each restart redoes its unsaved work), so
    # every one lands before the run ends; each restart gets somewhere first.
    delays = [random.uniform(0.2, 0.8) * whole / KILLS + 3.0 for _ in range(KILLS)]
    log = []
    lock = b / "t1" / ".lfe.lock"
    for k, delay in enumerate(delays):
        stale = lock.exists()  # the killed run had taken its lock
        proc = subprocess.Popen(
            [LFE, *ARGV], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=b
        )
        try:
            proc.wait(timeout=delay)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
        out, err = proc.communicate()
        log.append(f"kill {k + 1} after {delay:.1f} s: exit {proc.returncode}")
        assert proc.returncode == -signal.SIGKILL, f"not killed: {log}\n{err[-2000:]}"
        if stale:  # the killed run's lock was left behind, and this run said it took it over
            assert "removed the stale lock" in err, f"{log}\n{err[-2000:]}"
    final = subprocess.run([LFE, *ARGV], capture_output=True, text=True, cwd=b)
    assert final.returncode == 0, f"{log}\n{final.stderr[-3000:]}"
    assert not lock.exists()
    a_doc, b_doc = (json.loads((d / "t1" / "table1.json").read_text()) for d in (a, b))
    assert stable(a_doc) == stable(b_doc), f"{log}"


DISK_RECIPE = {
    "name": "full",
    "seed": 9,
    "episodes": 4,
    "frames": 10,
    "segmentation": True,
    "policy": {"kind": "random", "hold": 2},
    "randomise": {"light": 0.2, "colour": 0.1},
}


@pytest.fixture
def small_disk(tmp_path: Path):
    """A tmpfs at ``tmp_path/disk`` (root only), and a function setting its size in bytes."""
    import os

    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    res = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=160k", "tmpfs", str(disk)],
        capture_output=True,
        text=True,
    )
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {res.stderr.strip()}")

    def resize(size: int) -> None:
        subprocess.run(["mount", "-o", f"remount,size={size}", str(disk)], check=True)

    try:
        yield disk, resize
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def test_a_full_disk_mid_run_is_one_line_and_resume_completes(tmp_path: Path, small_disk) -> None:
    """``lfe dataset make`` onto a disk that fills up halfway, then ``--resume`` after freeing."""
    disk, resize = small_disk
    recipe = tmp_path / "full.json"
    recipe.write_text(json.dumps(DISK_RECIPE))
    make = [LFE, "dataset", "make", str(recipe), "--workers", "1", "--quiet"]
    ref = subprocess.run([*make, "--out", str(tmp_path / "ref")], capture_output=True, text=True)
    assert ref.returncode == 0, ref.stderr[-2000:]
    size = sum(p.stat().st_size for p in (tmp_path / "ref").rglob("*") if p.is_file())
    resize(size // 2)  # the disk fills about halfway through the run
    out = disk / "ds"
    res = subprocess.run([*make, "--out", str(out)], capture_output=True, text=True)
    assert res.returncode == 2, res.stderr[-2000:]
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "No space left on device" in res.stderr, res.stderr
    # Nothing that looks whole: the dataset is not complete, and says so.
    verify = subprocess.run([LFE, "dataset", "verify", str(out)], capture_output=True, text=True)
    assert verify.returncode != 0, verify.stdout
    resize(4 * size)  # space freed
    again = subprocess.run([*make, "--out", str(out), "--resume"], capture_output=True, text=True)
    assert again.returncode == 0, again.stderr[-2000:]
    verify = subprocess.run([LFE, "dataset", "verify", str(out)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    # The resumed dataset is the one written on a roomy disk, file for file.
    for rel in sorted(p.relative_to(tmp_path / "ref") for p in (tmp_path / "ref").rglob("*")):
        if (tmp_path / "ref" / rel).is_file() and rel.name != "dataset.json":
            assert (out / rel).read_bytes() == (tmp_path / "ref" / rel).read_bytes(), rel
