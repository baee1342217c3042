"""``lfe dataset`` and ``lfe bench dataset`` end to end (through the real ``lfe`` entry point)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lfe_tools.cli import lfe as cli

RECIPE = {
    "name": "cli",
    "seed": 2,
    "episodes": 2,
    "frames": 4,
    "segmentation": True,
    "policy": {"kind": "repeat", "action": "FS"},
    "randomise": {"light": 0.1},
}


@pytest.fixture
def lfe(monkeypatch, capsys):
    """Run ``lfe ARGS...``; returns (exit status, stdout, stderr)."""
    monkeypatch.setattr(cli, "SUBCOMMANDS", ("dataset", "bench", "tune"))  # the ones under test

    def run(*args: str) -> tuple[int, str, str]:
        status = cli.main([str(a) for a in args])
        out, err = capsys.readouterr()
        return status, out, err

    return run


@pytest.fixture(scope="module")
def recipe_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("recipe") / "cli.json"
    path.write_text(json.dumps(RECIPE))
    return path


def test_make_verify_info_view(lfe, recipe_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    status, stdout, stderr = lfe(
        "dataset", "make", recipe_file, "--out", out, "--workers", "1", "--json"
    )
    assert status == 0, stderr
    made = json.loads(stdout)
    assert made["written"] == 2 and made["frames_written"] == 8
    assert "make: 2/2 episodes" in stderr  # progress

    status, stdout, _ = lfe("dataset", "verify", out)
    assert status == 0 and "OK; 2 episodes, 8 frames" in stdout

    status, stdout, _ = lfe("dataset", "info", out, "--json")
    info = json.loads(stdout)
    assert status == 0 and info["episodes"] == 2 and info["frames"] == 8
    assert info["actions"]["FS"] == 6 and sum(info["outcomes"].values()) == 2
    assert set(info["features"]) == {
        "ball_size",
        "ball_pos",
        "goal_size",
        "goal_pos",
        "goal_orient",
    }
    status, stdout, _ = lfe("dataset", "info", out)
    assert status == 0 and "ball_size" in stdout

    from lfe_vision.perception import PerceptionConfig

    config = PerceptionConfig().save(tmp_path / "perception.json")
    status, stdout, stderr = lfe("dataset", "replay", out, "--config", config, "--json")
    assert status == 0, stderr
    replay = json.loads(stdout)
    assert replay["frames"] == 8 and set(replay["errors"]) == set(info["features"])
    assert set(replay["visibility"]) >= {"ball", "goal", "both"}
    assert all(sum(v.values()) == 8 for v in replay["detections"].values())
    status, stdout, _ = lfe("dataset", "replay", out)
    assert status == 0 and "replay med/p95/max" in stdout and "ball: detected" in stdout

    rrd = tmp_path / "view.rrd"
    status, stdout, stderr = lfe("dataset", "view", out, "--rrd", rrd, "--episodes", "1")
    assert status == 0, stderr
    from rerun.chunk import RrdReader

    chunks = RrdReader(rrd).stream().to_chunks()
    entities = {c.entity_path for c in chunks}
    assert {
        "/ep_00001/camera",
        "/ep_00001/camera/segmentation",
        "/ep_00001/field/robot",
        "/ep_00001/field/ball",
        "/ep_00001/features/ball_size/truth",
    } <= entities
    assert any(e.endswith("/perceived") for e in entities)
    assert not any(e.startswith("/ep_00000") for e in entities)

    # Damage it: verify names the file and fails.
    (out / "episodes/ep_00000/segmentation/000001.png").unlink()
    status, stdout, _ = lfe("dataset", "verify", out, "--json")
    report = json.loads(stdout)
    assert status == 1 and not report["ok"]
    assert report["problems"] == ["episodes/ep_00000/segmentation/000001.png: missing"]
    status, _, stderr = lfe("dataset", "info", tmp_path / "nothing")
    assert status == 2 and "no such dataset folder" in stderr


def test_tune_takes_a_dataset(lfe, tmp_path: Path) -> None:
    reference = Path(__file__).resolve().parents[1] / "datasets" / "reference"
    out = tmp_path / "perception.json"
    status, stdout, stderr = lfe(
        "tune", "--dataset", reference / "reference_clean", "--frames", "30", "--out", out, "--json"
    )
    assert status == 0, stderr
    result = json.loads(stdout)
    assert result["frames"] == 30 and result["dataset"].endswith("reference_clean")
    assert set(result["after"]["errors"]) == {
        "ball_size",
        "ball_pos",
        "goal_size",
        "goal_pos",
        "goal_orient",
    }
    assert out.exists()
    status, _, stderr = lfe("tune", "--dataset", reference / "reference_noisy", "--out", out)
    assert status == 2 and "reference_noisy: has no segmentation track" in stderr


def test_recipe_errors_are_reported_before_rendering(lfe, tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'name = "x"\nseed = 1\nepisodes = 2\nframes = 3\n[policy]\nkind = "repeat"\naction = "ZZ"\n'
    )
    out = tmp_path / "never"
    status, _, stderr = lfe("dataset", "make", bad, "--out", out)
    assert status == 2
    assert "bad.toml: policy.action: unknown action 'ZZ'" in stderr
    assert not out.exists()


def test_bench_dataset_quick(lfe) -> None:
    status, stdout, stderr = lfe("bench", "dataset", "--quick", "--json")
    assert status == 0, stderr
    result = json.loads(stdout)
    assert result["target"] == "dataset" and result["workload"]["quick"]
    assert (
        result["one_worker_frames_per_second"] > 0 and result["all_workers_frames_per_second"] > 0
    )
    assert {r["workers"] for r in result["runs"]} == {1, result["workers_all"]}
    one, every = result["runs"]
    assert result["speedup"] == pytest.approx(
        every["frames_per_second"] / one["frames_per_second"], rel=1e-2
    )
