"""The report set: every method's snapshots measured on one common set of placements."""

from dataclasses import replace
from pathlib import Path

import pytest

from lfe_tools.api import evaluate
from lfe_tools.experiments.report_set import (
    REACH_TARGETS,
    median_steps,
    reach,
    report_curve,
    report_placements,
    snapshots,
)
from lfe_tools.experiments.table1_policies import build_map
from lfe_tools.experiments.table1_scales import SCALES
from lfe_tools.experiments.table1_seeds import seed_spread, seeded_methods
from lfe_tools.rollouts.protocol import (
    DEVELOPMENT_SEEDS,
    HELD_OUT_SEED,
    REPORT_EPISODES,
    REPORT_SEED,
    VALIDATION_SEED,
)
from lfe_tools.rollouts.runners import FastTrialRunner
from lfe_tools.training.qlearn import run_qlearn, snapshot_dir
from lfe_vision.baselines.qpolicy import QTablePolicy
from lfe_vision.states.statemap import StateMap


def test_the_report_set_is_its_own_seed_and_fixed():
    assert REPORT_SEED not in (HELD_OUT_SEED, VALIDATION_SEED, *DEVELOPMENT_SEEDS)
    a, b = report_placements(), report_placements()
    assert {k: len(v) for k, v in a.items()} == {"visible": REPORT_EPISODES,
                                                  "anywhere": REPORT_EPISODES}  # fmt: skip
    assert a == b


@pytest.fixture(scope="module")
def two_level_builds(tmp_path_factory):
    """The same small build stopped after one level and after two (same seed)."""
    out = tmp_path_factory.mktemp("builds")
    runner = FastTrialRunner()
    scale = SCALES["tiny"]
    try:
        one = build_map(runner, replace(scale, max_levels=1), "paper", "concentration",
                        out / "one.json", lambda s: None, "closed_loop")[0]  # fmt: skip
        two = build_map(runner, scale, "paper", "concentration", out / "two.json",
                        lambda s: None, "closed_loop")[0]  # fmt: skip
    finally:
        runner.close()
    return one, two


@pytest.mark.slow
def test_a_builder_snapshot_on_the_report_set_equals_a_direct_run_of_that_map(two_level_builds):
    one, two = two_level_builds
    snaps = snapshots(two)
    assert [s["level"] for s in snaps] == [1, 2]
    assert snaps[-1]["search_steps"] == two["search_steps"]
    # The snapshot after level 1 is the map the builder had then: the build stopped there.
    assert StateMap.from_dict(snaps[0]["policy"]).to_dict()["states"] == (
        StateMap.load(one["policy"]).to_dict()["states"]
    )
    curve = report_curve(two)
    for point, policy in ((curve[0], one["policy"]), (curve[-1], two["policy"])):
        for kind in ("visible", "anywhere"):
            direct = evaluate(policy, placements=kind, episodes=REPORT_EPISODES, seed=REPORT_SEED)
            assert point[kind] == direct["success_rate"]


@pytest.mark.slow
def test_q_learning_keeps_the_policy_of_every_validation_point(tmp_path: Path):
    rep = run_qlearn(tmp_path / "q.json", steps=6_000, eval_interval=2_000, eval_episodes=10,
                     test_episodes=2)  # fmt: skip
    files = sorted(snapshot_dir(tmp_path / "q.json").glob("*.json"))
    assert len(files) == len(rep["curve"])
    # Each snapshot is the policy that was validated: run again on the validation placements,
    # it scores the curve's figure; the last one is the saved policy.
    for path, (steps, success, _periods) in zip(files, rep["curve"], strict=True):
        assert int(path.stem) == steps
        again = evaluate(str(path), placements="visible", episodes=10, seed=VALIDATION_SEED)
        assert again["success_rate"] == pytest.approx(success)
    assert (QTablePolicy.load(files[-1]).q == QTablePolicy.load(tmp_path / "q.json").q).all()
    points = snapshots({"policy": str(tmp_path / "q.json")})
    assert [p["training_steps"] for p in points] == [s for s, _, _ in rep["curve"]]
    assert [p["search_steps"] for p in points] == [s + p for s, _, p in rep["curve"]]


def test_steps_to_reach_takes_the_first_point_at_the_level():
    curve = [
        {"search_steps": 10, "visible": 0.5, "anywhere": 0.1},
        {"search_steps": 20, "visible": 0.85, "anywhere": 0.3},
        {"search_steps": 30, "visible": 0.8, "anywhere": 0.45},
    ]
    got = reach(curve)
    assert got["visible"] == {"0.80": 20, "0.85": 20, "0.90": None, "0.95": None}
    assert got["anywhere"] == {"0.30": 20, "0.40": 30, "0.50": None}
    assert set(got) == set(REACH_TARGETS)
    # Over seeds: the median, a seed that never reaches it counting as never.
    assert median_steps([30, 10, 20]) == 20
    assert median_steps([10, None, 20]) == 20
    assert median_steps([10, None, None]) is None
    assert median_steps([7]) == 7 and median_steps([None]) is None


def _row(key, visible, anywhere, steps=100, states=0):
    rate = lambda r: {"success_rate": r}  # noqa: E731
    return {"method": key, "vision_visible": rate(visible), "vision_anywhere": rate(anywhere),
            "exact_visible": rate(visible), "exact_anywhere": rate(anywhere),
            "search_steps": steps, "n_states": states}  # fmt: skip


def test_the_strongest_peer_is_the_best_from_anywhere_then_visible():
    rows = [_row("default", 0.9, 0.3), _row("ppo", 0.9, 0.2), _row("dqn", 0.5, 0.25),
            _row("ppo_memory", 0.95, 0.25), _row("previous", 0.8, 0.1)]  # fmt: skip
    assert seeded_methods(rows, ("ppo", "dqn", "ppo_memory")) == ("default", "previous", "ppo_memory")
    assert seeded_methods(rows[:1], ("ppo",)) == ("default",)


def test_the_spread_over_seeds_is_mean_lowest_and_highest():
    sp = seed_spread([_row("a", 0.9, 0.3, 10, 20), _row("a", 0.8, 0.6, 30, 24),
                      _row("a", 1.0, 0.0, 20, 22)])  # fmt: skip
    assert sp["vision_visible"] == pytest.approx({"mean": 0.9, "min": 0.8, "max": 1.0})
    assert sp["vision_anywhere"] == pytest.approx({"mean": 0.3, "min": 0.0, "max": 0.6})
    assert sp["search_steps"] == {"mean": 20.0, "min": 10.0, "max": 30.0}
    assert sp["n_states"] == {"mean": 22.0, "min": 20.0, "max": 24.0}
