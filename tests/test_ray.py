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
from conftest import tree_bytes

from lfe_tools.data.dataset_writer import make_dataset
from lfe_tools.data.recipe import Recipe
from lfe_tools.rollouts import episodes
from lfe_tools.rollouts.episodes import EpisodeSpec, run_episodes
from lfe_tools.running.execution import (
    FAULT_ENV,
    Backend,
    Job,
    JobError,
    make_backend,
    run_jobs,
)
from lfe_vision.actions import Action
from lfe_vision.dataset import verify_dataset
from lfe_vision.dataset.format import TMP_DIR
from lfe_vision.errors import ConfigError
from lfe_vision.states.statemap import State, StateMap
from sim_render import PlacementSampler, SceneConfig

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
    ray.init(
        address="local",  # never a cluster another test (or `ray start`) left on this machine
        num_cpus=2,
        include_dashboard=False,
        _node_ip_address="127.0.0.1",
        log_to_driver=False,
    )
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
        [sys.executable, "-m", "lfe_tools.cli.lfe", "dataset", "verify", str(out)],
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
    cmd = [sys.executable, "-m", "lfe_tools.cli.lfe", "dataset", "make", str(recipe_file)]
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
    seen: list[str] = []
    on_ray = run_episodes(
        spec,
        places,
        seed=1,
        backend=Backend("ray", workers=2),
        progress=seen.append,
    )
    local = run_episodes(spec, places, seed=1, backend=Backend("local", workers=2))
    assert [line.split(",")[0] for line in seen] == [
        "episodes: 2/4 episodes",
        "episodes: 4/4 episodes",
    ]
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
    cmd = [sys.executable, "-m", "lfe_tools.cli.lfe", "replay", "--state-map", str(path)]
    cmd += ["--episodes", "2", "--json", "--backend", "ray", "--address", cluster.address]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    got = json.loads(res.stdout)
    assert got["episodes"] == 2 and got["n_states"] == 2
    assert "2/2 episodes" in res.stderr  # progress lines as with the local backend


def _cpus_and_follow_up(x: int) -> tuple[int, int | None]:
    from lfe_tools.running.execution import assigned_cpus

    return x, assigned_cpus()


@pytest.mark.parametrize("name", ["ray", "local"])
def test_follow_up_jobs_run_in_the_same_run(cluster, name: str) -> None:
    """on_result may hand back jobs; each asks for its CPUs and Ray reserves them (capped)."""
    seen: dict[int, int | None] = {}

    def arrived(i: int, result: tuple[int, int | None]) -> list[Job]:
        x, cpus = result
        seen[x] = cpus
        return [Job(x + 10, f"follow-up of {x}", cpus=5)] if x < 10 else []

    run_jobs(
        _cpus_and_follow_up,
        [1, 2],
        backend=Backend(name, workers=2),
        cpus=[2, 1],
        on_result=arrived,
    )
    assert sorted(seen) == [1, 2, 11, 12]
    if name == "ray":  # 2 CPUs asked, 1, and 5 capped at the node's 2
        assert seen == {1: 2, 2: 1, 11: 2, 12: 2}
    else:  # no Ray task: nothing reserved
        assert set(seen.values()) == {None}


# -- lfe reproduce: every step a job -------------------------------------------------------------
VOLATILE = {"wall_seconds", "seconds", "fit_seconds", "provenance", "steps_per_second"}


def _comparable(value, root: Path):
    """A JSON value without its wall times and provenance, with ``root`` named ``OUT``."""
    if isinstance(value, dict):
        return {k: _comparable(v, root) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [_comparable(v, root) for v in value]
    if isinstance(value, str):
        return value.replace(str(root), "OUT")
    return value


def _policies(root: Path) -> dict:
    return {
        p.relative_to(root).as_posix(): _comparable(json.loads(p.read_text()), root)
        for p in sorted((root / "policies").rglob("*.json"))
    }


@pytest.fixture(scope="module")
def local_reproduce(tmp_path_factory) -> Path:
    from lfe_tools.experiments.reproduce import reproduce

    out = tmp_path_factory.mktemp("reproduce") / "local"
    reproduce(out, scale="tiny", peers=False, say=lambda line: None)
    return out


def test_reproduce_on_ray_equals_the_local_run(cluster, local_reproduce: Path, tmp_path) -> None:
    """Every build and evaluation as Ray tasks: the same table1.json, the same policies."""
    from lfe_tools.experiments.reproduce import reproduce

    out = tmp_path / "ray"
    lines: list[str] = []
    reproduce(out, scale="tiny", peers=False, say=lines.append, backend=Backend("ray"))
    local = json.loads((local_reproduce / "table1.json").read_text())
    on_ray = json.loads((out / "table1.json").read_text())
    assert _comparable(on_ray, out) == _comparable(local, local_reproduce)
    assert _policies(out) == _policies(local_reproduce)
    assert (out / "policies" / "paper.positives.npz").read_bytes() == (
        local_reproduce / "policies" / "paper.positives.npz"
    ).read_bytes()
    # The steps ran in Ray tasks, not in this process (their progress lines say where).
    driver = f"pid {os.getpid()}"
    built = [ln for ln in lines if "search steps" in ln and "(ray, " in ln]
    assert {ln.split(":")[0].strip() for ln in built} >= {"default", "paper", "kd", "previous"}
    assert all("(ray, node " in ln and driver not in ln for ln in built)
    assert any(".vision" not in ln and "episodes 0-1 (node " in ln for ln in lines)


def test_reproduce_on_ray_resumes_after_its_driver_is_killed(
    cluster, local_reproduce: Path, tmp_path
) -> None:
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "lfe_tools.cli.lfe", "reproduce", "--scale", "tiny"]
    cmd += ["--no-peers", "--out", str(out), "--backend", "ray", "--address", cluster.address]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    deadline = time.monotonic() + 300
    rows = out / "rows"
    while not (rows.is_dir() and len(list(rows.glob("*.build.json"))) >= 3):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no build finished in time"
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "table1.json").exists()
    done = {p.name for p in rows.glob("*.json")}
    from lfe_tools.experiments.reproduce import reproduce

    lines: list[str] = []
    reproduce(out, scale="tiny", peers=False, say=lines.append, backend=Backend("ray"))
    cached = [ln for ln in lines if ": cached (" in ln]
    assert len(cached) >= len(done)  # the finished steps were kept and not run again
    local = json.loads((local_reproduce / "table1.json").read_text())
    again = json.loads((out / "table1.json").read_text())
    assert _comparable(again, out) == _comparable(local, local_reproduce)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _alive_nodes(address: str) -> int:
    probe = f"import ray; ray.init(address={address!r}, log_to_driver=False); "
    probe += "print(sum(1 for n in ray.nodes() if n['Alive']))"
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    return int(res.stdout.strip().splitlines()[-1]) if res.returncode == 0 else 0


@pytest.fixture
def two_nodes(tmp_path):
    """A head and a second node on loopback, 1 CPU each (``ray start --block``, ended by pid)."""
    ray_bin = str(Path(sys.executable).with_name("ray"))
    port = _free_port()
    address = f"127.0.0.1:{port}"
    env = {k: v for k, v in os.environ.items() if k not in (FAULT_ENV, "RAY_ADDRESS")}
    env["MUJOCO_GL"] = "egl"
    common = [
        "--block",
        "--num-cpus",
        "1",
        "--node-ip-address",
        "127.0.0.1",
        "--disable-usage-stats",
    ]
    starts = [
        [ray_bin, "start", "--head", "--port", str(port), "--include-dashboard", "false"],
        [ray_bin, "start", "--address", address],
    ]
    procs = []
    try:
        for i, cmd in enumerate(starts):
            log = (tmp_path / f"node{i}.log").open("w")
            procs.append(
                subprocess.Popen(
                    cmd + common,
                    env=env,
                    cwd=ROOT,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,
                )
            )
            deadline = time.monotonic() + 120
            while _alive_nodes(address) < i + 1:
                assert all(p.poll() is None for p in procs), (tmp_path / f"node{i}.log").read_text()
                assert time.monotonic() < deadline, "the Ray node did not come up"
                time.sleep(1)
        yield address
    finally:
        current = Path("/tmp/ray/ray_current_cluster")  # `ray start --head` left our address
        if current.is_file() and current.read_text().strip() == address:
            current.unlink()
        for p in reversed(procs):  # the nodes this fixture started, by their process groups
            try:
                os.killpg(p.pid, signal.SIGTERM)
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
            except ProcessLookupError:
                pass


def test_reproduce_on_two_loopback_nodes_lands_on_both(two_nodes, local_reproduce, tmp_path):
    """A tiny lfe reproduce through two 1-CPU nodes: tasks on both, the local run's table."""
    out = tmp_path / "two"
    cmd = [sys.executable, "-m", "lfe_tools.cli.lfe", "reproduce", "--scale", "tiny"]
    cmd += ["--no-peers", "--out", str(out), "--backend", "ray", "--address", two_nodes]
    env = {k: v for k, v in os.environ.items() if k not in (FAULT_ENV, "RAY_ADDRESS")}
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    lines = (res.stdout + res.stderr).splitlines()
    nodes = {ln.split("(ray, node ")[1][:8] for ln in lines if "(ray, node " in ln}
    assert len(nodes) == 2, res.stdout + res.stderr
    local = json.loads((local_reproduce / "table1.json").read_text())
    again = json.loads((out / "table1.json").read_text())
    assert _comparable(again, out) == _comparable(local, local_reproduce)
    assert _policies(out) == _policies(local_reproduce)


def test_bench_measure_separates_startup_first_and_warm_runs(cluster) -> None:
    """Known run times: the ratios are what they must be; a running instance counts no start-up."""
    from lfe_tools.benchmarks.bench_ray import measure

    tags: list[str] = []

    def work(backend: Backend, tag: str) -> float:
        tags.append(tag)
        time.sleep({"local": 0.4, "first": 0.8}.get(tag.rsplit("-", 1)[-1], 0.2))
        return 1.0

    got = measure(work, repeats=2)
    assert tags == [
        "r0-local",
        "r0-ray-first",
        "r0-ray-warm",
        "r1-local",
        "r1-ray-first",
        "r1-ray-warm",
    ]
    assert got["ray_startup_counted"] is False and got["startup_seconds"] is None  # Ray was up
    assert got["steady_state_ray_vs_local"] == pytest.approx(2.0, rel=0.15)
    assert got["with_startup_ray_vs_local"] == pytest.approx(0.5, rel=0.15)
    assert got["first_run_extra_seconds"] == pytest.approx(0.6, abs=0.1)
    assert got["meets_steady_state"] is True
