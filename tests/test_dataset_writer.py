"""Writing datasets: content, worker-count independence, atomic episodes, kill and resume."""

from __future__ import annotations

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
from conftest import group_gone, tree_bytes

from lfe_tools.data.dataset_writer import make_dataset
from lfe_tools.data.episode_render import STORED_DECIMALS, EpisodeRenderer, episode_seeds
from lfe_tools.data.recipe import Recipe
from lfe_vision.dataset import OUTCOME_NAMES, Dataset, verify_dataset
from lfe_vision.dataset.format import EPISODE_FILE, TMP_DIR, load_json, sha256_file
from lfe_vision.errors import DatasetError
from sim_render.appearance import Appearance, AppearanceApplier, add_pixel_noise
from sim_render.gl import mujoco
from sim_render.sim import Outcome

ROOT = Path(__file__).resolve().parents[1]


def small_recipe(**change) -> Recipe:
    values = {
        "name": "small",
        "seed": 11,
        "episodes": 3,
        "frames": 6,
        "segmentation": True,
        "policy": {"kind": "random", "hold": 2},
        "randomise": {"light": 0.2, "colour": 0.1, "noise_sigma": 1.0},
    }
    values.update(change)
    return Recipe.from_dict(values)


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("made") / "ds"
    result = make_dataset(small_recipe(), out, workers=1, progress=None)
    assert (result.written, result.skipped, result.frames_written) == (3, 0, 18)
    return out


def test_codes_match_the_simulator() -> None:
    assert {int(o): o.name.lower() for o in Outcome} == OUTCOME_NAMES


def test_written_dataset_verifies_and_reads_back(made: Path) -> None:
    report = verify_dataset(made)
    assert report.ok, report.problems
    assert (report.episodes, report.frames, report.files_checked) == (3, 18, 3 * (6 + 6 + 1))
    ds = Dataset.open(made)
    assert len(ds) == 3 and ds.n_frames == 18 and ds.seed == 11
    assert ds.recipe == small_recipe().to_dict()
    assert ds.camera["width"] == 512 and ds.camera["height"] == 480
    assert not (made / TMP_DIR).exists()
    for ep in ds:
        assert len(ep) == 6 and len(ep.frames) == 6
        assert (made / "episodes" / ep.name / EPISODE_FILE).exists()
        steps = ep.steps()
        assert steps["step"].tolist() == list(range(6))
        assert steps["action"][-1] == -1 and (steps["action"][:-1] >= 0).all()
        assert OUTCOME_NAMES[int(steps["outcome"][-1])] == ep.outcome


def test_frames_are_the_rendered_pixels_exactly(made: Path) -> None:
    """Re-simulate episode 1 by hand and compare every pixel and table value."""
    recipe = small_recipe()
    ep = Dataset.open(made)[1]
    with_noise = EpisodeRenderer(recipe)
    try:
        seeds = episode_seeds(recipe.seed, 1)
        look = Appearance(
            **{k: tuple(v) if isinstance(v, list) else v for k, v in ep.appearance.items()}
        )
        AppearanceApplier(with_noise.sim.model).apply(look)
        sim = with_noise.sim
        placement_seed = int(seeds["placement"].generate_state(1)[0])
        placement = with_noise.sampler.sample(1, seed=placement_seed)[0]
        assert placement.to_dict() == ep.placement
        sim.reset(placement, seed=int(seeds["execution"].generate_state(1)[0]))
        noise = np.random.default_rng(seeds["pixel_noise"])
        steps = ep.steps()
        view = mujoco.MjData(sim.model)
        for k in range(len(ep)):
            # The frame shows exactly the stored state: poses and camera recomputed from qpos.
            view.qpos[:] = sim.data.qpos
            mujoco.mj_kinematics(sim.model, view)
            mujoco.mj_camlight(sim.model, view)
            frame = add_pixel_noise(with_noise.renderer.render(view), look.noise_sigma, noise)
            assert np.array_equal(ep.frames[k], frame), k
            assert np.array_equal(ep.segmentation[k], with_noise.renderer.segmentation(view)), k
            # Float columns are stored rounded to STORED_DECIMALS (machine-independent bytes).
            assert steps["robot_x"][k] == round(float(sim.robot[0]), STORED_DECIMALS)
            assert steps["ball_vy"][k] == round(float(sim.ball_velocity[1]), STORED_DECIMALS)
            truth = sim.camera.compute(sim.robot, sim.ball).features(0)
            if truth.ball_visible:
                assert abs(steps["ball_pos"][k] - truth.ball_pos) <= 0.5e-6
            if k + 1 < len(ep):
                sim.step(int(steps["action"][k]))
    finally:
        with_noise.close()


def test_worker_count_does_not_change_a_byte(made: Path, tmp_path: Path) -> None:
    result = make_dataset(small_recipe(), tmp_path / "w2", workers=2, progress=None)
    assert result.workers == 2
    assert tree_bytes(tmp_path / "w2") == tree_bytes(made)


def test_refuses_to_overwrite_and_checks_the_recipe_on_resume(made: Path, tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="already holds a dataset; pass --resume"):
        make_dataset(small_recipe(), made, workers=1, progress=None)
    with pytest.raises(DatasetError, match=r"different recipe \(episodes: saved 3, now 4\)"):
        make_dataset(small_recipe(episodes=4), made, workers=1, resume=True, progress=None)
    meta = json.loads((made / "dataset.json").read_text())
    (tmp_path / "v9").mkdir()
    (tmp_path / "v9" / "dataset.json").write_text(json.dumps({**meta, "format_version": 9}))
    with pytest.raises(
        DatasetError,
        match=r"dataset\.json: dataset metadata to resume format "
        r"version 9 is not supported",
    ):
        make_dataset(small_recipe(), tmp_path / "v9", workers=1, resume=True, progress=None)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="is not empty and holds no dataset.json"):
        make_dataset(small_recipe(), tmp_path / "other", workers=1, progress=None)
    again = make_dataset(small_recipe(), made, workers=1, resume=True, progress=None)
    assert (again.written, again.skipped) == (0, 3)


def test_resume_rerenders_a_damaged_episode(made: Path, tmp_path: Path) -> None:
    import shutil

    out = tmp_path / "ds"
    shutil.copytree(made, out)
    frame = out / "episodes/ep_00002/frames/000003.png"
    frame.write_bytes(frame.read_bytes()[:100])
    shutil.rmtree(out / "episodes/ep_00000")
    lines: list[str] = []
    result = make_dataset(small_recipe(), out, workers=1, resume=True, progress=lines.append)
    assert (result.written, result.skipped) == (2, 1)
    assert any("ep_00002 is damaged; rendering it again" in line for line in lines)
    assert lines[-1].startswith("make: 3/3 episodes, ")  # the last line always comes
    assert tree_bytes(out) == tree_bytes(made)


SCRIPT = textwrap.dedent(
    """
    import sys
    from lfe_tools.cli import lfe as cli

    if __name__ == "__main__":
        cli.SUBCOMMANDS = ("dataset",)  # only ours: independent of the other subcommands
        sys.exit(cli.main(sys.argv[1:]))
    """
)


def _start_make(tmp_path: Path, recipe_file: Path, out: Path) -> subprocess.Popen:
    script = tmp_path / "lfe_main.py"
    script.write_text(SCRIPT)
    return subprocess.Popen(
        [
            sys.executable,
            str(script),
            "dataset",
            "make",
            str(recipe_file),
            "--out",
            str(out),
            "--workers",
            "2",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        cwd=ROOT,
    )


def _wait_for_episode(proc: subprocess.Popen, out: Path, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if (out / "episodes").is_dir() and any((out / "episodes").iterdir()):
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    raise AssertionError("no episode was written in time")


KILL_RECIPE = {
    "name": "killme",
    "seed": 3,
    "episodes": 8,
    "frames": 10,
    "segmentation": True,
    "policy": {"kind": "random", "hold": 3},
    "randomise": {"light": 0.2, "colour": 0.1},
}


@pytest.mark.slow
def test_killed_run_leaves_whole_episodes_and_resume_equals_an_uninterrupted_run(
    tmp_path: Path,
) -> None:
    import json

    recipe_file = tmp_path / "killme.json"
    recipe_file.write_text(json.dumps(KILL_RECIPE))
    out = tmp_path / "killed"
    proc = _start_make(tmp_path, recipe_file, out)
    _wait_for_episode(proc, out)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    # Only whole episodes are published; the metadata says incomplete.
    names = sorted(p.name for p in (out / "episodes").iterdir())
    assert 1 <= len(names) < 8, names
    for name in names:
        record = load_json(out / "episodes" / name / EPISODE_FILE)
        for rel, entry in record["files"].items():
            assert sha256_file(out / "episodes" / name / rel) == entry["sha256"]
    with pytest.raises(DatasetError, match=r"dataset.json: incomplete dataset.*--resume"):
        Dataset.open(out)
    assert any("incomplete" in str(p) for p in verify_dataset(out).problems)
    result = make_dataset(Recipe.from_dict(KILL_RECIPE), out, workers=1, resume=True, progress=None)
    assert result.skipped == len(names) and result.written == 8 - len(names)
    assert not (out / TMP_DIR).exists()
    assert verify_dataset(out).ok
    fresh = tmp_path / "fresh"
    make_dataset(Recipe.from_dict(KILL_RECIPE), fresh, workers=1, progress=None)
    assert tree_bytes(out) == tree_bytes(fresh)


@pytest.mark.slow
def test_ctrl_c_stops_the_workers_and_says_how_to_resume(tmp_path: Path) -> None:
    import json

    recipe_file = tmp_path / "killme.json"
    recipe_file.write_text(json.dumps(KILL_RECIPE))
    out = tmp_path / "interrupted"
    proc = _start_make(tmp_path, recipe_file, out)
    _wait_for_episode(proc, out)
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "--resume" in err
    assert group_gone(proc.pid)  # no worker outlived the run: nothing can publish later
    names = sorted(p.name for p in (out / "episodes").iterdir())
    for name in names:
        assert (out / "episodes" / name / EPISODE_FILE).exists()
    assert not load_json(out / "dataset.json")["complete"]


def test_state_map_policy_drives_from_the_frames(tmp_path: Path) -> None:
    """A recipe can drive with a saved state map: the controller acts on the rendered frames."""
    import numpy as np

    from lfe_vision.actions import Action
    from lfe_vision.dataset import Dataset
    from lfe_vision.states.statemap import State, StateMap
    from lfe_vision.states.transform import transform

    # One huge level-1 state whose action is "spin left": wherever ball and goal are in view.
    centre = transform(np.array([[80.0, 0.0, 60.0, 0.0, 0.0]]))[0]
    smap = StateMap([State(centre, np.eye(5) * 100.0, int(Action.BF), 1, 7.0)])
    path = smap.save(tmp_path / "spin.json")
    recipe = small_recipe(
        episodes=1,
        frames=8,
        segmentation=False,
        policy={"kind": "state_map", "path": str(path)},
        randomise={"light": 0.0, "colour": 0.0, "noise_sigma": 0.0},
    )
    make_dataset(recipe, tmp_path / "ds", workers=1, progress=None)
    steps = Dataset.open(tmp_path / "ds")[0].steps()
    seen = steps["ball_visible"] & steps["goal_visible"]
    assert seen[0]  # visible placements
    actions = steps["action"][:-1]
    assert (actions[seen[:-1]] == int(Action.BF)).all()
