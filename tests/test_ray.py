"""The ray execution backend: same bytes as local, worker deaths retried, failures named, resume;
rendered evaluation episodes (``run_episodes``, ``lfe replay --backend ray``) the same as local.

Every test here needs the ``[ray]`` extra and is marked ``ray`` (``make test-ray``; ``make test``
leaves them out). They share one local Ray instance with 2 CPUs bound to loopback; ``make
test-ray`` runs them in a network namespace with only loopback when it can (root, ``unshare``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from lfe_vision.actions import Action
from lfe_vision.dataset import verify_dataset
from lfe_vision.dataset.format import TMP_DIR
from lfe_vision.errors import ConfigError
from lfe_vision.states.statemap import State, StateMap
from sim_render import PlacementSampler, SceneConfig
from sim_render.harness import episodes
from sim_render.harness.dataset_writer import make_dataset
from sim_render.harness.episodes import EpisodeSpec, run_episodes
from sim_render.harness.execution import FAULT_ENV, Backend, JobError, make_backend, run_jobs
from sim_render.harness.recipe import Recipe

pytestmark = pytest.mark.ray

ROOT = Path(__file__).resolve().parents[1]
RECIPE = {
    "name": "small-ray",
    "seed": 17,
    "episodes": 4,
    "frames": 6,
    "segmentation": True,
    "policy": {"kind": "random", "hold": 2},
    "randomise": {"light": 0.2, "colour": 0.1, "noise_sigma": 1.0},
}


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="session")
def cluster(tmp_path_factory):
    """One local Ray instance (2 CPUs, loopback, no dashboard) for every test here."""
    try:
        import ray
    except ImportError as exc:  # fail, never skip: the backend is part of the project
        pytest.fail(f"the [ray] extra is missing ({exc}); pip install -e '.[test,ray]'")
    # This module's job functions travel by value (Ray's workers cannot import test modules).
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    faults = tmp_path_factory.mktemp("faults")
    os.environ[FAULT_ENV] = str(faults)  # before ray.init: the workers inherit it
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    try:
        yield SimpleNamespace(ray=ray, faults=faults, address=ray.get_runtime_context().gcs_address)
    finally:
        ray.shutdown()
        os.environ.pop(FAULT_ENV, None)


@pytest.fixture(scope="module")
def local_made(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local") / "ds"
    make_dataset(Recipe.from_dict(RECIPE), out, workers=1, progress=None)
    return out


def _square(x: int) -> int:
    return x * x


def _fails_on_three(x: int) -> int:
    if x == 3:
        raise ValueError("three is not allowed")
    return x


def test_run_jobs_gives_the_same_results_on_both_backends(cluster) -> None:
    seen: list[int] = []
    ray_results = run_jobs(_square, list(range(7)), backend=Backend("ray", workers=2))
    local_results = run_jobs(_square, list(range(7)), backend=Backend("local", workers=2))
    assert ray_results == local_results == [x * x for x in range(7)]
    run_jobs(_square, [1, 2], backend=Backend("ray"), on_result=lambda i, r: seen.append(r))
    assert sorted(seen) == [1, 4]
    for name in ("ray", "local"):
        with pytest.raises(JobError, match=r"job 3: ValueError: three is not allowed"):
            run_jobs(_fails_on_three, list(range(5)), backend=Backend(name, workers=2))


def test_ray_dataset_is_byte_identical_to_local(cluster, local_made: Path, tmp_path: Path) -> None:
    out = tmp_path / "ray"
    result = make_dataset(
        Recipe.from_dict(RECIPE), out, backend=Backend("ray", workers=2), progress=None
    )
    assert (result.written, result.frames_written) == (4, 24)
    assert tree_bytes(out) == tree_bytes(local_made)
    assert verify_dataset(out).ok


def test_a_worker_that_dies_is_retried_and_the_dataset_verifies(
    cluster, local_made: Path, tmp_path: Path
) -> None:
    marker = cluster.faults / "ep_00001"
    marker.write_text("die once")
    out = tmp_path / "ray"
    result = make_dataset(
        Recipe.from_dict(RECIPE), out, backend=Backend("ray", workers=2), progress=None
    )
    assert not marker.exists()  # the job ran, killed its worker, and was run again
    assert result.written == 4
    code = subprocess.run(
        [sys.executable, "-m", "lfe_vision.tools.cli", "dataset", "verify", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert code.returncode == 0, code.stdout + code.stderr
    assert tree_bytes(out) == tree_bytes(local_made)


def test_a_failing_job_is_named_finished_episodes_stay_and_resume_finishes(
    cluster, local_made: Path, tmp_path: Path
) -> None:
    marker = cluster.faults / "ep_00003"
    marker.write_text("die, no retries")
    out = tmp_path / "ray"
    recipe = Recipe.from_dict(RECIPE)
    with pytest.raises(
        JobError, match=r"ep_00003: its Ray worker failed after 0 retries.*--resume"
    ):
        make_dataset(recipe, out, backend=Backend("ray", workers=1, retries=0), progress=None)
    published = sorted(p.name for p in (out / "episodes").iterdir())
    assert published == ["ep_00000", "ep_00001", "ep_00002"]  # one in flight: in order
    again = make_dataset(recipe, out, backend=Backend("ray", workers=2), resume=True, progress=None)
    assert (again.written, again.skipped) == (1, 3)
    assert tree_bytes(out) == tree_bytes(local_made)


KILL_RECIPE = dict(RECIPE, name="killme-ray", episodes=8, frames=10)


def test_interrupted_ray_run_resumed_equals_an_uninterrupted_one(cluster, tmp_path: Path) -> None:
    """A driver joining the running instance (--address) is killed; --resume finishes it."""
    recipe_file = tmp_path / "killme.json"
    recipe_file.write_text(json.dumps(KILL_RECIPE))
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "lfe_vision.tools.cli", "dataset", "make", str(recipe_file)]
    cmd += ["--out", str(out), "--backend", "ray", "--address", cluster.address, "--quiet"]
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 180
    while not ((out / "episodes").is_dir() and any((out / "episodes").iterdir())):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no episode was written in time"
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    names = sorted(p.name for p in (out / "episodes").iterdir())
    assert 1 <= len(names) < 8, names
    assert not verify_dataset(out).ok  # incomplete
    recipe = Recipe.from_dict(KILL_RECIPE)
    result = make_dataset(recipe, out, backend=Backend("ray"), resume=True, progress=None)
    assert result.skipped == len(names) and result.written + result.skipped == 8
    assert not (out / TMP_DIR).exists() and verify_dataset(out).ok
    fresh = tmp_path / "fresh"
    make_dataset(recipe, fresh, workers=2, progress=None)
    assert tree_bytes(out) == tree_bytes(fresh)


def tiny_map() -> StateMap:
    """A forward state (ball and goal ahead) and a turn state; the map's defaults do the rest."""
    return StateMap(
        [
            State(np.array([5.0, 0, 4.5, 0, 0]), np.eye(5) * 0.3, int(Action.FF), 1, 7.0),
            State(np.array([4.0, 0.3, 4.0, 0, 0]), np.eye(5) * 0.3, int(Action.FS), 2, 7.0),
        ]
    )


def test_make_backend_from_command_options() -> None:
    assert make_backend("ray", "127.0.0.1:6379", 3) == Backend("ray", 3, "127.0.0.1:6379")
    assert make_backend(None, None, None) == Backend("local")
    with pytest.raises(ConfigError, match="--address needs --backend ray"):
        make_backend("local", "127.0.0.1:6379", None)


def test_rendered_episodes_are_the_same_on_ray_and_local(cluster, monkeypatch) -> None:
    """4 short episodes in 2 jobs: the same outcomes, steps and everything else on both."""
    monkeypatch.setattr(episodes, "CHUNK", 2)  # two jobs (chunks are made in the driver)
    cfg = SceneConfig(max_steps=30)
    places = PlacementSampler(cfg, "visible").sample(4, seed=12)
    spec = EpisodeSpec(cfg, tiny_map().to_dict())
    seen: list[tuple[int, int]] = []
    on_ray = run_episodes(
        spec,
        places,
        seed=1,
        backend=Backend("ray", workers=2),
        progress=lambda done, total: seen.append((done, total)),
    )
    local = run_episodes(spec, places, seed=1, backend=Backend("local", workers=2))
    assert seen == [(2, 4), (4, 4)]
    detail = on_ray.pop("episodes_detail")
    assert [d["index"] for d in detail] == [0, 1, 2, 3]
    assert all(1 <= d["steps"] <= 30 for d in detail)
    assert [(d["outcome"], d["steps"]) for d in detail] == [
        (d["outcome"], d["steps"]) for d in local["episodes_detail"]
    ]
    assert detail == local.pop("episodes_detail")
    assert json.dumps(on_ray, sort_keys=True, default=float) == json.dumps(
        local, sort_keys=True, default=float
    )


def test_replay_command_runs_on_ray(cluster, tmp_path: Path) -> None:
    path = tiny_map().save(tmp_path / "map.json")
    cmd = [sys.executable, "-m", "lfe_vision.tools.cli", "replay", "--state-map", str(path)]
    cmd += ["--episodes", "2", "--json", "--backend", "ray", "--address", cluster.address]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    got = json.loads(res.stdout)
    assert got["episodes"] == 2 and got["n_states"] == 2
    assert "2/2 episodes" in res.stderr  # progress lines as with the local backend
