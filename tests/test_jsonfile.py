"""The shared JSON file helpers: atomic writes that never clobber good files, named errors."""

from __future__ import annotations

import math

import pytest

from lfe_vision.errors import StateMapError
from lfe_vision.jsonfile import read_json, write_json


def test_round_trip_creates_parents(tmp_path):
    path = write_json(tmp_path / "a" / "b.json", {"x": [1, 2.5, "s"]}, indent=1)
    assert read_json(path, what="thing", error=StateMapError) == {"x": [1, 2.5, "s"]}
    assert not list(path.parent.glob("*.tmp"))


def test_a_failed_write_keeps_the_old_file(tmp_path):
    path = write_json(tmp_path / "m.json", {"good": True})
    with pytest.raises(ValueError):
        write_json(path, {"bad": math.nan}, allow_nan=False)
    with pytest.raises(TypeError):
        write_json(path, {"bad": object()})
    assert read_json(path, what="thing", error=StateMapError) == {"good": True}


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (None, r"cannot read widget .*missing\.json: no such file"),
        (b"{truncated", r"widget .* is corrupted \(not JSON"),
        (b"\xff\xfe\x00garbage", r"widget .* is corrupted \(not JSON text"),
    ],
)
def test_read_errors_name_the_file_and_the_fault(tmp_path, content, match):
    path = tmp_path / "missing.json"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(StateMapError, match=match):
        read_json(path, what="widget", error=StateMapError)


def test_a_failing_npz_write_leaves_the_old_file_and_no_temporary(tmp_path):
    import numpy as np

    from lfe_vision.jsonfile import atomic_path, write_bytes_atomic

    path = write_bytes_atomic(tmp_path / "q.npz", b"old")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, a=np.arange(3))
            raise RuntimeError("boom")
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["q.npz"]


def test_two_temporary_names_differ(tmp_path):
    from lfe_vision.jsonfile import atomic_path

    target = tmp_path / "x.json"
    with atomic_path(target) as a, atomic_path(target) as b:
        assert a != b
        assert a.parent == b.parent == tmp_path
        assert a.name.endswith(".tmp") and b.name.endswith(".tmp")
        a.write_text("a")
        b.write_text("b")
    assert target.read_text() == "a"  # the outer block renames last
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json"]


# -- figures and Rerun recordings go through the same writer -------------------------------------
def test_write_figure_is_atomic(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lfe_vision.jsonfile import write_figure

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    path = write_figure(fig, tmp_path / "plot.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    before = path.read_bytes()

    class Broken:
        def savefig(self, fh, **kwargs):
            fh.write(b"half a png")
            raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space left"):
        write_figure(Broken(), path)
    assert path.read_bytes() == before and sorted(tmp_path.iterdir()) == [path]
    plt.close(fig)


def test_a_recording_is_whole_or_the_old_file_stays(tmp_path):
    import rerun as rr
    from rerun.chunk import RrdReader

    from lfe_vision.rrd import rrd_file

    path = tmp_path / "r.rrd"
    with rrd_file(path, "lfe_test", recording_id="one") as rec:
        for i in range(20):
            rec.set_time("step", sequence=i)
            rec.log("value", rr.Scalars(float(i)))
    paths = {c.entity_path for c in RrdReader(str(path)).stream().to_chunks()}
    assert "/value" in paths
    before = path.read_bytes()
    with pytest.raises(KeyboardInterrupt), rrd_file(path, "lfe_test", recording_id="two") as rec:
        rec.log("value", rr.Scalars(1.0))
        raise KeyboardInterrupt  # Ctrl-C half way: the old recording stays, no partial file
    assert path.read_bytes() == before and sorted(tmp_path.iterdir()) == [path]
