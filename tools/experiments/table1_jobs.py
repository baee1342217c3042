"""Table 1's steps as jobs of the execution backend: ``lfe reproduce --backend ray``.

Every row's learning step (a build, the Q-learning run, a peer's training) and every
evaluation (each chunk of rendered held-out episodes, the exact-feature episodes) becomes one
job of ``execution.run_jobs``, so that on a Ray cluster they run side by side on any node.
A row's evaluations are follow-up jobs of its learning step, and kd's re-partition one of the
paper-mode build; the longest steps (the peers' trainings, then the Q-learning and the builds)
are queued first.

Jobs carry data, not paths: a learning job runs in a private scratch folder on its node,
gets the files of ``out`` it reads as bytes (kd: paper mode's kept vectors) and returns the
files it wrote (the policies, without the step's own checkpoints) and its row info, with the
scratch folder's path replaced by the driver's ``out`` (the files name their own path). An
evaluation job carries the policy's content. The driver writes every result: the files with
atomic writes, each finished step into the run's ``RunCache`` (``out/rows/KEY.build.json``,
``KEY.vision.json``, ``KEY.fast.json``) exactly as the steps in the driver's process write
them, so ``reproduce`` then reads every step from the cache, an interrupted run resumes from
its finished steps (on either backend) and the results do not depend on where they ran. (A
rendered evaluation's ``wall_seconds`` is then the sum of its chunks' seconds, not a span.)

A job asks for the CPUs its threads use (``LearnJob.cpus``: the batched simulator's threads,
the driver's cores; Ray caps a request at the largest node, and the task's simulator sizes its
threads to what it got, ``sim_render.batch.default_threads``). A rendered chunk asks for one.

Steps that stay in the driver: those that only read a file the driver has (``--q-table``,
``--peers-from``), the ``rule`` row's empty map and ``default_rule`` (the default's map), the
failure breakdown and Figure 5 (``reproduce`` after the jobs). A learning step interrupted on
Ray starts again from its beginning (its checkpoints live in the task's scratch folder); the
finished steps stay.
"""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lfe_tools.experiments.table1_scales import Scale
from lfe_tools.rollouts.protocol import HELD_OUT_SEED
from lfe_tools.running.execution import Backend, Job, default_workers, run_jobs, where
from lfe_vision.checkpoint import RunCache
from lfe_vision.errors import ConfigError
from lfe_vision.jsonfile import read_json, write_bytes_atomic
from lfe_vision.policies import load_policy_dict
from lfe_vision.progress import Progress

#: Rows made in the driver: no learning of their own (an empty map, another row's map).
DRIVER_ROWS = ("rule", "default_rule")
#: Rows made from another row's learning step (kd re-partitions paper mode's trials).
DERIVED = {"kd": "paper", "default_rule": "default"}
#: Files a learning step leaves that are its own resume state, not its result.
CHECKPOINT_PARTS = ("checkpoint", ".partial.", ".ckpt.")
#: The inputs a derived learning step reads from ``out`` (relative paths).
INPUTS = {"kd": ("policies/paper.positives.npz",)}


@dataclass(frozen=True)
class RowSteps:
    """What a row's steps are: ``reproduce``'s own functions, which the jobs call.

    Handed in by ``reproduce`` (and carried by the jobs by reference: a worker imports them by
    name), so the row code stays in one place and this module does not import it.
    """

    make: Callable[..., dict]  # make_row(key, scale, out, say, built, runner, q_table, peers_from)
    fast: Callable[..., dict]  # _evaluate_fast(policy content, n, scale, overrides)
    plan: Callable[..., tuple]  # rendered_plan(policy content, scale, overrides) -> (spec, sets)
    summary: Callable[..., dict]  # rendered_summary(sets, detail, seconds)
    rule_rows: dict  # RULE_ROWS: the rows' PolicyConfig overrides
    peer_rows: tuple  # PEER_METHODS


@dataclass(frozen=True)
class LearnJob:
    """One row's learning step, run in a scratch folder on whichever node gets it."""

    make: Callable[..., dict]  # RowSteps.make
    key: str
    scale: Scale
    out: str  # the driver's output folder (as given): the results name it
    built: dict = field(default_factory=dict)  # earlier rows' info it needs (kd: paper's)
    inputs: dict = field(default_factory=dict)  # relative path -> bytes of out's files it reads
    cpus: int = 1


@dataclass(frozen=True)
class ChunkJob:
    """A chunk of one row's rendered held-out episodes (``episodes.episode_chunks``)."""

    key: str
    spec: Any  # episodes.EpisodeSpec, with the policy's content
    chunk: list


@dataclass(frozen=True)
class FastJob:
    """One row's exact-feature episodes (``reproduce._evaluate_fast``), policy as content."""

    evaluate: Callable[..., dict]  # RowSteps.fast
    key: str
    policy: dict
    scale: Scale
    overrides: dict | None = None
    cpus: int = 1


def run_step(job: LearnJob | ChunkJob | FastJob) -> dict:
    """Run one job (in a worker): ``{"value": ..., "seconds": ..., [files, lines]}``."""
    t0 = time.perf_counter()
    if isinstance(job, LearnJob):
        out = _learn(job)
    elif isinstance(job, ChunkJob):
        from lfe_tools.rollouts.episodes import _run_chunk

        out = {"value": [r.__dict__ for r in _run_chunk(job.spec, job.chunk)]}
    else:
        n = job.scale.fast_episodes
        out = {"value": job.evaluate(job.policy, n, job.scale, job.overrides)}
    out["seconds"] = time.perf_counter() - t0
    out["where"] = where()
    return out


def _learn(job: LearnJob) -> dict:
    """Run ``job.make`` in a scratch folder; return its info and the files it wrote."""
    lines: list[str] = []
    runners: list[Any] = []

    def runner() -> Any:
        if not runners:
            from lfe_tools.rollouts.runners import FastTrialRunner

            runners.append(FastTrialRunner())
        return runners[0]

    with tempfile.TemporaryDirectory(prefix="lfe-step-") as tmp:
        root = Path(tmp)
        for rel, data in job.inputs.items():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_bytes(data)
        (root / "policies").mkdir(exist_ok=True)
        try:
            info = job.make(job.key, job.scale, root, lines.append, job.built, runner)
        finally:
            for r in runners:
                r.close()
        files = {
            p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted((root / "policies").rglob("*"))
            if p.is_file()
            and p.relative_to(root).as_posix() not in job.inputs
            and not any(part in p.relative_to(root).as_posix() for part in CHECKPOINT_PARTS)
        }
        info, files = _relocate(info, files, str(root), job.out)
    return {"value": info, "files": files, "lines": lines}


def _relocate(info: dict, files: dict[str, bytes], old: str, new: str) -> tuple[dict, dict]:
    """``info`` and the JSON ``files`` with the folder ``old`` named ``new`` (the driver's)."""

    def swap(v: Any) -> Any:
        if isinstance(v, str):
            return v.replace(old, new)
        if isinstance(v, dict):
            return {k: swap(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [swap(x) for x in v]
        return v

    was, now = json.dumps(old)[1:-1].encode(), json.dumps(new)[1:-1].encode()
    files = {k: (b.replace(was, now) if k.endswith(".json") else b) for k, b in files.items()}
    return swap(info), files


def publish(out: Path, files: dict[str, bytes]) -> None:
    """Write a learning job's files under ``out`` on the driver, each atomically."""
    for rel, data in files.items():
        write_bytes_atomic(Path(out) / rel, data)


def run_steps(
    cache: RunCache,
    methods: Sequence[str],
    scale: Scale,
    out: Path,
    say: Progress,
    backend: Backend,
    steps: RowSteps,
    *,
    q_table: Path | None = None,
    peers_from: Path | None = None,
) -> None:
    """Run every step of ``methods`` not yet in ``cache`` as jobs on ``backend`` (docstring).

    On return every row's ``build``, ``vision`` and (when the scale has them) ``fast`` steps
    are in the cache; an interrupt or a failed job leaves the finished ones there.
    """
    from lfe_tools.rollouts.episodes import episode_chunks

    cpus = default_workers()
    built: dict[str, dict] = {}
    chunks: dict[str, dict] = {}  # key -> {"sets", "left", "detail", "seconds"}

    def cached(step: str) -> bool:
        return cache.path(step).exists()

    def driver_row(key: str) -> bool:
        reused = (key == "previous" and q_table) or (key in steps.peer_rows and peers_from)
        return key in DRIVER_ROWS or bool(reused)

    def learn_job(key: str) -> Job:
        inputs = {rel: (Path(out) / rel).read_bytes() for rel in INPUTS.get(key, ())}
        prior = {DERIVED[key]: built[DERIVED[key]]} if key in DERIVED else {}
        job = LearnJob(steps.make, key, scale, str(out), prior, inputs, cpus)
        return Job(job, f"{key}.build", cpus)

    def eval_jobs(key: str) -> list[Job]:
        pol = steps.rule_rows.get(key)
        policy = load_policy_dict(built[key]["policy"])
        jobs = []
        if not cached(f"{key}.vision"):
            spec, sets = steps.plan(policy, scale, pol)
            parts = episode_chunks(sets["visible"] + sets["anywhere"], HELD_OUT_SEED)
            chunks[key] = {"sets": sets, "left": len(parts), "detail": [], "seconds": 0.0}
            if not parts:  # a scale with no rendered episodes
                cache.get(f"{key}.vision", lambda: steps.summary(sets, [], 0.0))
            for c in parts:
                name = f"{key}.vision episodes {c[0][0]}-{c[-1][0]}"
                jobs.append(Job(ChunkJob(key, spec, c), name, 1))
        if scale.fast_episodes and not cached(f"{key}.fast"):
            job = FastJob(steps.fast, key, policy, scale, pol, cpus)
            jobs.append(Job(job, f"{key}.fast", cpus))
        return jobs

    def ready(key: str) -> list[Job]:
        """A row's learning step is done: its evaluations, and the rows derived from it."""
        jobs = eval_jobs(key)
        for child, parent in DERIVED.items():
            if parent == key and child in methods and child not in built:
                if child in DRIVER_ROWS:
                    jobs += made_in_driver(child)
                else:
                    jobs.append(learn_job(child))
        return jobs

    def made_in_driver(key: str) -> list[Job]:
        built[key] = cache.get(
            f"{key}.build",
            lambda: steps.make(key, scale, out, say, built, _no_runner, q_table, peers_from),
        )
        return ready(key)

    # What the cache already holds, and the steps that stay in the driver.
    jobs: list[Job] = []
    for key in methods:
        if cached(f"{key}.build"):
            built[key] = read_json(
                cache.path(f"{key}.build"), what="cached step", error=ConfigError
            )
    for key in methods:
        if key in built:
            jobs += eval_jobs(key)
        elif driver_row(key) and (key not in DERIVED or DERIVED[key] in built):
            jobs += made_in_driver(key)
        elif key not in DERIVED or DERIVED[key] in built:
            jobs.append(learn_job(key))
    learning = [j for j in jobs if isinstance(j.job, LearnJob)]
    jobs = sorted(learning, key=lambda j: _expected_order(j.job.key, steps.peer_rows)) + [
        j for j in jobs if not isinstance(j.job, LearnJob)
    ]
    if not jobs:
        return
    say(
        f"  {len(learning)} learning steps and {len(jobs) - len(learning)} evaluation jobs "
        f"to run on {backend.name} (more follow the learning steps)"
    )
    jobs_of_run = list(jobs)

    def arrived(i: int, res: dict) -> list[Job]:
        job = jobs_of_run[i].job
        if isinstance(job, LearnJob):
            publish(out, res["files"])
            built[job.key] = cache.get(f"{job.key}.build", lambda: res["value"])
            b = built[job.key]
            say(
                f"  {job.key}: {b['n_states']} states, {b['search_steps']:,} search steps, "
                f"{b['wall_seconds']:.0f} s ({backend.name}, {res['where']})"
            )
            more = ready(job.key)
        elif isinstance(job, ChunkJob):
            part = chunks[job.key]
            part["detail"] += res["value"]
            part["seconds"] += res["seconds"]
            part["left"] -= 1
            say(f"    {job.key}: episodes {job.chunk[0][0]}-{job.chunk[-1][0]} ({res['where']})")
            if not part["left"]:
                detail = sorted(part["detail"], key=lambda d: d["index"])
                value = steps.summary(part["sets"], detail, part["seconds"])
                seen = cache.get(f"{job.key}.vision", lambda: value)
                vis, anyw = seen["visible"], seen["anywhere"]
                say(
                    f"  {job.key}: vision, visible {vis['successes']}/{vis['episodes']}, "
                    f"anywhere {anyw['successes']}/{anyw['episodes']} ({backend.name})"
                )
            more = []
        else:
            cache.get(f"{job.key}.fast", lambda: res["value"])
            say(f"  {job.key}: exact features ({backend.name}, {res['where']})")
            more = []
        jobs_of_run.extend(more)
        return more

    run_jobs(
        run_step,
        [j.job for j in jobs],
        backend=backend,
        names=[j.name for j in jobs],
        cpus=[j.cpus for j in jobs],
        on_result=arrived,
    )


#: Queue order of the learning steps: the longest first (docs/results/table1_full.json).
LONGEST_FIRST = ("peers", "previous", "split", "gaussian", "paper", "default", "lean")


def _expected_order(key: str, peer_rows: tuple) -> int:
    name = "peers" if key in peer_rows else key
    return LONGEST_FIRST.index(name) if name in LONGEST_FIRST else len(LONGEST_FIRST)


def _no_runner() -> Any:
    raise AssertionError("a step made in the driver needs no trial runner")
