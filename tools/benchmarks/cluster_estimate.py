"""On paper: the full Table 1 with several seeds on N nodes, from the measured per-job times.

The jobs are those of ``lfe reproduce --backend ray`` (``lfe_tools.experiments.table1_jobs``): per
seed, each learned row's learning step, which takes a whole node of this size (its batched
simulator runs on the node's cores; the times are those measured on one node, the rows'
``wall_seconds`` in ``docs/results/table1_full.json``), then its evaluation in chunks of
rendered episodes, one CPU each. The evaluations' time is what the committed full run spent
beyond its own learning steps (its ``wall_seconds`` minus the builds and the Q-learning; the
peers were trained beforehand), shared equally by its rows. Rows the committed run lacks (the
memory peers, the frame stack, the LSTM) are given the time of the peer they derive from
(``PEER_TIME_OF``): an assumption, said in the table. The ``rule`` row learns nothing and runs
once; kd's re-partition and default_rule's map need no node of their own.

``schedule`` places the jobs greedily as ``execution.run_jobs`` does (the longest learning
steps first, the evaluations as their steps finish) on ``nodes`` nodes of ``cpus`` CPUs, and
returns the time the last job ends; Ray's start-up measured by ``lfe bench reproduce --backend
ray`` is added, and the times are divided by its steady-state ratio when it is below 1 (Ray
slower than local). A ratio above 1 is not credited: at the benchmark's tiny scale it comes
from the local run's per-row worker start-up, which a full-size job does not repeat.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

#: Rows absent from the committed full run, timed as the peer they derive from (assumption).
PEER_TIME_OF = {
    "ppo_memory": "ppo",
    "dqn_memory": "dqn",
    "ppo_stack": "ppo",
    "recurrent_ppo": "ppo",
}
#: Rows with no learning step of their own (made in the driver from another row, or empty).
NO_NODE = ("kd", "default_rule", "rule")
#: Chunks of rendered episodes per row evaluation (300 + 300 episodes, 10 per chunk).
CHUNKS = 60
#: Nodes of the estimate, CPUs per node (this machine's size).
NODES, CPUS = (1, 4, 16), 2


@dataclass(frozen=True)
class Work:
    """One row and seed: its learning step (seconds on a node) and its evaluation (node-seconds)."""

    row: str
    learn: float
    evaluate: float


def workload(table1: dict, seeds: int) -> list[Work]:
    """The jobs of the full Table 1 with ``seeds`` seeds per learned row (module docstring)."""
    rows = {r["method"]: r for r in table1["rows"]}
    learned = [k for k in rows if k not in NO_NODE]
    own = sum(rows[k]["wall_seconds"] for k in learned if not rows[k].get("reused", False)
              and k not in ("ppo", "dqn"))  # fmt: skip
    evaluate = max(0.0, table1["wall_seconds"] - own) / len(rows)
    keys = list(rows) + [k for k in PEER_TIME_OF if k not in rows]
    work = []
    for key in keys:
        learn = rows[key if key in rows else PEER_TIME_OF[key]]["wall_seconds"]
        learn = 0.0 if key in NO_NODE else float(learn)
        for _ in range(1 if key == "rule" else seeds):
            work.append(Work(key, learn, evaluate))
    return work


def schedule(work: list[Work], nodes: int, cpus: int = CPUS) -> float:
    """When the last job ends, queued as ``run_jobs`` queues them (first in, first out).

    The learning steps first, longest first, each taking a whole node; a row's evaluation
    chunks (one CPU each) join the queue when its learning step ends; the head of the queue
    waits for a node with room, as a Ray task waits for its CPUs.
    """
    free = [cpus] * nodes  # idle CPUs per node
    events: list[tuple] = []  # (end, seq, node, CPUs, work index, learning?)
    queue: list[tuple[int, float, int, bool]] = [  # (CPUs, seconds, work index, learning?)
        (cpus, w.learn, i, True) for w, i in sorted(((w, i) for i, w in enumerate(work) if w.learn),
                                              key=lambda x: -x[0].learn)
    ]  # fmt: skip
    for i, w in enumerate(work):
        if not w.learn:
            queue += [(1, cpus * w.evaluate / CHUNKS, i, False)] * CHUNKS
    now, seq = 0.0, 0
    while queue or events:
        while queue:
            need, seconds, i, learning = queue[0]
            node = next((n for n in range(nodes) if free[n] >= need), None)
            if node is None:
                break
            queue.pop(0)
            free[node] -= need
            heapq.heappush(events, (now + seconds, seq, node, need, i, learning))
            seq += 1
        if not events:
            break
        now, _, node, need, i, learning = heapq.heappop(events)
        free[node] += need
        if learning:  # its row's evaluation follows
            queue += [(1, cpus * work[i].evaluate / CHUNKS, i, False)] * CHUNKS
    return now


def estimate_markdown(table1: dict, bench: dict, seeds: int = 3) -> str:
    """docs/cluster.md's estimate: the full Table 1 with ``seeds`` seeds on 1, 4 and 16 nodes."""
    work = workload(table1, seeds)
    steady = min(1.0, bench["steady_state_ray_vs_local"])  # a gain at tiny scale: not credited
    startup = bench["startup_seconds"] or 0.0
    one = schedule(work, 1)
    lines = [
        "| nodes (2 CPUs each) | estimated wall time | speed-up over 1 node | the longest job |",
        "|---|---|---|---|",
    ]
    longest = max(w.learn + CPUS * w.evaluate / CHUNKS for w in work)
    for n in NODES:
        t = schedule(work, n) / steady + startup
        lines.append(
            f"| {n} | {t / 3600:.2f} h ({t:,.0f} s) | {(one / steady + startup) / t:.1f}x | "
            f"{longest:,.0f} s |"
        )
    learned = sum(1 for w in work if w.learn > 0)
    lines += [
        "",
        f"{len(work)} row runs ({seeds} seeds of every learned row, the rule once): "
        f"{learned} learning steps of {sum(w.learn for w in work) / 3600:.2f} node-hours, "
        f"evaluations of {sum(w.evaluate for w in work) / 3600:.2f} node-hours "
        f"({work[0].evaluate:.0f} s per row); divided by the measured steady-state ratio "
        f"{bench['steady_state_ray_vs_local']:.3f} taken at most as 1 ({steady:.3f}), plus "
        f"Ray's start-up {startup:.1f} s. Rows timed as another peer "
        f"(assumed): {', '.join(f'{k} as {v}' for k, v in PEER_TIME_OF.items())}.",
    ]
    return "\n".join(lines) + "\n"
