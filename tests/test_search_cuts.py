"""Search spent where it pays: coverage checks that rerun only what changed, a level's pilot.

A coverage check after a level reruns only the episodes whose course the new states change
(``FastTrialRunner.closed_loop_log``): checked against full runs of the same map (same
outcomes, periods and logs, fewer episodes run, every period run recounted in the simulator)
and, in a build, against a build without reuse (the same map, the same coverage figures,
fewer periods). A level's pilot abandons a level that can add nothing after a quarter of its
trials, and a level whose pilot succeeds goes on to all of its trials. A stored trial whose
vectors enter a state found later becomes a positive without being run again, also after a
resume. A verification locked in a loop that repeats ends at once, and only such a one:
checked against the same trials run to their end.
"""

import numpy as np
import pytest
from conftest import count_stepped

from lfe_tools.rollouts.policy_eval import run_policy_fast
from lfe_vision.actions import N_ACTIONS, Action
from lfe_vision.control import MapPolicy, PolicyConfig
from lfe_vision.states import runner as proto
from lfe_vision.states.builder import StateSpaceBuilder
from lfe_vision.states.statemap import StateMap
from sim_render.sim import Outcome

NAN = np.nan
SMALL = dict(
    starts_per_level=12,
    max_levels=3,
    min_points=10,
    min_trials=2,
    coverage_samples=20,
    coverage_target=1.0,
    difficulty_schedule=(("visible", 0, 0.4), ("visible", 0, 1), ("turned", 0, 0.5)),
)


@pytest.fixture(scope="module")
def runner():
    from lfe_tools.rollouts.runners import FastTrialRunner

    r = FastTrialRunner()
    yield r
    r.close()


@pytest.fixture(scope="module")
def small_build(runner):
    return StateSpaceBuilder(**SMALL).fit(runner)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


def test_a_reused_check_equals_a_full_run_of_the_new_map(runner, small_build):
    smap = small_build.state_map_
    assert len(set(smap.levels)) >= 2, "the build should give states of several levels"
    first = StateMap([s for s in smap.states if s.level == min(smap.levels)], smap.metadata)
    starts = runner.starts(40, seed=5, difficulty=(0.0, 1.0), kind="visible")
    starts += runner.starts(40, seed=6, difficulty=(0.0, 1.0), kind="anywhere")
    old, ran_old = runner.closed_loop_log(starts, first, seed=3)
    assert ran_old.all()  # nothing to reuse: every episode runs
    # Independent of the runner's log: the evaluation loop on its own simulator.
    direct = run_policy_fast(MapPolicy(smap, runner.policy_config), starts, seed=3)
    scored, steps = direct["outcome"] == int(Outcome.SCORED), direct["steps"]
    full, _ = runner.closed_loop_log(starts, smap, seed=3)
    stepped = count_stepped(runner)
    try:
        reused, ran = runner.closed_loop_log(starts, smap, seed=3, previous=old)
    finally:
        del runner.sim.step  # the counting wrapper is an instance attribute
    np.testing.assert_array_equal(reused.scored, scored)
    np.testing.assert_array_equal(reused.steps, steps)
    # The same course, period by period, while each episode ran (after its end what the
    # policy would do no longer moves anything).
    np.testing.assert_array_equal(reused.active, full.active)
    on = full.active
    assert _same(reused.seen[on], full.seen[on])
    np.testing.assert_array_equal(reused.actions[on], full.actions[on])
    assert 0 < ran.sum() < len(starts), "some episodes change course, not all"
    assert sum(stepped) == int(steps[ran].sum())  # only the rerun episodes moved the robot
    # An episode reused is one whose course the new map leaves alone.
    same = ~ran
    assert (reused.steps[same] == old.steps[same]).all()
    assert (reused.scored[same] == old.scored[same]).all()


def test_a_build_reusing_its_checks_gives_the_same_map_for_fewer_periods(runner, small_build):
    plain = StateSpaceBuilder(**SMALL, reuse_checks=False).fit(runner)
    a, b = small_build, plain
    assert [s.to_dict() for s in a.state_map_.states] == [s.to_dict() for s in b.state_map_.states]
    for ra, rb in zip(a.report_, b.report_, strict=True):
        assert (ra.coverage, ra.coverage_anywhere, ra.kept) == (
            rb.coverage,
            rb.coverage_anywhere,
            rb.kept,
        )
        assert ra.coverage_steps <= rb.coverage_steps
    assert a.coverage_steps_ < b.coverage_steps_
    assert a.search_steps_ == b.search_steps_ - (b.coverage_steps_ - a.coverage_steps_)


# -- the pilot, on constructed trials ------------------------------------------------------------
class _MadeUpRunner:
    """What the builder asks a runner besides its trials: numbered starts with nothing in view,
    and coverage checks where more states score from more starts (a level with states is kept).
    """

    policy_config = PolicyConfig()

    def __init__(self) -> None:
        self.trials_asked: list[int] = []
        self.checks = 0

    def starts(self, n, *, seed, difficulty, kind):
        return list(range(n))

    def start_vectors(self, starts):
        return np.full((len(starts), 5), NAN)

    def start_sides(self, starts):
        return np.zeros(len(starts), int), np.zeros(len(starts), int)

    def closed_loop(self, starts, target, *, seed):
        self.checks += 1
        n = len(starts)
        return np.arange(n) < min(n, 2 * len(target)), np.full(n, 10)


class _LevelRunner(_MadeUpRunner):
    """Made-up trials: FF scores from every start of level 1; later levels as ``later`` says.

    ``later="nothing"``: every trial fails (a level that can add nothing); ``"works"``: the
    trials of BF succeed from every start, with vectors in a cluster of their own.
    """

    def __init__(self, later: str) -> None:
        super().__init__()
        self.later = later

    def run(self, starts, actions, *, target, verify, max_steps, seed, partial):
        self.trials_asked.append(len(starts))
        rng = np.random.default_rng(seed)
        n, rows = len(starts), 6
        level_one = target is None
        win = Action.FF if level_one else Action.BF
        centre = (
            np.array([30.0, 0.0, 100.0, 0.0, 0.0])
            if level_one
            else np.array([10.0, 80.0, 40.0, -90.0, 0.3])
        )
        ok = (actions == int(win)) & (level_one or self.later == "works")
        vectors = centre * (1 + 0.05 * rng.standard_normal((n * rows, 5)))
        return proto.TrialResults(
            actions=np.asarray(actions),
            outcome=np.where(ok, proto.OK, proto.FAILED),
            steps=np.full(n, rows),
            verify_steps=np.zeros(n, dtype=np.int64),
            offsets=np.arange(n + 1) * rows,
            vectors=vectors,
        )


@pytest.mark.parametrize("later", ["nothing", "works"])
def test_a_pilot_abandons_only_a_level_that_adds_nothing(later):
    runner = _LevelRunner(later)
    b = StateSpaceBuilder(
        starts_per_level=40, max_levels=2, min_points=10, min_trials=3, coverage_samples=5,
        pilot_share=0.25,
        difficulty_schedule=(("visible", 0, 1),),
    ).fit(runner)  # fmt: skip
    full = 40 * N_ACTIONS
    assert runner.trials_asked[0] == full  # level 1 has no pilot: nothing to compare with
    second = b.report_[1]
    if later == "nothing":
        assert runner.trials_asked[1:] == [full // 4]  # a quarter, then no more
        assert second.abandoned and not second.kept and second.trials == full // 4
        assert second.states == [] and len(b.state_map_) == 1
    else:
        assert sum(runner.trials_asked[1:]) == full  # the pilot's trials and the rest's
        assert not second.abandoned and second.kept and second.trials == full
        assert [s["action"] for s in second.states] == ["BF"]
    ledger = second.ledger()
    parts = ("trial_steps", "verify_steps", "coverage_steps", "drive_steps")
    assert sum(ledger[k] for k in parts) == ledger["search_steps"]
    assert b.search_steps_ == sum(r.search_steps for r in b.report_)


def _path_results(actions, ok, paths) -> proto.TrialResults:
    """Made-up trials: one path of vectors per trial, successes where ``ok``, no verification."""
    lengths = np.array([len(p) for p in paths])
    return proto.TrialResults(
        actions=np.asarray(actions),
        outcome=np.where(ok, proto.OK, proto.FAILED),
        steps=lengths,
        verify_steps=np.zeros(len(paths), dtype=np.int64),
        offsets=np.concatenate([[0], np.cumsum(lengths)]),
        vectors=np.concatenate(paths),
    )


class _TwoStatesRunner(_MadeUpRunner):
    """Level 2 fits two states: SF (8 rows a trial, starts 20-39) and BF (6 rows, starts 0-19),
    in clusters of their own. The coverage check scores worse with an SF state in the map and
    better with more other states, so SF with BF lowers the success and BF alone raises it."""

    X, Y = np.array([10.0, 80.0, 40.0, -90.0, 0.3]), np.array([20.0, -80.0, 60.0, 90.0, -0.3])
    FF, D = np.array([30.0, 0.0, 100.0, 0.0, 0.0]), np.array([5.0, 150.0, 20.0, 150.0, 0.5])

    def run(self, starts, actions, *, target, verify, max_steps, seed, partial):
        self.trials_asked.append(len(starts))
        rng = np.random.default_rng(seed)
        paths, ok = [], []
        for start, action in zip(starts, actions, strict=True):
            if target is None:
                good, path = action == Action.FF, [self.FF] * 6
            elif start < 20:
                good, path = action == Action.BF, [self.X] * 6
            else:
                good, path = action == Action.SF, [self.Y] * 8
            path = path if good else [self.D] * 6
            ok.append(good)
            paths.append(np.array(path) * (1 + 0.05 * rng.standard_normal((len(path), 5))))
        return _path_results(actions, ok, paths)

    def closed_loop(self, starts, target, *, seed):
        self.checks += 1
        n, acts = len(starts), [Action(s.action) for s in target.states]
        good = 2 * sum(a is not Action.SF for a in acts) - 3 * (Action.SF in acts)
        return np.arange(n) < good, np.full(n, 10)


@pytest.mark.parametrize("keep_states", [False, True])
def test_keep_states_keeps_the_states_of_a_level_that_do_not_lower_the_success(keep_states):
    runner = _TwoStatesRunner()
    b = StateSpaceBuilder(
        starts_per_level=40, max_levels=2, min_points=10, min_trials=3, coverage_samples=5,
        keep_states=keep_states, difficulty_schedule=(("visible", 0, 1),),
    ).fit(runner)  # fmt: skip
    second = b.report_[1]
    fitted = {r["action"] for r in second.rejected} | {s["action"] for s in second.states}
    assert {"SF", "BF"} <= fitted, "level 2 should fit both states"
    if keep_states:  # SF (more positives) tried first and dropped, then BF kept
        assert second.kept and [s["action"] for s in second.states] == ["BF"]
        assert [Action(s.action).name for s in b.state_map_.states] == ["FF", "BF"]
        assert runner.checks == 1 + 1 + 2  # level 1; level 2 whole; SF, then BF
        assert second.closed_loop_score == 0.4  # 4 of the 10 coverage starts
    else:
        assert not second.kept and second.states == [] and len(b.state_map_) == 1
        assert runner.checks == 2
    assert second.coverage_steps == 10 * 10 * (runner.checks - 1)  # every check counted
    assert b.search_steps_ == sum(r.search_steps for r in b.report_)


# -- stored trials that now reach the grown target zone (reuse_trials) -----------------------------
class _StoredRunner(_MadeUpRunner):
    """Made-up trials over three levels, clusters A-D in the feature space.

    Level 1: FF scores from starts 0-29 (vectors in A); from starts 30-39 every action fails,
    BB's trials passing B (6 rows) then C (6 rows). Level 2: SF reaches the target from every
    start, through C. Level 3: every trial fails, in D. So BB over B is learned at level 3 only
    from level 1's stored trials, which now enter level 2's state in C.
    """

    A, B = np.array([30.0, 0.0, 100.0, 0.0, 0.0]), np.array([12.0, 60.0, 40.0, 90.0, 0.2])
    C, D = np.array([15.0, -60.0, 50.0, -90.0, -0.2]), np.array([5.0, 150.0, 20.0, 150.0, 0.5])

    def __init__(self) -> None:
        super().__init__()
        self.stored_paths: list[np.ndarray] = []  # level 1's BB trials from starts 30-39

    def run(self, starts, actions, *, target, verify, max_steps, seed, partial):
        self.trials_asked.append(len(starts))
        level = 1 if target is None else len(target) + 1
        rng = np.random.default_rng(seed)
        ok, paths = [], []
        for start, action in zip(starts, actions, strict=True):
            if level == 1 and start < 30:
                good = action == Action.FF
                path = [self.A] * 6 if good else [self.D] * 6
            elif level == 1:
                good, path = False, [self.B] * 6 + [self.C] * 6 if action == Action.BB else [self.D] * 6
            elif level == 2:
                good = action == Action.SF
                path = [self.C] * 6 if good else [self.D] * 6
            else:
                good, path = False, [self.D] * 6
            ok.append(good)
            paths.append(np.array(path) * (1 + 0.05 * rng.standard_normal((len(path), 5))))
            if level == 1 and start >= 30 and action == Action.BB:
                self.stored_paths.append(paths[-1])
        return _path_results(actions, ok, paths)


@pytest.mark.parametrize("reuse", [False, True])
def test_a_stored_trial_that_now_ends_in_a_new_state_becomes_a_positive(reuse):
    runner = _StoredRunner()
    b = StateSpaceBuilder(
        starts_per_level=40, max_levels=3, min_points=10, min_trials=3, coverage_samples=5,
        difficulty_schedule=(("visible", 0, 1),), reuse_trials=reuse,
    ).fit(runner)  # fmt: skip
    assert runner.trials_asked == [40 * N_ACTIONS] * 3  # no trial run again for the reuse
    levels = [[(s["action"], s["key"]) for s in r.states] for r in b.report_]
    assert levels[:2] == [[("FF", "both")], [("SF", "both")]]
    third = b.report_[2]
    assert third.trial_steps == 40 * N_ACTIONS * 6 and third.verify_steps == 0
    if not reuse:
        assert levels[2] == [] and third.reused_trials == 0
        return
    # Starts 30-39 had no success at level 1: their 90 trials are fitted again at level 3, and
    # the 10 BB trials, cut before their first vector in a state of levels 1-2 (SF's, in C:
    # the 7th of 12, or later where noise puts the 7th outside), are its positives.
    assert third.reused_trials == 10 * N_ACTIONS and third.reused_successes == 10
    assert levels[2] == [("BB", "both")]
    zone = StateMap(b.state_map_.states[:2])
    cut = [int(np.argmax(zone.classify(p) >= 0)) for p in runner.stored_paths]
    assert len(cut) == 10 and all(6 <= c < 12 for c in cut)
    assert third.states[0]["points"] == sum(cut) and third.states[0]["trials"] == 10
    inside = b.state_map_.classify(np.array([_StoredRunner.B, _StoredRunner.C]))
    assert [Action(b.state_map_.states[i].action).name for i in inside] == ["BB", "SF"]
    # Nothing moved for them: the level's steps are its own trials' and its check's.
    assert third.search_steps == third.trial_steps + third.coverage_steps + third.drive_steps
    assert b.params()["reuse_trials"] is True and "reuse_trials" not in StateSpaceBuilder().params()


class _Stop(Exception):
    pass


def test_stored_trials_survive_an_interrupt(tmp_path):
    """Stopped after level 2 and resumed, the build reuses level 1's stored trials as before."""
    settings = dict(
        starts_per_level=40, max_levels=3, min_points=10, min_trials=3, coverage_samples=5,
        difficulty_schedule=(("visible", 0, 1),), reuse_trials=True,
    )  # fmt: skip
    whole = StateSpaceBuilder(**settings).fit(_StoredRunner())
    ckpt = tmp_path / "map.partial.json"

    def stop_at_level_3(line):
        if line.startswith("level 3:"):  # level 2 is finished and saved by now
            raise _Stop

    with pytest.raises(_Stop):
        StateSpaceBuilder(**settings, progress=stop_at_level_3).fit(_StoredRunner(), checkpoint=ckpt)
    resumed = StateSpaceBuilder(**settings).fit(_StoredRunner(), checkpoint=ckpt)
    assert resumed.report_[2].reused_successes == whole.report_[2].reused_successes == 10
    assert resumed.state_map_.to_dict()["states"] == whole.state_map_.to_dict()["states"]


def test_a_cycle_watch_finds_a_loop_that_repeats_and_nothing_else():
    """A signature that repeats every 10 periods is found after the window; one that drifts
    by 1e-5 a period is not, and periods outside the watched loop are never compared."""
    from lfe_tools.rollouts.cycles import WINDOW, CycleWatch

    t = np.arange(200)
    loop = np.c_[np.sin(2 * np.pi * t / 10), np.cos(2 * np.pi * t / 10)]
    loop[:25] += np.linspace(1.0, 0.1, 25)[:, None]  # not periodic before period 25
    drift = loop + 1e-5 * t[:, None]
    watch = CycleWatch(3)
    found = np.full(3, -1)
    for i in range(len(t)):
        counting = np.array([True, True, i % 50 != 0])  # the third leaves the loop now and then
        sig = np.stack([loop[i], drift[i], loop[i]])
        hit = watch.update(sig, counting)
        found[(found < 0) & hit] = i
    # Periods 25.. repeat those 10 earlier from period 35 on; the window's last one is 35 + 29.
    assert found[0] == 35 + WINDOW - 1
    assert found[1] == -1
    # Out of the loop at period 50 (and 0): periods before it are not compared, so the loop
    # is found only once 10 + 30 periods of it followed.
    assert found[2] == 50 + 10 + WINDOW


def _every_action_from(starts: dict, target, **runner_settings) -> proto.TrialResults:
    """Trials of every action from ``runner.starts(**starts)``, verified against ``target``."""
    from lfe_tools.rollouts.runners import FastTrialRunner

    r = FastTrialRunner(**runner_settings)
    try:
        starts = r.starts(**starts)
        return r.run(
            [s for s in starts for _ in range(N_ACTIONS)],
            np.tile(np.arange(N_ACTIONS), len(starts)),
            target=target,
            verify=True,
            seed=4,
            partial=True,
        )
    finally:
        r.close()


def _early_committed_map() -> StateMap:
    """The committed map's levels 1-5: trials from ``orbit`` starts lock it into loops."""
    from lfe_tools.experiments.demo import COMMITTED

    smap = StateMap.load(COMMITTED["memoryless"])
    return StateMap([s for s in smap.states if s.level <= 5], smap.metadata)


def test_cut_cycles_end_only_verifications_that_would_time_out():
    """Independent truth: the same trials without the cut. Every verification the cut ends
    (``VERIFY_CYCLED``) fails at the episode's step limit when run to the end, every other
    trial ends the same, and the cut saves periods."""
    from sim_render.config import SceneConfig

    early = _early_committed_map()
    orbit = dict(n=30, seed=11, kind="orbit", difficulty=(0.0, 0.5))
    cut, full = (
        _every_action_from(orbit, early, cut_cycles=c, verify_lost_steps=0) for c in (True, False)
    )
    limit = SceneConfig().max_steps
    cycled = cut.outcome == proto.VERIFY_CYCLED
    assert cycled.sum() >= 10, "these trials should lock the early map into loops"
    np.testing.assert_array_equal(full.outcome[cycled], proto.VERIFY_FAILED)
    np.testing.assert_array_equal((full.steps + full.verify_steps)[cycled], limit)
    np.testing.assert_array_equal(cut.outcome[~cycled], full.outcome[~cycled])
    np.testing.assert_array_equal(cut.verify_steps[~cycled], full.verify_steps[~cycled])
    np.testing.assert_array_equal(cut.success, full.success)
    assert cut.verify_steps.sum() < full.verify_steps.sum() - 20 * cycled.sum()


def test_verifications_that_lose_the_ball_end_only_where_they_would_fail():
    """Independent truth: the same trials with no ball-lost cut. Every verification the cut
    ends (``VERIFY_LOST``) fails when run to the end, every other trial ends the same after as
    many periods, and the cut saves periods."""
    from lfe_tools.rollouts.runners import VERIFY_LOST_STEPS

    early = _early_committed_map()
    orbit = dict(n=20, seed=11, kind="orbit", difficulty=(0.0, 0.5))
    cut, full = (
        _every_action_from(orbit, early, cut_cycles=False, verify_lost_steps=n)
        for n in (VERIFY_LOST_STEPS, 0)
    )
    lost = cut.outcome == proto.VERIFY_LOST
    assert lost.sum() >= 10, "these trials should lose the ball in their verification"
    assert full.success.sum() >= 50, "and many should score: the cut must leave them alone"
    assert not full.success[lost].any()
    assert (full.verify_steps[lost] > cut.verify_steps[lost]).all()
    np.testing.assert_array_equal(cut.outcome[~lost], full.outcome[~lost])
    np.testing.assert_array_equal(cut.verify_steps[~lost], full.verify_steps[~lost])
    np.testing.assert_array_equal(cut.success, full.success)


def test_the_ball_lost_cut_leaves_a_slow_success_that_a_tighter_one_would_cut():
    """A success that had the ball out of view for more than 60 periods (anywhere starts, the
    whole committed map) still scores with ``VERIFY_LOST_STEPS``; a cut at 60 would lose it."""
    from lfe_tools.experiments.demo import COMMITTED
    from lfe_tools.rollouts.runners import VERIFY_LOST_STEPS

    smap = StateMap.load(COMMITTED["memoryless"])
    anywhere = dict(n=20, seed=11, kind="anywhere")
    scored = {
        n: _every_action_from(anywhere, smap, cut_cycles=False, verify_lost_steps=n).success
        for n in (0, VERIFY_LOST_STEPS, 60)
    }
    np.testing.assert_array_equal(scored[VERIFY_LOST_STEPS], scored[0])
    assert scored[60].sum() < scored[0].sum()
