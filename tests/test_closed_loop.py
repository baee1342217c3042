"""Closed loop: fast (exact features) and with vision in the loop (rendered frames)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from lfe_tools.rollouts.closed_loop import run_map_fast
from lfe_tools.rollouts.episodes import EpisodeSpec, run_episodes
from lfe_tools.rollouts.policy_eval import run_policy_fast
from lfe_tools.rollouts.runners import FastTrialRunner, RenderedTrialRunner
from lfe_vision.actions import Action
from lfe_vision.baselines.reference import AlwaysForward
from lfe_vision.evaluation import summarize_episodes, wilson_interval
from lfe_vision.states.builder import StateSpaceBuilder
from lfe_vision.states.statemap import State, StateMap
from sim_render import PlacementSampler, SceneConfig
from sim_render.sim import Outcome


@pytest.fixture(scope="module")
def small_map():
    runner = FastTrialRunner()
    try:
        return StateSpaceBuilder(starts_per_level=80, max_levels=2, seed=1).fit(runner).state_map_
    finally:
        runner.close()


def test_wilson_interval_by_hand():
    from scipy.stats import binomtest

    for k, n in ((83, 100), (3, 40), (299, 300)):
        ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert wilson_interval(k, n) == pytest.approx((ref.low, ref.high), abs=1e-6)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    s = summarize_episodes(["SCORED", "TIMEOUT", "SCORED"], [10, 600, 20])
    assert (
        s["success_rate"] == pytest.approx(2 / 3)
        and s["mean_steps"] == 15
        and s["failure_causes"] == {"TIMEOUT": 1}
    )


@pytest.fixture(scope="module")
def full_map():
    """Four levels on the full visible range: a map that does more than go straight."""
    runner = FastTrialRunner()
    try:
        return (
            StateSpaceBuilder(
                starts_per_level=60,
                max_levels=4,
                difficulty_schedule=[("visible", 0.0, 1.0)] * 4,
                seed=1,
            )
            .fit(runner)
            .state_map_
        )
    finally:
        runner.close()


#: Hard ``visible`` starts, where going straight is clearly not enough (measured on the 16
#: placements of seed 10 below: FF scores 3/16, ``full_map`` 9/16 on exact features).
HARD = (0.5, 1.0)


@pytest.mark.slow
def test_learned_map_beats_always_forward_in_closed_loop(full_map):
    """Four levels of the builder score clearly more than FF alone from the same placements.

    (Two small levels on easy starts learn only "go straight", which FF already does: 100 %
    both; so the check is on the full visible range, where FF scores about 57 %.)
    """
    cfg = SceneConfig()
    places = PlacementSampler(cfg, "visible").sample(200, seed=9)
    learned = run_map_fast(full_map, places, config=cfg)["success_rate"]
    forward = run_policy_fast(AlwaysForward(), places, config=cfg)["success_rate"]
    empty = run_map_fast(StateMap([]), places, config=cfg)["success_rate"]
    assert empty == 0.0  # a map with nothing learned does not shoot
    assert learned >= forward + 0.08, (learned, forward)  # about 3 standard errors at n = 200


@pytest.mark.slow
def test_vision_in_the_loop_matches_exact_features(full_map):
    """Rendered frames through perception give about the same success as exact features.

    On hard starts, where the map must turn: measured, FF scores 3/16 there, the map 9/16 on
    exact features and 9/16 with vision in the loop (the small easy map is pure FF: 2 FF
    states, 15/16 like FF itself on easy starts, so it could not tell).
    """
    cfg = SceneConfig()
    places = PlacementSampler(cfg, "visible", difficulty=HARD).sample(16, seed=10)
    forward = run_policy_fast(AlwaysForward(), places, config=cfg)["success_rate"]
    fast = run_map_fast(full_map, places, config=cfg)
    seen = run_episodes(EpisodeSpec(cfg, full_map.to_dict()), places, seed=3, workers=2)
    assert seen["episodes"] == 16
    assert abs(seen["success_rate"] - fast["success_rate"]) <= 0.25
    # At least 3 of 16 episodes more than FF (measured: 6 more).
    assert seen["success_rate"] >= forward + 3 / 16, (seen["success_rate"], forward)


def test_episodes_do_not_depend_on_worker_count(small_map):
    cfg = SceneConfig()
    places = PlacementSampler(cfg, "visible").sample(4, seed=12)
    spec = EpisodeSpec(cfg, small_map.to_dict())
    one = run_episodes(spec, places, seed=1, workers=1)["episodes_detail"]
    two = run_episodes(spec, places, seed=1, workers=2)["episodes_detail"]
    assert one == two


def test_rendered_runner_agrees_with_fast_runner():
    fast, rendered = FastTrialRunner(), RenderedTrialRunner()
    try:
        starts = fast.starts(12, seed=4, difficulty=(0.0, 0.3))
        actions = np.zeros(12, dtype=int)
        a = fast.run(starts, actions, target=None, verify=False, max_steps=120, seed=2)
        b = rendered.run(starts, actions, target=None, verify=False, max_steps=120, seed=2)
        assert (
            a.outcome == b.outcome
        ).mean() >= 0.8  # perception errors may flip a borderline trial
        # The perceived vectors of the first views are close to the exact ones.
        first_a, first_b = a.vectors[a.offsets[:-1]], b.vectors[b.offsets[:-1]]
        ok = np.isfinite(first_a).all(axis=1) & np.isfinite(first_b).all(axis=1)
        assert ok.mean() > 0.9
        assert np.median(np.abs(first_a[ok, :2] - first_b[ok, :2])) < 2.0
    finally:
        fast.close()
        rendered.close()


#: A map written out: FF with ball and goal ahead, a turn towards a ball off to either side
#: (log-size-relative-pos features; means near the turn states the builder learns).
TURNING_MAP = StateMap(
    [
        State(np.array([5.0, 0.0, 4.2, 0.0, 0.0]), np.eye(5) * 0.3, int(Action.FF), 1, 7.0),
        State(np.array([4.5, 1.3, 3.9, 0.6, 0.7]), np.eye(5) * 0.3, int(Action.FS), 2, 7.0),
        State(np.array([4.5, -0.7, 3.8, -0.4, -0.3]), np.eye(5) * 0.3, int(Action.SF), 2, 7.0),
    ]
)


def test_rendered_runner_coverage_check_sees_frames():
    """The builder's closed-loop coverage check on the rendered runner perceives frames.

    Its episodes follow the map as the fast runner's do; perception errors may flip a
    borderline episode, so most (not all) outcomes agree. The starts are hard ones where FF
    fails (so FF scores 0 on them by construction); measured on these 10, the map scores 4/10
    on both runners (agreement 10/10), while FF's outcomes agree with the map's on only 6/10.
    """
    fast, rendered = FastTrialRunner(), RenderedTrialRunner()
    try:
        pool = fast.starts(40, seed=21, difficulty=HARD)
        forward = run_policy_fast(AlwaysForward(), pool, config=fast.config)["outcome"]
        starts = [p for p, o in zip(pool, forward, strict=True) if o != Outcome.SCORED][:10]
        assert len(starts) == 10
        seen: list[np.ndarray] = []
        perceive = rendered.observe

        def recording(rng, rows):
            out = perceive(rng, rows)
            seen.append(np.abs(out[rows] - rendered.sim.ground_truth(rows).vectors))
            return out

        rendered.observe = recording
        a_scored, a_steps = fast.closed_loop(starts, TURNING_MAP, seed=5)
        b_scored, b_steps = rendered.closed_loop(starts, TURNING_MAP, seed=5)
        assert a_scored.shape == b_scored.shape == (10,)
        # FF (no map) would agree on the 1 - a_scored.mean() = 6/10 it also fails.
        assert (a_scored == b_scored).mean() >= 0.8
        assert (a_scored == b_scored).mean() > 1 - a_scored.mean()
        assert b_scored.sum() >= 2  # FF: 0 of these by construction
        # The frames, not exact features, drove it: perceived vectors differ from the truth.
        errors = np.concatenate(seen)
        assert len(errors) >= b_steps.sum() and np.nanmax(errors) > 0.01
    finally:
        fast.close()
        rendered.close()


def run_lfe(*args, timeout=600):
    res = subprocess.run(
        [sys.executable, "-m", "lfe_tools.cli.lfe", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert res.returncode == 0, res.stderr
    return res


@pytest.mark.slow
def test_build_states_and_replay_tools(tmp_path):
    out = tmp_path / "map.json"
    res = run_lfe(
        "build-states", "--starts", "40", "--max-levels", "2", "--out", str(out), "--json"
    )
    assert "level 1:" in res.stderr  # progress as it goes
    summary = json.loads(res.stdout[res.stdout.index("{") :])
    assert summary["n_states"] >= 1 and summary["search_steps"] > 0
    rrd = tmp_path / "replay.rrd"
    res = run_lfe(
        "replay",
        "--state-map",
        str(out),
        "--episodes",
        "4",
        "--workers",
        "1",
        "--json",
        "--rrd",
        str(rrd),
        "--record",
        "1",
    )
    got = json.loads(res.stdout)
    for key in ("success_rate", "ci95", "n_states", "mean_steps", "failure_causes"):
        assert key in got
    # What chose the actions: the map alone, with the config it records.
    shares = [got[k] for k in ("state_share", "hold_share", "fallback_share")]
    assert sum(shares) == pytest.approx(1.0) and got["fallback_share"] == 0.0
    assert got["policy_source"] == "map" and got["policy_config"]["fallback"] == "map"
    assert got["uses_rule"] is False
    # The ablation: the same map with our rule, said so in the summary.
    rule = tmp_path / "line_up.json"
    rule.write_text(json.dumps({"fallback": "line_up", "hold_unknown": 0}))
    res = run_lfe(
        "replay", "--state-map", str(out), "--episodes", "2", "--workers", "1", "--json",
        "--placements", "anywhere", "--policy", str(rule),
    )  # fmt: skip
    ablation = json.loads(res.stdout)
    assert ablation["policy_source"] == "override" and ablation["uses_rule"] is True
    assert ablation["fallback_share"] > 0.0
    from rerun.chunk import RrdReader

    paths = {c.entity_path for c in RrdReader(str(rrd)).stream().to_chunks()}
    for want in (
        "/ep_000/camera",
        "/ep_000/features/ball_size",
        "/ep_000/state/index",
        "/ep_000/field/trajectory",
        "/states/slices",
    ):
        assert any(p.startswith(want) for p in paths), (want, sorted(paths)[:20])


def test_paired_ratio_is_the_median_of_back_to_back_pairs():
    from lfe_vision.evaluation import paired_ratio

    assert paired_ratio([1.0, 2.0, 2.0, 6.0, 4.0, 4.0]) == 2.0  # pairs 2, 3, 1
    assert paired_ratio([0.0, 5.0]) == 0.0 and paired_ratio([]) == 0.0
