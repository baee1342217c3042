"""The state builder on the fast runner: the paper's first level, bounded states, determinism."""

import numpy as np
import pytest

from lfe_tools.rollouts.closed_loop import run_map_fast
from lfe_tools.rollouts.runners import FastTrialRunner
from lfe_vision.actions import Action
from lfe_vision.errors import ConfigError, StateMapError
from lfe_vision.states.boundary import bounded_boundary
from lfe_vision.states.builder import StateSpaceBuilder
from lfe_vision.states.statemap import StateMap
from sim_render import PlacementSampler, SceneConfig
from sim_render.sim import Outcome


@pytest.fixture(scope="module")
def runner():
    r = FastTrialRunner()
    yield r
    r.close()


#: Two levels whatever the coverage (target 1.0), so that S2 and its verification are built.
SMALL = {"starts_per_level": 80, "max_levels": 2, "seed": 3, "coverage_target": 1.0}
SMALL["coverage_samples"] = 100


@pytest.fixture(scope="module")
def small_build(runner):
    return StateSpaceBuilder(**SMALL).fit(runner)


@pytest.fixture(scope="module")
def default_build(runner):
    return StateSpaceBuilder().fit(runner)


def _assert_stop_matches_the_reports(builder) -> None:
    """The stop reason is what the level reports show: the target met on every view, a last
    level that added no state before ``max_levels``, or ``max_levels`` levels run."""
    rep = builder.report_
    covered = all(
        v >= builder.coverage_target for v in rep[-1].view_coverage.values()
    ) and rep[-1].coverage >= builder.coverage_target
    if covered:
        expected = "coverage reached"
    elif not rep[-1].states:
        expected = "a level added nothing"
    else:
        expected = "max_levels"
        assert len(rep) == builder.max_levels
    assert builder.stopped_because_ == expected


@pytest.mark.slow
def test_default_build_learns_views_beyond_both_in_sight(runner, default_build):
    """S1 is forward; later levels add states for partial views; no rule drives the map."""
    smap = default_build.state_map_
    assert Action(smap.states[0].action) is Action.FF and smap.states[0].level == 1
    assert len(smap) <= 60
    views = smap.view_counts()
    assert views["both"] >= 3 and views["goal"] >= 1 and views["none"] >= 1, views
    assert {r.kind for r in default_build.report_} >= {"visible", "turned"}
    _assert_stop_matches_the_reports(default_build)
    assert smap.metadata["stopped_because"] == default_build.stopped_because_
    assert smap.metadata["policy_config"]["fallback"] == "map"  # verified with no rule
    assert set(default_build.view_coverage_) == {"both", "ball", "goal", "none"}


@pytest.mark.slow
def test_the_committed_default_map_is_what_the_defaults_build(default_build):
    """``datasets/maps/default.json`` (what ``lfe demo`` drives with) is this build's map."""
    from lfe_tools.experiments.demo import COMMITTED

    committed = StateMap.load(COMMITTED["memoryless"]).to_dict()
    built = default_build.state_map_.to_dict()
    # The same states, up to the rounding of the machine's BLAS (the map was built on another
    # machine: means and boundaries differ in the last bits there, about 1e-14, and a trial's
    # verification can end a period earlier or later, so the steps may differ by a few).
    assert len(committed["states"]) == len(built["states"])
    numeric = ("mean", "covariance", "boundary")
    for c, b in zip(committed["states"], built["states"], strict=True):
        assert {k: v for k, v in c.items() if k not in numeric} == (
            {k: v for k, v in b.items() if k not in numeric}
        )
        for k in numeric:
            np.testing.assert_allclose(c[k], b[k], rtol=1e-9, atol=1e-12)
    assert committed["metadata"]["search_steps"] == pytest.approx(
        default_build.search_steps_, rel=1e-4
    )


@pytest.mark.slow
def test_closed_loop_coverage_predicts_held_out_success(default_build):
    """Independent truth: the plain evaluation loop (no rule) on 300 other placements."""
    cfg = SceneConfig()
    held_out = PlacementSampler(cfg, "visible").sample(300, seed=20240601)
    res = run_map_fast(default_build.state_map_, held_out, config=cfg)
    assert abs(res["success_rate"] - default_build.coverage_) <= 0.07  # about 3 standard errors
    assert res["fallback_share"] == 0.0  # the map's own actions only
    assert res["state_share"] >= 0.5  # most periods are decided by a learned state


@pytest.mark.slow
def test_the_learned_map_beats_the_best_rule_from_anywhere(default_build):
    """No rule of ours acts, yet the map shoots from more `anywhere` starts than the rule alone.

    Exact features, 400 placements each (a standard error of about 2 points): the learned
    map must be at least 8 points above the `line_up` rule with no states, and its every
    action comes from the map.
    """
    from lfe_vision.control import PolicyConfig

    cfg = SceneConfig()
    places = PlacementSampler(cfg, "anywhere").sample(400, seed=2)
    learned = run_map_fast(default_build.state_map_, places, config=cfg, seed=2)
    rule = run_map_fast(
        StateMap([]), places, config=cfg, seed=2, policy=PolicyConfig(fallback="line_up")
    )
    assert learned["fallback_share"] == 0.0 and rule["fallback_share"] > 0.5
    assert learned["success_rate"] >= rule["success_rate"] + 0.08, (
        learned["success_rate"],
        rule["success_rate"],
    )


@pytest.mark.slow
def test_closed_loop_equals_the_evaluation_loop(runner, small_build):
    """``runner.closed_loop`` is the same episode as ``run_map_fast`` with the same seed."""
    cfg = SceneConfig()
    starts = PlacementSampler(cfg, "visible").sample(60, seed=11)
    scored, steps = runner.closed_loop(starts, small_build.state_map_, seed=4)
    ref = run_map_fast(small_build.state_map_, starts, config=cfg, seed=4)
    np.testing.assert_array_equal(steps, ref["steps"])
    np.testing.assert_array_equal(scored, ref["outcome"] == int(Outcome.SCORED))


def test_first_level_is_a_forward_state(small_build):
    first = [s for s in small_build.state_map_.states if s.level == 1]
    assert first and Action(first[0].action) is Action.FF  # the paper's Figure 5(a)
    assert len(small_build.state_map_) <= 40


def test_states_are_bounded_to_the_precision_target(small_build):
    for s in small_build.state_map_.states:
        assert s.stats["precision"] >= small_build.precision_target
        assert s.boundary <= 7.0 + 1e-12
        assert s.stats["inside"] >= small_build.min_points


def test_search_steps_and_report(small_build):
    rep = small_build.report_
    assert [r.level for r in rep] == list(range(1, len(rep) + 1))
    assert small_build.search_steps_ == sum(r.search_steps for r in rep) > 0
    assert 0.0 < small_build.coverage_ <= 1.0
    assert 0.0 < small_build.state_coverage_ <= 1.0
    # A check runs after the first level and after every level that adds states (of those,
    # only the episodes the new states change: it may cost nothing).
    assert rep[0].coverage_steps > 0
    assert all(r.coverage_steps == 0 for r in rep[1:] if not r.states)
    _assert_stop_matches_the_reports(small_build)
    assert small_build.stopped_because_ != "coverage reached"  # too small to cover the views
    assert small_build.state_map_.metadata["search_steps"] == small_build.search_steps_


class _NoClosedLoop:
    """A runner wrapper that fails if the builder asks for a closed-loop coverage check."""

    def __init__(self, inner):
        self.inner = inner

    def closed_loop(self, *args, **kwargs):
        raise AssertionError("coverage='states' must not run closed-loop episodes")

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_geometric_coverage_stop_is_the_share_of_views_in_states(runner, small_build):
    """coverage='states' (the paper's stop) measures first views inside a state, no episodes."""
    b = StateSpaceBuilder(coverage="states", **SMALL).fit(_NoClosedLoop(runner))
    assert b.state_coverage_ == b.report_[-1].state_coverage == b.view_coverage_["both"]
    assert b.coverage_ == min(b.view_coverage_.values())
    assert b.coverage_steps_ == 0 and b.state_map_.metadata["coverage_measure"] == "states"
    # Independent recount: the final map classifies the same seeded feasible starts' first
    # views (visible and anywhere), per view kind.
    seed = SMALL["seed"] + 99_991
    views = np.concatenate(
        [
            runner.start_vectors(
                runner.starts(SMALL["coverage_samples"], seed=seed + i, difficulty=(0, 1), kind=k)
            )
            for i, k in enumerate(("visible", "anywhere"))
        ]
    )
    both = np.isfinite(views).all(axis=1)
    inside = b.state_map_.classify(views) >= 0
    assert b.view_coverage_["both"] == pytest.approx(inside[both].mean())
    # The same trials as the closed-loop build: the stop measure does not change the search.
    first, other = b.report_[0], small_build.report_[0]
    assert first.search_steps == other.search_steps - other.coverage_steps


def test_map_round_trips(small_build, tmp_path):
    path = small_build.state_map_.save(tmp_path / "m.json")
    assert StateMap.load(path).to_dict() == small_build.state_map_.to_dict()


@pytest.mark.slow
def test_same_seed_same_map(runner):
    def content(m):
        d = m.to_dict()
        for level in d["metadata"]["levels"]:
            level.pop("seconds")  # wall time
        return d

    a = StateSpaceBuilder(starts_per_level=40, max_levels=1, seed=5).fit(runner).state_map_
    b = StateSpaceBuilder(starts_per_level=40, max_levels=1, seed=5).fit(runner).state_map_
    assert content(a) == content(b)
    assert a.to_dict()["states"] == b.to_dict()["states"]


def test_level_one_state_scores_from_its_vectors(runner, small_build):
    """Precision, checked independently: trials of FF from starts inside the S1 state score.

    And S1 means something: the same FF trials from the starts outside it score clearly less.
    Measured on these 300 starts: 84 inside score 83 % (Wilson 74-90 %), the 216 outside
    56 % (50-63 %), all 300 together 64 %.
    """
    from lfe_vision.evaluation import wilson_interval

    smap = small_build.state_map_
    starts = runner.starts(300, seed=77, difficulty=(0.0, 0.4))
    first = [i for i, s in enumerate(smap.states) if s.level == 1][0]
    inside = smap.classify(runner.start_vectors(starts)) == first
    assert 20 <= inside.sum() <= 280
    res = runner.run(
        starts, np.zeros(len(starts), dtype=int), target=None, verify=False, max_steps=300, seed=1
    )
    scored = np.asarray(res.success, dtype=bool)
    k_in, n_in = int(scored[inside].sum()), int(inside.sum())
    k_out, n_out = int(scored[~inside].sum()), int((~inside).sum())
    assert k_in / n_in >= 0.7
    assert k_in / n_in >= k_out / n_out + 0.15, (k_in / n_in, k_out / n_out)
    assert wilson_interval(k_in, n_in)[0] > wilson_interval(k_out, n_out)[1]


def test_bounded_boundary_by_hand():
    d_pos = np.array([0.5, 1.0, 2.0, 3.0, 6.0])
    d_neg = np.array([2.5, 4.0, 5.0])
    b, prec, inside = bounded_boundary(d_pos, d_neg, 7.0, 0.75, 2)
    # Inside 3.0: 4 positives and 1 negative -> 0.8; inside 6.0: 5 and 3 -> 0.625.
    assert inside == 4 and prec == pytest.approx(0.8) and 3.0 <= b < 4.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mode": "kd"}, "mode must be one of"),
        ({"precision_target": 1.5}, "precision_target must be in"),
        ({"starts_per_level": 0}, "starts_per_level must be a positive"),
        ({"coverage": "volume"}, "coverage must be one of"),
        ({"coverage_samples": 0}, "coverage_samples must be a positive"),
    ],
)
def test_bad_hyperparameters(runner, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        StateSpaceBuilder(**kwargs).fit(runner)


def _content(m):
    d = m.to_dict()
    for level in d["metadata"]["levels"]:
        level.pop("seconds")  # wall time
    return d


class _Interrupt(Exception):
    pass


@pytest.mark.slow
def test_interrupted_build_resumes_to_the_same_map(runner, small_build, tmp_path):
    """Ctrl-C after level 1, then resume: the map equals the uninterrupted build's."""
    ckpt = tmp_path / "map.partial.json"

    def stop_after_level_1(line):
        if line.startswith("level 2:"):  # level 1 is finished and saved by now
            raise _Interrupt

    with pytest.raises(_Interrupt):
        StateSpaceBuilder(**SMALL, progress=stop_after_level_1).fit(runner, checkpoint=ckpt)
    assert ckpt.exists() and ckpt.with_suffix(".npz").exists()
    lines = []
    resumed = StateSpaceBuilder(**SMALL, progress=lines.append)
    resumed.fit(runner, checkpoint=ckpt)
    assert lines[0].startswith("resumed from") and not any(x.startswith("level 1") for x in lines)
    assert _content(resumed.state_map_) == _content(small_build.state_map_)
    assert resumed.search_steps_ == small_build.search_steps_
    np.testing.assert_array_equal(resumed.positives_.vectors, small_build.positives_.vectors)
    assert not ckpt.exists()  # removed once the build is complete


def test_without_resume_a_checkpoint_is_discarded_not_read(runner, tmp_path):
    """``resume=False`` starts afresh: even a checkpoint of other settings is removed, both files."""
    ckpt = tmp_path / "m.partial.json"
    StateSpaceBuilder(starts_per_level=20, max_levels=1, seed=1)._save_checkpoint(
        ckpt, StateMap(), [], 0, 0.0, False
    )
    assert ckpt.with_suffix(".npz").exists()
    lines: list[str] = []
    StateSpaceBuilder(starts_per_level=12, max_levels=1, seed=1, progress=lines.append).fit(
        runner, checkpoint=ckpt, resume=False
    )
    assert not any(x.startswith("resumed from") for x in lines) and lines[0].startswith("level 1")
    assert not ckpt.exists() and not ckpt.with_suffix(".npz").exists()


def test_resume_refuses_other_settings(runner, tmp_path):
    ckpt = tmp_path / "m.partial.json"
    StateSpaceBuilder(starts_per_level=20, max_levels=1, seed=1)._save_checkpoint(
        ckpt, StateMap(), [], 0, 0.0, False
    )
    with pytest.raises(ConfigError, match="starts_per_level"):
        StateSpaceBuilder(starts_per_level=30, max_levels=1, seed=1).fit(runner, checkpoint=ckpt)
    ckpt.write_text("{not json")
    with pytest.raises(StateMapError, match="unreadable"):
        StateSpaceBuilder(starts_per_level=20, max_levels=1, seed=1).fit(runner, checkpoint=ckpt)
