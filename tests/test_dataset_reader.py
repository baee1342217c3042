"""Reading datasets and detecting damage: every problem named, other episodes readable."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from lfe_tools.data.dataset_writer import make_dataset
from lfe_tools.data.recipe import Recipe
from lfe_vision.dataset import STEP_COLUMN_NAMES, STEP_DTYPE, Dataset, verify_dataset
from lfe_vision.dataset.format import (
    decode_png,
    encode_frame,
    encode_labels,
    file_problem,
    sha256_bytes,
    sha256_file,
)
from lfe_vision.errors import DatasetError
from lfe_vision.features import Features


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("pristine") / "ds"
    recipe = Recipe.from_dict(
        {
            "name": "r",
            "seed": 4,
            "episodes": 3,
            "frames": 5,
            "segmentation": True,
            "policy": {"kind": "random", "hold": 2},
            "randomise": {"light": 0.2, "colour": 0.1},
        }
    )
    make_dataset(recipe, out, workers=1, progress=None)
    return out


@pytest.fixture
def ds_dir(pristine: Path, tmp_path: Path) -> Path:
    out = tmp_path / "ds"
    shutil.copytree(pristine, out)
    return out


def problems(path: Path) -> list[str]:
    return [str(p) for p in verify_dataset(path).problems]


def test_png_round_trip_is_exact() -> None:
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (480, 512, 3), dtype=np.uint8)
    labels = rng.integers(0, 5, (480, 512), dtype=np.uint8)
    data = encode_frame(frame)
    assert data == encode_frame(frame.copy())  # deterministic
    assert np.array_equal(decode_png(data, "f.png", labels=False, shape=(480, 512)), frame)
    assert np.array_equal(
        decode_png(encode_labels(labels), "s.png", labels=True, shape=(480, 512)), labels
    )
    with pytest.raises(
        DatasetError, match=r"f.png: expected a uint8 image of shape \(240, 512, 3\)"
    ):
        decode_png(data, "f.png", labels=False, shape=(240, 512))
    with pytest.raises(DatasetError, match="expected a uint8 RGB frame"):
        encode_frame(frame.astype(np.float32))


def test_reader_api(pristine: Path) -> None:
    ds = Dataset.open(pristine)
    ep = ds[2]
    assert repr(ds).startswith("Dataset(") and ep.index == 2 and ep.name == "ep_00002"
    assert ds.episodes[2] is ep and [e.index for e in ds] == [0, 1, 2]
    assert ep.frames[-1].shape == (480, 512, 3) and ep.frames[-1].dtype == np.uint8
    assert np.array_equal(ep.frame(4), ep.frames[4])
    assert len(ep.frames[1:3]) == 2 and len(list(ep.frames)) == 5
    with pytest.raises(IndexError):
        ep.frames[5]
    assert ep.has_segmentation and ep.segmentation[0].shape == (480, 512)
    steps = ep.steps()
    assert steps.dtype == STEP_DTYPE and len(steps) == 5
    table = ep.table()
    assert isinstance(table, pa.Table) and table.schema.names == list(STEP_COLUMN_NAMES)
    assert ds.table().num_rows == 15 and len(ds.steps()) == 15
    assert ep.ground_truth().shape == (5, 5)
    f = ep.features(0)
    assert isinstance(f, Features) and f.ball_visible == bool(steps["ball_visible"][0])
    assert ds.scene_config["ball_radius"] > 0 and ep.placement.keys() >= {"robot_x", "ball_y"}


def test_truncated_frame_is_named_and_other_frames_and_episodes_stay_readable(ds_dir: Path) -> None:
    bad = ds_dir / "episodes/ep_00001/frames/000002.png"
    bad.write_bytes(bad.read_bytes()[: len(bad.read_bytes()) // 2])
    found = problems(ds_dir)
    assert len(found) == 1 and found[0].startswith("episodes/ep_00001/frames/000002.png: ")
    assert "truncated" in found[0] and "not a readable PNG" in found[0]
    ds = Dataset.open(ds_dir)
    with pytest.raises(DatasetError, match=r"ep_00001/frames/000002.png: \d+ bytes, expected"):
        ds[1].frames[2]
    ds[1].frames[1], ds[1].steps(), ds[0].frames[2], ds[2].frames[2]  # noqa: B018 - all readable
    unchecked = Dataset.open(ds_dir, check=False)
    with pytest.raises(DatasetError, match=r"000002.png: not a readable PNG"):
        unchecked[1].frames[2]


def test_flipped_bytes_in_a_frame_are_a_checksum_mismatch(ds_dir: Path) -> None:
    bad = ds_dir / "episodes/ep_00000/segmentation/000003.png"
    data = bytearray(bad.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad.write_bytes(bytes(data))
    found = problems(ds_dir)
    assert found and all(p.startswith("episodes/ep_00000/segmentation/000003.png") for p in found)
    assert "checksum mismatch" in found[0]
    with pytest.raises(DatasetError, match=r"segmentation/000003.png: checksum mismatch"):
        Dataset.open(ds_dir)[0].segmentation[3]


def test_corrupted_table_is_named(ds_dir: Path) -> None:
    bad = ds_dir / "episodes/ep_00002/steps.parquet"
    data = bytearray(bad.read_bytes())
    for i in range(40, 60):
        data[i] ^= 0x5A
    bad.write_bytes(bytes(data))
    found = problems(ds_dir)
    assert len(found) == 1 and found[0].startswith(
        "episodes/ep_00002/steps.parquet: checksum mismatch"
    )
    ds = Dataset.open(ds_dir)
    with pytest.raises(DatasetError, match=r"ep_00002/steps.parquet: checksum mismatch"):
        ds[2].steps()
    assert len(ds[1].steps()) == 5


def test_table_with_a_wrong_column_is_named_even_with_a_matching_checksum(ds_dir: Path) -> None:
    path = ds_dir / "episodes/ep_00001/steps.parquet"
    table = pq.read_table(path).drop_columns(["ball_vz"])
    pq.write_table(table, path)
    # Make the checksums agree so that only the schema check can catch it.
    for meta_path in (ds_dir / "dataset.json", ds_dir / "episodes/ep_00001/episode.json"):
        meta = json.loads(meta_path.read_text())
        rec = meta["episodes"][1] if "episodes" in meta else meta
        rec["files"]["steps.parquet"] = {"sha256": sha256_file(path), "bytes": path.stat().st_size}
        meta_path.write_text(json.dumps(meta))
    found = problems(ds_dir)
    assert found == ["episodes/ep_00001/steps.parquet: missing column(s) ['ball_vz']"]
    with pytest.raises(DatasetError, match=r"steps.parquet: missing column\(s\) \['ball_vz'\]"):
        Dataset.open(ds_dir)[1].table()


def test_missing_file_is_named(ds_dir: Path) -> None:
    (ds_dir / "episodes/ep_00000/frames/000004.png").unlink()
    assert problems(ds_dir) == ["episodes/ep_00000/frames/000004.png: missing"]
    with pytest.raises(DatasetError, match=r"ep_00000/frames/000004.png: missing"):
        Dataset.open(ds_dir)[0].frames[4]
    shutil.rmtree(ds_dir / "episodes/ep_00001")
    assert "episodes/ep_00001: missing episode folder" in problems(ds_dir)
    assert Dataset.open(ds_dir)[2].frames[0].shape == (480, 512, 3)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            lambda m: m.update(format_version=2),
            r"metadata file format version 2 is not supported; this version reads 1",
        ),
        (lambda m: m.update(format="other"), r"not a lfe-dataset metadata file: format .other."),
        (lambda m: m.pop("camera"), r"missing key 'camera'"),
        (lambda m: m.update(complete=False), r"incomplete dataset"),
        (lambda m: m["episodes"][1].update(n_frames=6), r"episodes\[1\]: no checksum recorded for"),
    ],
)
def test_bad_metadata_is_named(ds_dir: Path, edit, match: str) -> None:
    path = ds_dir / "dataset.json"
    meta = json.loads(path.read_text())
    edit(meta)
    path.write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=r"dataset.json: .*" + match):
        Dataset.open(ds_dir)
    found = problems(ds_dir)
    assert any(
        p.startswith("dataset.json: ") and __import__("re").search(match, p) for p in found
    ), found


def test_unreadable_metadata(ds_dir: Path) -> None:
    (ds_dir / "dataset.json").write_text("{not json")
    with pytest.raises(
        DatasetError, match=r"dataset metadata .*dataset.json is corrupted \(not JSON"
    ):
        Dataset.open(ds_dir)
    assert problems(ds_dir) == [
        "dataset.json: dataset metadata is corrupted (not JSON: "
        "Expecting property name enclosed in double quotes: line 1 column 2 (char 1))"
    ]
    (ds_dir / "dataset.json").unlink()
    with pytest.raises(DatasetError, match=r"cannot read dataset metadata .*dataset.json: no such"):
        Dataset.open(ds_dir)
    assert problems(ds_dir) == ["dataset.json: cannot read dataset metadata: no such file"]
    with pytest.raises(DatasetError, match=r"no such dataset folder"):
        Dataset.open(ds_dir / "nope")


def test_file_problem_checks_bytes_or_a_path(tmp_path: Path) -> None:
    data = b"episode bytes"
    entry = {"bytes": len(data), "sha256": sha256_bytes(data)}
    path = tmp_path / "f.bin"
    path.write_bytes(data)
    assert file_problem(data, entry) is None and file_problem(path, entry) is None
    assert (
        file_problem(data[:-1], entry)
        == f"{len(data) - 1} bytes, expected {len(data)} (truncated?)"
    )
    flipped = b"E" + data[1:]
    assert file_problem(flipped, entry) == "checksum mismatch (corrupted)"
    path.write_bytes(flipped)
    assert file_problem(path, entry) == "checksum mismatch (corrupted)"
    assert file_problem(tmp_path / "nope", entry) == "missing"
    assert file_problem(tmp_path, entry) == "not a file"


def test_unreadable_episode_record(ds_dir: Path) -> None:
    (ds_dir / "episodes/ep_00001/episode.json").write_text("")
    assert problems(ds_dir) == [
        "episodes/ep_00001/episode.json: episode record is corrupted "
        "(not JSON: Expecting value: line 1 column 1 (char 0))"
    ]


def test_every_problem_is_reported_at_once(ds_dir: Path) -> None:
    frame = ds_dir / "episodes/ep_00000/frames/000001.png"
    frame.write_bytes(frame.read_bytes()[:50])
    (ds_dir / "episodes/ep_00002/steps.parquet").unlink()
    (ds_dir / "episodes/ep_00001/frames/extra.png").write_bytes(b"x")
    ep_json = ds_dir / "episodes/ep_00001/episode.json"
    rec = json.loads(ep_json.read_text())
    rec["outcome"] = "scored"
    ep_json.write_text(json.dumps(rec))
    (ds_dir / "episodes/ep_00009").mkdir()
    (ds_dir / ".tmp").mkdir()
    found = problems(ds_dir)
    expected = [
        "episodes/ep_00000/frames/000001.png:",
        "episodes/ep_00001/episode.json: differs from the episode's record",
        "episodes/ep_00001/frames/extra.png: not part of the episode",
        "episodes/ep_00002/steps.parquet: missing",
        "episodes/ep_00009: not an episode of this dataset",
        ".tmp: leftover of an interrupted make",
    ]
    assert len(found) == len(expected), found
    for want in expected:
        assert any(p.startswith(want) for p in found), (want, found)


def test_reader_never_imports_sim_render() -> None:
    import subprocess
    import sys

    code = (
        "import sys, lfe_vision.dataset, lfe_vision.dataset.view, lfe_vision.dataset.replay\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'sim_render')\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_load_arrays(pristine: Path) -> None:
    from lfe_vision.dataset import load_arrays

    ds = Dataset.open(pristine)
    every = load_arrays(ds, segmentation=True)
    assert every.frames.shape == (15, 480, 512, 3) and every.segmentation.shape == (15, 480, 512)
    assert every.index[:6].tolist() == [[0, 0], [0, 1], [0, 2], [0, 3], [0, 4], [1, 0]]
    assert np.array_equal(every.frames[7], ds[1].frames[2])
    assert np.array_equal(every.truth[5:10], ds[1].ground_truth(), equal_nan=True)
    assert every.ball_visible.tolist() == ds.steps()["ball_visible"].tolist()
    some = load_arrays(ds, frames=4)
    assert some.segmentation is None and len(some) == 4
    assert some.index.tolist() == [[0, 0], [1, 0], [1, 4], [2, 4]]  # rows 0, 5, 9, 14
    with pytest.raises(DatasetError, match="frames must be >= 1"):
        load_arrays(ds, frames=0)


#: Runs dataset actions in a fresh process and prints its thread count before and after. The
#: threads already there (OpenBLAS's) and Arrow's jemalloc background thread wait on a condition
#: variable and never touch Python; an Arrow thread-pool worker could still drop the last
#: reference to a Python buffer while the interpreter finalised (exit 134).
_THREADS = (
    "import os, sys\n"
    "import cv2, scipy.linalg, pyarrow.parquet\n"
    "from lfe_tools.cli.lfe import main\n"
    "def threads():\n"
    "    names = [open(f'/proc/self/task/{t}/comm').read().strip()\n"
    "             for t in os.listdir('/proc/self/task')]\n"
    "    return sorted(n for n in names if n != 'jemalloc_bg_thd')\n"
    "before = threads()\n"
    "for action in sys.argv[2:]:\n"
    "    main(['dataset', action, sys.argv[1]])\n"
    "print('THREADS', len(before), len(threads()))\n"
)


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux's /proc")
def test_reading_a_dataset_starts_no_arrow_pool_thread():
    """Step tables are read on the calling thread: no pool thread is left to race at exit.

    ``pq.read_table`` started Arrow's CPU and IO pools (2 threads more after the reads, measured
    on the old reader); ``read_steps_table`` reads single-threaded, so the threads after the
    commands are the threads before (docs/reliability.md, "Exit status tells the truth").
    """
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    dataset = root / "datasets" / "reference" / "reference_clean"
    res = subprocess.run(
        [sys.executable, "-c", _THREADS, str(dataset), "verify", "info"],
        capture_output=True,
        text=True,
        cwd=root,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    line = next(ln for ln in res.stdout.splitlines() if ln.startswith("THREADS"))
    _, before, after = line.split()
    assert before == after, line
