"""``lfe dataset export``: COCO and LeRobot v3, read back by pycocotools and Hugging Face ``datasets``.

Truth is independent of the exporter: the source dataset through ``lfe_vision.dataset``'s
reader, the label images themselves for every mask and box, pycocotools' own evaluation, and the
LeRobot 0.4.4 layout constants (``lerobot/datasets/utils.py``) written out here by hand.
Needs the ``[export]`` extra (``make test-export``).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import tree_bytes

from lfe_vision.actions import Action
from lfe_vision.dataset import OUTCOME_NAMES, Dataset
from lfe_vision.features import FEATURE_NAMES

pytestmark = [
    pytest.mark.export,
    # pycocotools 2.0.11's decode calls np.array(copy=False) on NumPy 2: harmless here.
    pytest.mark.filterwarnings("ignore::DeprecationWarning:pycocotools"),
]

REF = Path(__file__).resolve().parent.parent / "datasets" / "reference" / "reference_clean"

# LeRobot 0.4.4, lerobot/datasets/utils.py and lerobot_dataset.py, copied by hand.
LEROBOT_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
LEROBOT_EPISODES_GLOB = "meta/episodes/*/*.parquet"
LEROBOT_DEFAULT_FEATURES = {
    "timestamp": "float32",
    "frame_index": "int64",
    "episode_index": "int64",
    "index": "int64",
    "task_index": "int64",
}


def _export(fmt: str, out: Path) -> dict:
    from lfe_tools.data.dataset_export import export

    return export(REF, fmt, out, progress=None)


@pytest.fixture(scope="module")
def source() -> Dataset:
    return Dataset.open(REF)


@pytest.fixture(scope="module")
def coco_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("coco") / "out"
    _export("coco", out)
    return out


@pytest.fixture(scope="module")
def lerobot_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("lerobot") / "out"
    _export("lerobot", out)
    return out


# --- COCO ------------------------------------------------------------------------------------
def test_coco_loads_and_images_are_the_source_frames(coco_dir, source):
    from pycocotools.coco import COCO

    coco = COCO(str(coco_dir / "annotations.json"))
    assert len(coco.imgs) == source.n_frames
    assert sorted(c["name"] for c in coco.cats.values()) == ["ball", "crossbar", "goal post"]
    for img in coco.imgs.values():
        assert {"id", "width", "height", "file_name"} <= set(img)
        assert (img["width"], img["height"]) == (512, 480)
        ep = source[img["episode"]]
        src = ep.path / "frames" / f"{img['frame']:06d}.png"
        assert (coco_dir / "images" / img["file_name"]).read_bytes() == src.read_bytes()


def test_coco_self_evaluation_gives_ap_one(coco_dir):
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    gt = COCO(str(coco_dir / "annotations.json"))
    dets = [
        {
            "image_id": a["image_id"],
            "category_id": a["category_id"],
            "bbox": a["bbox"],
            "segmentation": a["segmentation"],
            "score": 1.0,
        }
        for a in gt.dataset["annotations"]
    ]
    for iou_type in ("bbox", "segm"):
        ev = COCOeval(gt, gt.loadRes(dets), iou_type)
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
        assert ev.stats[0] == pytest.approx(1.0), iou_type  # AP @ IoU 0.50:0.95


def test_every_mask_and_box_is_the_segmentation(coco_dir, source):
    from pycocotools import mask as mask_api

    doc = json.loads((coco_dir / "annotations.json").read_text())
    images = {img["id"]: img for img in doc["images"]}
    names = {int(k): v for k, v in source.metadata["segmentation_labels"].items()}
    by_image: dict[int, list] = {}
    for a in doc["annotations"]:
        by_image.setdefault(a["image_id"], []).append(a)
        assert a["iscrowd"] == 0 and isinstance(a["segmentation"]["counts"], str)
    cut = 0
    for image_id, img in images.items():
        seg = source[img["episode"]].segmentation[img["frame"]]
        anns = by_image.get(image_id, [])
        present = {names[v] for v in np.unique(seg) if v != 0}
        assert sorted(a["lfe_label"] for a in anns) == sorted(present)  # absent: no annotation
        for a in anns:
            label = next(k for k, v in names.items() if v == a["lfe_label"])
            truth = seg == label
            rle = dict(a["segmentation"], counts=a["segmentation"]["counts"].encode())
            got = mask_api.decode(rle).astype(bool)
            assert np.array_equal(got, truth)
            assert a["area"] == int(truth.sum())
            rows, cols = np.nonzero(truth)
            box = [cols.min(), rows.min(), cols.max() - cols.min() + 1, rows.max() - rows.min() + 1]
            assert a["bbox"] == [int(v) for v in box]
            x, y, w, h = a["bbox"]
            cut += x == 0 or y == 0 or x + w == 512 or y + h == 480
    assert cut > 0  # objects cut by the border are there, described by their visible pixels


def test_coco_carries_actions_outcomes_and_features(coco_dir, source):
    doc = json.loads((coco_dir / "annotations.json").read_text())
    for img in doc["images"]:
        row = source[img["episode"]].steps()[img["frame"]]
        step = img["lfe_step"]
        assert step["action"] == row["action"] and step["outcome"] == row["outcome"]
        for name in FEATURE_NAMES:
            want = float(row[name])
            assert (step[name] is None) if np.isnan(want) else step[name] == want


def test_coco_export_is_deterministic(coco_dir, tmp_path):
    _export("coco", tmp_path / "again")
    assert tree_bytes(tmp_path / "again") == tree_bytes(coco_dir)


# --- LeRobot ---------------------------------------------------------------------------------
def test_lerobot_info_has_the_v3_layout(lerobot_dir, source):
    info = json.loads((lerobot_dir / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["fps"] == source.metadata["fps"]
    assert (info["total_episodes"], info["total_frames"]) == (len(source), source.n_frames)
    assert info["data_path"] == LEROBOT_DATA_PATH and info["chunks_size"] == 1000
    feats = info["features"]
    for name, dtype in LEROBOT_DEFAULT_FEATURES.items():
        assert feats[name] == {"dtype": dtype, "shape": [1], "names": None}
    assert feats["observation.state"]["shape"] == [9]
    assert feats["observation.state"]["names"][:5] == list(FEATURE_NAMES)
    assert feats["observation.images.front"]["dtype"] == "image"
    assert feats["observation.images.front"]["shape"] == [480, 512, 3]
    assert feats["action"] == {
        "dtype": "float32",
        "shape": [3],
        "names": ["action_id", "left_wheel", "right_wheel"],
    }
    for path in (
        "meta/stats.json",
        "meta/tasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
    ):
        assert (lerobot_dir / path).is_file()


def _hf_features(info: dict):
    """LeRobot 0.4.4's get_hf_features_from_features, for the shapes used here."""
    import datasets

    out = {}
    for key, ft in info["features"].items():
        if ft["dtype"] == "image":
            out[key] = datasets.Image()
        elif ft["shape"] == [1]:
            out[key] = datasets.Value(dtype=ft["dtype"])
        else:
            out[key] = datasets.Sequence(length=ft["shape"][0], feature=datasets.Value(ft["dtype"]))
    return datasets.Features(out)


def _load(root: Path, tmp_path: Path):
    import datasets

    info = json.loads((root / "meta" / "info.json").read_text())
    paths = sorted(str(p) for p in (root / "data").glob("*/*.parquet"))
    ds = datasets.Dataset.from_parquet(
        paths, features=_hf_features(info), cache_dir=str(tmp_path / "hf")
    )
    return info, ds


def test_lerobot_round_trip_through_hf_datasets(lerobot_dir, source, tmp_path):
    import datasets

    info, ds = _load(lerobot_dir, tmp_path)
    assert len(ds) == source.n_frames
    schema = pq.read_schema(sorted((lerobot_dir / "data").glob("*/*.parquet"))[0])
    assert datasets.Features.from_arrow_schema(schema) == _hf_features(info)
    raw = pq.read_table(lerobot_dir / "data" / "chunk-000" / "file-000.parquet")
    blobs = raw.column("observation.images.front").combine_chunks().field("bytes").to_pylist()
    states = np.array(ds["observation.state"], dtype=np.float32)
    actions = np.array(ds["action"], dtype=np.float32)
    row = 0
    for ep in source:
        steps = ep.steps()
        want = np.stack([steps[n] for n in info["features"]["observation.state"]["names"]], 1)
        n = len(ep)
        np.testing.assert_array_equal(states[row : row + n], want.astype(np.float32))
        assert np.array_equal(actions[row : row + n, 0], steps["action"])
        wheels = [Action(a).wheels if a >= 0 else (0.0, 0.0) for a in steps["action"]]
        assert np.array_equal(actions[row : row + n, 1:], np.array(wheels))
        assert ds["outcome"][row : row + n] == steps["outcome"].tolist()
        done = ds["next.done"][row : row + n]
        assert done == [False] * (n - 1) + [True]
        scored = OUTCOME_NAMES[int(steps["outcome"][-1])] == "scored"
        assert ds["next.reward"][row + n - 1] == float(scored)
        assert ds["frame_index"][row : row + n] == list(range(n))
        assert set(ds["episode_index"][row : row + n]) == {ep.index}
        for k in range(n):
            assert blobs[row + k] == (ep.path / "frames" / f"{k:06d}.png").read_bytes()
        row += n
    assert ds["index"] == list(range(source.n_frames))
    k = 57  # one sampled frame decoded by datasets (PIL) equals the source frame
    ep_i, frame = ds[k]["episode_index"], ds[k]["frame_index"]
    assert np.array_equal(np.asarray(ds[k]["observation.images.front"]), source[ep_i].frames[frame])


def test_lerobot_episodes_tasks_and_stats(lerobot_dir, source, tmp_path):
    import pandas as pd

    import datasets

    eps = datasets.Dataset.from_parquet(
        sorted(str(p) for p in lerobot_dir.glob(LEROBOT_EPISODES_GLOB)),
        cache_dir=str(tmp_path / "hf"),
    )
    assert eps["episode_index"] == list(range(len(source)))
    assert eps["length"] == [len(ep) for ep in source]
    assert eps["dataset_from_index"][1:] == eps["dataset_to_index"][:-1]
    assert eps["dataset_to_index"][-1] == source.n_frames
    assert eps["outcome"] == [ep.outcome for ep in source]
    tasks = pd.read_parquet(lerobot_dir / "meta" / "tasks.parquet")
    assert tasks.iloc[0].name == eps["tasks"][0][0] and int(tasks.iloc[0].task_index) == 0
    stats = json.loads((lerobot_dir / "meta" / "stats.json").read_text())
    _, ds = _load(lerobot_dir, tmp_path)
    for key in ("observation.state", "action", "timestamp", "next.reward"):
        x = np.array(ds[key], dtype=np.float64).reshape(len(ds), -1)
        got = stats[key]
        assert got["count"] == [len(ds)]
        np.testing.assert_allclose(got["min"], np.nanmin(x, 0), rtol=1e-6)
        np.testing.assert_allclose(got["max"], np.nanmax(x, 0), rtol=1e-6)
        np.testing.assert_allclose(got["mean"], np.nanmean(x, 0), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(got["std"], np.nanstd(x, 0), rtol=1e-5, atol=1e-9)
    img = stats["observation.images.front"]
    assert np.shape(img["mean"]) == (3, 1, 1) and 0 <= np.min(img["min"]) <= np.max(img["max"]) <= 1


def test_lerobot_export_is_deterministic(lerobot_dir, tmp_path):
    _export("lerobot", tmp_path / "again")
    assert tree_bytes(tmp_path / "again") == tree_bytes(lerobot_dir)


def test_lerobot_data_files_roll_over_and_still_read_whole(source, tmp_path):
    from lfe_vision.dataset.export_lerobot import export_lerobot

    out = tmp_path / "small_files"
    out.mkdir()
    counts = export_lerobot(source, out, data_file_size_mb=0.5)  # about one episode a file
    assert counts["data_files"] > 1
    _, ds = _load(out, tmp_path)
    assert ds["index"] == list(range(source.n_frames))


# --- refusals and interruptions ----------------------------------------------------------------
def test_an_interrupted_export_leaves_nothing_that_looks_whole(tmp_path, monkeypatch):
    from lfe_vision import progress

    calls = []

    def stop(self, n=1, note=""):
        calls.append(n)
        raise KeyboardInterrupt

    monkeypatch.setattr(progress.Steps, "advance", stop)
    for fmt in ("coco", "lerobot"):
        out = tmp_path / fmt
        with pytest.raises(KeyboardInterrupt):
            _export(fmt, out)
        assert not out.exists() and not (tmp_path / f"{fmt}.new").exists()
    assert len(calls) == 2  # each stopped after its first episode


def test_a_killed_exports_leftover_is_replaced(tmp_path, coco_dir):
    (tmp_path / "out.new" / "images").mkdir(parents=True)
    (tmp_path / "out.new" / "annotations.json").write_text("{}")  # a killed run's staging
    _export("coco", tmp_path / "out")
    assert not (tmp_path / "out.new").exists()
    assert tree_bytes(tmp_path / "out") == tree_bytes(coco_dir)


def test_a_damaged_source_is_refused_before_anything_is_written(tmp_path):
    import subprocess
    import sys

    src = tmp_path / "src"
    shutil.copytree(REF, src)
    frame = src / "episodes" / "ep_00001" / "frames" / "000007.png"
    data = bytearray(frame.read_bytes())
    data[100] ^= 0xFF
    frame.write_bytes(bytes(data))
    for fmt in ("coco", "lerobot"):
        out = tmp_path / f"out_{fmt}"
        res = subprocess.run(
            [
                sys.executable,
                "-m",
                "lfe_tools.cli.lfe",
                "dataset",
                "export",
                str(src),
                "--format",
                fmt,
                "--out",
                str(out),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert res.returncode == 2, res.stderr
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and "ep_00001/frames/000007.png" in lines[0], res.stderr
        assert "checksum" in lines[0]
        assert not out.exists() and not out.with_name(out.name + ".new").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["src"]


def test_an_existing_output_is_refused(tmp_path):
    from lfe_vision.errors import DatasetError

    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "keep.txt").write_text("mine")
    with pytest.raises(DatasetError, match="already exists"):
        _export("coco", tmp_path / "out")
    assert (tmp_path / "out" / "keep.txt").read_text() == "mine"


def test_the_bench_source_is_a_valid_dataset(tmp_path):
    from lfe_tools.benchmarks.bench_export import tiled_source
    from lfe_vision.dataset import verify_dataset

    src = tiled_source(tmp_path / "tiled", 5)
    report = verify_dataset(src)
    assert report.ok, report.problems
    ds = Dataset.open(src)
    assert len(ds) == 5 and ds.n_frames == 200
    assert set(ds[4].steps()["episode"]) == {4}
