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

Resources: ``cpus`` gives each job's CPUs (a job that runs several threads, such as a training
on the batched simulator); Ray reserves that many for its task (``num_cpus``, at most the
largest node's CPUs, so that the task can be placed), the window of tasks in flight counts CPUs,
and the task runs with ``LFE_THREADS`` set to what it got, which sizes the batched simulator's
threads (``sim_render.batch.default_threads``; ``assigned_cpus()`` gives it too). The local backend
runs one job per worker process and ignores ``cpus``.

Follow-up jobs: ``on_result`` may return more jobs (``Job``s) that depend on the one that
finished; they join the queue of the same run (a build's evaluations once the build is done).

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


@dataclass(frozen=True)
class Job:
    """A follow-up job ``on_result`` hands back: the job, its name and its CPUs."""

    job: Any
    name: str
    cpus: int = 1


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
        # address="local": a new instance, even when a `ray start` on this machine left its
        # address file (/tmp/ray/ray_current_cluster), which ray.init() would otherwise join.
        ray.init(
            address="local",
            num_cpus=backend.workers or default_workers(),
            log_to_driver=False,
            **LOCAL_RAY,
        )
    return time.perf_counter() - start


def assigned_cpus() -> int | None:
    """The CPUs Ray reserved for the task running this code; None outside a Ray task."""
    import sys

    if "ray" not in sys.modules:
        return None
    ray = sys.modules["ray"]
    try:
        ctx = ray.get_runtime_context()
        if ctx.worker.mode != ray.WORKER_MODE:
            return None
        cpu = ctx.get_assigned_resources().get("CPU")
    except Exception:  # noqa: BLE001 - not inside a task
        return None
    return max(1, int(round(cpu))) if cpu else None


def where() -> str:
    """Where this code runs: ``node <Ray node id, 8 characters>`` in a Ray task, else ``pid N``.

    For progress lines and the tests that check tasks landed on several nodes.
    """
    import sys

    if "ray" in sys.modules and assigned_cpus() is not None:
        return "node " + sys.modules["ray"].get_runtime_context().get_node_id()[:8]
    return f"pid {os.getpid()}"


def _largest_node_cpus(ray: Any) -> int:
    """CPUs of the largest alive node (a task asking more could never be placed)."""
    sizes = [n.get("Resources", {}).get("CPU", 0) for n in ray.nodes() if n.get("Alive")]
    return max(1, int(max(sizes, default=1)))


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

    from lfe_tools.running.shutdown import die_with_parent

    die_with_parent(parent_pid)  # killed with the parent, whatever kills it (SIGKILL too)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver handles Ctrl-C, stops the pool
    if initializer is not None:
        initializer(*initargs)


#: The batched simulator's thread count (``sim_render.batch.default_threads`` reads it).
THREADS_ENV = "LFE_THREADS"


def _call(fn: Callable[[Any], Any], job: Any, name: str) -> Any:
    """Run one job in a worker (the fault-injection point); in a Ray task, threads = its CPUs."""
    _maybe_die(name)
    cpus = assigned_cpus()
    if cpus is None:
        return fn(job)
    before = os.environ.get(THREADS_ENV)
    os.environ[THREADS_ENV] = str(cpus)  # a Ray worker runs task after task: set, then restore
    try:
        return fn(job)
    finally:
        if before is None:
            os.environ.pop(THREADS_ENV, None)
        else:
            os.environ[THREADS_ENV] = before


def run_jobs(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    *,
    backend: Backend | None = None,
    names: Sequence[str] | None = None,
    on_result: Callable[[int, Any], None] | None = None,
    initializer: Callable[..., None] | None = None,
    initargs: tuple = (),
    cpus: Sequence[int] | None = None,
) -> list[Any]:
    """Run ``fn(job)`` for every job; return the results in job order (or hand them over).

    Args:
        fn: a module-level function (workers import it by name).
        jobs: picklable job descriptions.
        backend: where to run (default: local processes on all cores).
        names: one name per job, for error messages and fault injection (default "job N").
        on_result: called in the driver as ``on_result(index, result)`` as each job finishes;
            the results are then not kept (the returned list holds ``None``). It may return
            follow-up ``Job``s, which run in the same run (their indices follow the jobs').
        initializer: run once in each local worker process (local backend only).
        initargs: its arguments.
        cpus: each job's CPUs (ray backend; default 1 each).

    Raises:
        JobError: a job raised or its worker died (with the job's name and the cause).
        ConfigError: the ray backend without the ``[ray]`` extra.
    """
    backend = backend or Backend()
    names = list(names) if names is not None else [f"job {i}" for i in range(len(jobs))]
    if len(names) != len(jobs):
        raise ConfigError(f"{len(names)} names for {len(jobs)} jobs")
    cpus = [int(c) for c in cpus] if cpus is not None else [1] * len(jobs)
    if len(cpus) != len(jobs) or any(c < 1 for c in cpus):
        raise ConfigError(f"cpus must be one count >= 1 per job, got {cpus!r}")
    queue = _Queue(list(jobs), names, cpus)
    results: list[Any] = [None] * len(jobs)

    def done(i: int, result: Any) -> None:
        if on_result is None:
            results[i] = result
            return
        more = on_result(i, result)  # handed over, not kept: the driver's memory stays bounded
        for job in more or ():
            queue.add(job)

    if jobs:
        run = _run_ray if backend.name == "ray" else _run_local
        run(fn, queue, backend, done, initializer, initargs)
    return results


@dataclass
class _Queue:
    """The jobs of one run (follow-up jobs appended), and which of them are still to start."""

    jobs: list[Any]
    names: list[str]
    cpus: list[int]
    started: int = 0

    def add(self, job: Job) -> None:
        if not isinstance(job, Job):
            raise TypeError(f"on_result must return Job records, got {type(job).__name__}")
        self.jobs.append(job.job)
        self.names.append(job.name)
        self.cpus.append(max(1, int(job.cpus)))

    def next(self) -> int | None:
        """The index of the next job to start, or None when all have started."""
        if self.started >= len(self.jobs):
            return None
        self.started += 1
        return self.started - 1


def _run_local(fn, queue, backend, done, initializer, initargs) -> None:
    names = queue.names
    workers = max(1, min(backend.workers or default_workers(), len(queue.jobs)))
    pool = ProcessPoolExecutor(
        workers,
        mp_context=mp.get_context("spawn"),
        initializer=_init_local,
        initargs=(os.getpid(), initializer, initargs),
    )
    futures: dict[Any, int] = {}

    def submit() -> None:
        while (i := queue.next()) is not None:
            futures[pool.submit(_call, fn, queue.jobs[i], names[i])] = i

    try:
        submit()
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
            before = set(futures)
            submit()  # the follow-up jobs of those that finished
            pending |= set(futures) - before
    except BaseException:
        # Stop now (Ctrl-C or an error): drop queued jobs and end the running workers.
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.terminate()
        raise
    finally:
        pool.shutdown(wait=True)


def _run_ray(fn, queue, backend, done, initializer, initargs) -> None:
    ray = import_ray()
    ray_init(backend)
    names = queue.names
    task = ray.remote(num_cpus=1, max_retries=int(backend.retries))(_call)
    window = backend.workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    largest = _largest_node_cpus(ray)
    refs: dict[Any, int] = {}
    held: dict[int, int] = {}  # CPUs of the tasks in flight
    waiting: list[int] = []

    def submit() -> None:
        while True:
            if not waiting:
                i = queue.next()
                if i is None:
                    return
                waiting.append(i)
            i = waiting[0]
            need = min(queue.cpus[i], largest, window)
            if refs and sum(held.values()) + need > window:
                return
            waiting.pop(0)
            ref = task.options(num_cpus=need).remote(fn, queue.jobs[i], names[i])
            refs[ref], held[i] = i, need

    try:
        submit()
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            i = refs.pop(ready[0])
            held.pop(i, None)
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
