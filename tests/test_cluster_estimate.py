"""The on-paper estimate of docs/cluster.md: the schedule against hand-computed makespans."""

import json
from pathlib import Path

import pytest

from lfe_tools.benchmarks.cluster_estimate import CHUNKS, Work, schedule, workload

ROOT = Path(__file__).resolve().parents[1]


def test_learning_steps_take_a_node_each():
    work = [Work("a", 100.0, 0.0), Work("b", 100.0, 0.0), Work("c", 50.0, 0.0)]
    assert schedule(work, 1) == pytest.approx(250.0)  # one after another on the one node
    assert schedule(work, 2) == pytest.approx(150.0)  # a | b, then c on the first free node
    assert schedule(work, 3) == pytest.approx(100.0)


def test_an_evaluation_follows_its_step_on_every_cpu():
    # 10 s of learning, then 60 node-seconds of chunks on 2 CPUs: 60 s more on one node,
    # 60/4 = 15 s more on two nodes (the chunks spread over 4 CPUs).
    work = [Work("a", 10.0, 60.0)]
    assert schedule(work, 1) == pytest.approx(70.0)
    assert schedule(work, 2) == pytest.approx(10.0 + 60.0 * 2 / CHUNKS * (CHUNKS / 4))


def test_the_full_workload_has_every_row_and_seed():
    table = json.loads((ROOT / "docs/results/table1_full.json").read_text())
    work = workload(table, seeds=3)
    rows = {r["method"] for r in table["rows"]}
    assert sum(1 for w in work if w.row == "rule") == 1
    assert all(sum(1 for w in work if w.row == k) == 3 for k in rows - {"rule"})
    learned = {w.row: w.learn for w in work if w.learn}
    assert learned["default"] == pytest.approx(
        next(r["wall_seconds"] for r in table["rows"] if r["method"] == "default")
    )
    assert "kd" not in learned and "default_rule" not in learned
    total = sum(w.learn + w.evaluate for w in work)
    assert schedule(work, 1) == pytest.approx(total)  # one node: never idle, never overlapped
    assert schedule(work, 16) < schedule(work, 4) < schedule(work, 1)
