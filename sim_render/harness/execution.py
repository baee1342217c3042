"""One way to run independent seeded jobs: on local worker processes or on a Ray cluster.

A *job* is anything picklable that a module-level function ``fn(job)`` turns into a picklable
result by itself (an episode to render, a cell of a sweep): jobs share nothing, and each is
seeded by its own content, so the results do not depend on where or in which order they run.
``run_jobs(fn, jobs, backend=...)`` runs them and returns the results in job order, calling
``on_result(index, result)`` in the driver as each one finishes (so the driver can write it).

Backends (``Backend.name``):

- ``local`` (default, no extra dependency): ``workers`` spawned processes on this machine
  (``concurrent.futures`` with the spawn context; never fork after GL initialisation). An
  ``initializer`` may set up each worker, as ``lfe dataset make`` does today.
- ``ray`` (the ``[ray]`` extra, ``pip install -e '.[ray]'``): one Ray task per job
  (``max_retries=retries``: a task whose worker process dies is run again, at most ``retries``
  times). Ray is imported only when chosen. With ``address`` (or ``RAY_ADDRESS``) the driver
  joins a running cluster; otherwise it starts Ray on this machine, bound to loopback
  (``127.0.0.1``, no dashboard, ``num_cpus=workers``). Results travel back through Ray's
  object store, so workers need no shared filesystem. At most ``workers`` (default: the
  cluster's CPUs) tasks are in flight, which bounds the driver's memory.

A job that raises, or whose worker dies more often than allowed, stops the run with a
``JobError`` naming the job and the cause; results already handed to ``on_result`` stay.

Fault injection (tests): when ``LFE_INJECT_WORKER_DEATH`` names a folder and a file called after
a job's name exists in it, the worker running that job deletes the file and ends its process
with ``os._exit(1)`` (once per file: the retry then succeeds).
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lfe_vision.errors import ConfigError, LfeError

#: The backends ``Backend.name`` may be.
BACKENDS = ("local", "ray")
#: Retries of a Ray task whose worker process died (Ray's ``max_retries``).
DEFAULT_RETRIES = 3
#: Environment variable of the injected worker death (module docstring).
FAULT_ENV = "LFE_INJECT_WORKER_DEATH"
#: Start Ray on this machine with these settings (loopback only, no dashboard).
LOCAL_RAY = {"include_dashboard": False, "_node_ip_address": "127.0.0.1"}
RAY_HINT = "the ray backend needs the [ray] extra: pip install -e '.[ray]' (Ray >= 2.40)"


class JobError(LfeError, RuntimeError):
    """A job failed (it raised, or its worker died more often than the retries allow)."""


@dataclass(frozen=True)
class Backend:
    """Where jobs run: ``local`` processes or ``ray`` tasks (module docstring)."""

    name: str = "local"
    workers: int | None = None  # local: processes (default all cores); ray: tasks in flight
    address: str | None = None  # ray only: a running cluster ("HOST:PORT", "auto"); None: local
    retries: int = DEFAULT_RETRIES  # ray only: re-runs of a task whose worker died

    def __post_init__(self) -> None:
        if self.name not in BACKENDS:
            raise ConfigError(f"backend must be one of {BACKENDS}, got {self.name!r}")
        if self.workers is not None and int(self.workers) < 1:
            raise ConfigError(f"workers must be >= 1, got {self.workers!r}")
        if int(self.retries) < 0:
            raise ConfigError(f"retries must be >= 0, got {self.retries!r}")
        if self.address is not None and self.name != "ray":
            raise ConfigError("--address needs --backend ray")


def make_backend(
    name: str | None = "local", address: str | None = None, workers: int | None = None
) -> Backend:
    """The ``Backend`` of a command's ``--backend``, ``--address`` and ``--workers`` options.

    ``name`` None means ``local``; ``workers`` None means all cores (local) or the cluster's
    CPUs (ray). Raises ``ConfigError`` for an unknown name, or an address without ray.
    """
    return Backend(name or "local", workers=workers, address=address or None)


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def import_ray() -> Any:
    """The ``ray`` module, or a ``ConfigError`` with the install hint."""
    try:
        import ray
    except ImportError as exc:
        raise ConfigError(f"{RAY_HINT} ({exc})") from None
    return ray


def ray_init(backend: Backend) -> float:
    """Connect to (or start) Ray for ``backend`` unless already connected; seconds it took."""
    import time

    ray = import_ray()
    if ray.is_initialized():
        return 0.0
    start = time.perf_counter()
    address = backend.address or os.environ.get("RAY_ADDRESS") or None
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(num_cpus=backend.workers or default_workers(), log_to_driver=False, **LOCAL_RAY)
    return time.perf_counter() - start


def _maybe_die(name: str) -> None:
    folder = os.environ.get(FAULT_ENV)
    if folder:
        marker = Path(folder) / name
        try:
            marker.unlink()
        except FileNotFoundError:
            return
        os._exit(1)


def _init_local(parent_pid: int, initializer: Callable[..., None] | None, initargs: tuple) -> None:
    """Local worker set-up: die with the driver, leave Ctrl-C to it, then ``initializer``."""
    import signal

    from sim_render.harness.shutdown import die_with_parent

    die_with_parent(parent_pid)  # killed with the parent, whatever kills it (SIGKILL too)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver handles Ctrl-C, stops the pool
    if initializer is not None:
        initializer(*initargs)


def _call(fn: Callable[[Any], Any], job: Any, name: str) -> Any:
    """Run one job in a worker (the fault-injection point)."""
    _maybe_die(name)
    return fn(job)


def run_jobs(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    *,
    backend: Backend | None = None,
    names: Sequence[str] | None = None,
    on_result: Callable[[int, Any], None] | None = None,
    initializer: Callable[..., None] | None = None,
    initargs: tuple = (),
) -> list[Any]:
    """Run ``fn(job)`` for every job; return the results in job order (or hand them over).

    Args:
        fn: a module-level function (workers import it by name).
        jobs: picklable job descriptions.
        backend: where to run (default: local processes on all cores).
        names: one name per job, for error messages and fault injection (default "job N").
        on_result: called in the driver as ``on_result(index, result)`` as each job finishes;
            the results are then not kept (the returned list holds ``None``).
        initializer: run once in each local worker process (local backend only).
        initargs: its arguments.

    Raises:
        JobError: a job raised or its worker died (with the job's name and the cause).
        ConfigError: the ray backend without the ``[ray]`` extra.
    """
    backend = backend or Backend()
    names = list(names) if names is not None else [f"job {i}" for i in range(len(jobs))]
    if len(names) != len(jobs):
        raise ConfigError(f"{len(names)} names for {len(jobs)} jobs")
    results: list[Any] = [None] * len(jobs)

    def done(i: int, result: Any) -> None:
        if on_result is None:
            results[i] = result
        else:  # handed over, not kept: the driver's memory stays bounded
            on_result(i, result)

    if jobs:
        run = _run_ray if backend.name == "ray" else _run_local
        run(fn, list(jobs), names, backend, done, initializer, initargs)
    return results


def _run_local(fn, jobs, names, backend, done, initializer, initargs) -> None:
    workers = max(1, min(backend.workers or default_workers(), len(jobs)))
    pool = ProcessPoolExecutor(
        workers,
        mp_context=mp.get_context("spawn"),
        initializer=_init_local,
        initargs=(os.getpid(), initializer, initargs),
    )
    try:
        futures = {pool.submit(_call, fn, job, names[i]): i for i, job in enumerate(jobs)}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in sorted(finished, key=futures.get):
                i = futures[future]
                try:
                    result = future.result()
                except BrokenProcessPool as exc:
                    raise JobError(f"{names[i]}: a worker process died ({exc})") from None
                except LfeError as exc:
                    raise JobError(f"{names[i]}: {exc}") from exc
                except Exception as exc:
                    raise JobError(f"{names[i]}: {type(exc).__name__}: {exc}") from exc
                done(i, result)
    except BaseException:
        # Stop now (Ctrl-C or an error): drop queued jobs and end the running workers.
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.terminate()
        raise
    finally:
        pool.shutdown(wait=True)


def _run_ray(fn, jobs, names, backend, done, initializer, initargs) -> None:
    ray = import_ray()
    ray_init(backend)
    task = ray.remote(num_cpus=1, max_retries=int(backend.retries))(_call)
    window = backend.workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    queue = list(range(len(jobs)))[::-1]
    refs: dict[Any, int] = {}

    def submit() -> None:
        while queue and len(refs) < window:
            i = queue.pop()
            refs[task.remote(fn, jobs[i], names[i])] = i

    try:
        submit()
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            i = refs.pop(ready[0])
            try:
                result = ray.get(ready[0])
            except ray.exceptions.RayTaskError as exc:
                cause = exc.cause if getattr(exc, "cause", None) is not None else exc
                raise JobError(f"{names[i]}: {type(cause).__name__}: {cause}") from None
            except ray.exceptions.RayError as exc:
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                raise JobError(
                    f"{names[i]}: its Ray worker failed after {backend.retries} retries "
                    f"({type(exc).__name__}: {first})"
                ) from None
            done(i, result)
            submit()
    except BaseException:
        for ref in refs:
            ray.cancel(ref, force=True)
        raise
