"""Variants of the state builder: the Gaussian boundary rule and the kd-tree discretisation."""

import json

import numpy as np
import pytest
from scipy.stats import chi2

from lfe_vision.actions import Action
from lfe_vision.baselines.kdtree import (
    FORMAT,
    KdConfig,
    KdController,
    KdLearner,
    KdPolicy,
    KdStates,
)
from lfe_vision.control import PolicyConfig
from lfe_vision.errors import ConfigError, StateMapError
from lfe_vision.features import Features
from lfe_vision.policies import controller_from_dict
from lfe_vision.states.boundary import full_boundary
from lfe_vision.states.ellipsoid import ConcentrationEllipsoid
from lfe_vision.states.statemap import UNKNOWN
from lfe_vision.states.transform import inverse_transform, transform


# -- Gaussian boundary ------------------------------------------------------------------------
def test_full_boundaries():
    assert full_boundary("concentration", 5) == 7.0
    assert full_boundary("gaussian", 5, 0.9) == pytest.approx(9.2364, abs=1e-4)
    assert full_boundary("gaussian", 2, 0.5) == pytest.approx(2 * np.log(2))  # chi2(2) median


@pytest.mark.parametrize("quantile", [0.5, 0.9, 0.99])
def test_gaussian_boundary_holds_its_share_of_gaussian_samples(quantile):
    """Fitted to Gaussian samples, the boundary holds ``quantile`` of fresh samples."""
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5, 5))
    cov = a @ a.T + 0.5 * np.eye(5)
    mean = rng.normal(size=5)
    fit_x = rng.multivariate_normal(mean, cov, 20_000)
    test_x = rng.multivariate_normal(mean, cov, 20_000)
    e = ConcentrationEllipsoid(reg=0.0, boundary=full_boundary("gaussian", 5, quantile)).fit(fit_x)
    assert e.contains(test_x).mean() == pytest.approx(quantile, abs=0.01)
    # The concentration boundary m + 2 holds P(chi2(5) <= 7) of a Gaussian: 77.9 %.
    c = ConcentrationEllipsoid(reg=0.0).fit(fit_x)
    assert c.contains(test_x).mean() == pytest.approx(chi2.cdf(7.0, 5), abs=0.01)


def test_concentration_boundary_holds_all_of_a_uniform_ellipsoid():
    """The contrast: uniform samples in an ellipsoid lie inside the concentration boundary."""
    rng = np.random.default_rng(1)
    d = rng.normal(size=(20_000, 5))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x = d * rng.random((20_000, 1)) ** (1 / 5) * np.array([3.0, 2.0, 1.0, 0.5, 0.2])
    c = ConcentrationEllipsoid(reg=0.0).fit(x)
    assert c.contains(x).mean() > 0.98  # the rest lie just outside (sampling noise)
    assert c.mahalanobis(x).max() < 7.0 * 1.1


@pytest.mark.parametrize(
    ("kind", "q", "match"),
    [("box", 0.9, "boundary must be one of"), ("gaussian", 1.0, "gaussian_quantile must be in")],
)
def test_bad_boundary(kind, q, match):
    with pytest.raises(ConfigError, match=match):
        full_boundary(kind, 5, q)


def test_builder_gaussian_option(tmp_path):
    from lfe_tools.rollouts.runners import FastTrialRunner
    from lfe_vision.states.builder import StateSpaceBuilder

    runner = FastTrialRunner()
    try:
        with pytest.raises(ConfigError, match="boundary must be one of"):
            StateSpaceBuilder(boundary="uniform").fit(runner)
        b = StateSpaceBuilder(
            boundary="gaussian",
            starts_per_level=40,
            max_levels=1,
            min_points=10,
            seed=5,
            coverage_samples=20,
        ).fit(runner)
    finally:
        runner.close()
    full = chi2.ppf(0.9, 5)
    assert len(b.state_map_) >= 1
    for s in b.state_map_.states:
        assert s.boundary <= full + 1e-9
        assert s.stats["boundary_scale"] == pytest.approx(s.boundary / full, abs=1e-4)
    assert b.state_map_.metadata["builder"]["boundary"] == "gaussian"
    pos = b.positives_
    assert len(pos.vectors) == len(pos.actions) == len(pos.levels) > 0
    assert (pos.levels == 1).all() and len(pos.keys) == len(pos.actions)
    # Each kept vector shows exactly the components its view key says (NaN elsewhere).
    from lfe_vision.states.views import keys_of

    np.testing.assert_array_equal(keys_of(pos.vectors)[pos.keys == 0], 0)
    assert np.isfinite(pos.vectors[pos.keys == 0]).all()


# -- kd-tree discretisation -------------------------------------------------------------------
def _blobs(n=600, seed=0):
    """Three separated clusters in the transformed space, actions FF, SF, FS; back to features."""
    rng = np.random.default_rng(seed)
    centres = np.array(
        [[4.5, 0.0, 3.5, 0.0, 0.0], [4.0, 1.5, 3.0, 0.5, 0.2], [4.0, -1.5, 3.0, -0.5, -0.2]]
    )
    lab = np.repeat([int(Action.FF), int(Action.SF), int(Action.FS)], n // 3)
    z = centres[np.repeat(np.arange(3), n // 3)] + 0.1 * rng.normal(size=(n, 5))
    return inverse_transform(z), lab, z


def test_kd_leaves_respect_minimum_size_and_majority():
    x, a, _ = _blobs()
    rng = np.random.default_rng(3)
    noisy = a.copy()
    flip = rng.random(len(a)) < 0.1
    noisy[flip] = int(Action.BB)
    ks = KdLearner(KdConfig(min_leaf=25)).fit(x, noisy).states_
    leaf = ks.leaf_of_z(transform(x))
    assert (leaf >= 0).all()
    counts = np.bincount(leaf, minlength=len(ks))
    assert (counts >= 25).all() and (counts == ks.count).all()
    assert ((counts < 50) | (ks.purity == 1.0)).all()  # impure leaves: < 2 * min_leaf
    for j in range(len(ks)):  # each leaf's action is its points' majority (ties: lower id)
        labs = np.bincount(noisy[leaf == j], minlength=9)
        assert ks.action[j] == int(np.argmax(labs))
        assert ks.purity[j] == pytest.approx(labs.max() / labs.sum())
    # Training points are classified to their leaf and get its majority action.
    np.testing.assert_array_equal(ks.classify(x), leaf)
    maj = ks.action[leaf]
    assert (maj == a).mean() > 0.85  # mostly the clean label despite 10 % flips


def test_kd_pure_stop_and_count():
    x, a, _ = _blobs()
    pure = KdLearner(KdConfig(min_leaf=20)).fit(x, a).states_
    full = KdLearner(KdConfig(min_leaf=20, stop_pure=False)).fit(x, a).states_
    assert len(pure) < len(full)
    assert (pure.purity[pure.count >= 40] == 1.0).all()  # only pure nodes stay big
    assert (full.count < 40).all()
    assert 600 // 40 <= len(full) <= 600 // 20  # leaves of 20..39 points


def test_kd_box_rules():
    x, a, z = _blobs()
    far = inverse_transform(z.max(axis=0)[None] + 1.0)  # beyond every training vector
    nan = np.full((1, 5), np.nan)
    for box in ("cell", "points"):
        ks = KdLearner(KdConfig(min_leaf=20, box=box)).fit(x, a).states_
        assert ks.classify(far)[0] == UNKNOWN and ks.classify(nan)[0] == UNKNOWN
    # Two pure blobs 2 apart in z1: the root splits in the gap. Its middle lies in a cell,
    # but in neither blob's own box.
    rng = np.random.default_rng(2)
    z2 = np.r_[rng.normal(3.0, 0.1, (200, 5)), rng.normal(3.0, 0.1, (200, 5)) + [2, 0, 0, 0, 0]]
    a2 = np.repeat([int(Action.FF), int(Action.BB)], 200)
    cell = KdLearner(KdConfig(min_leaf=20, box="cell")).fit(inverse_transform(z2), a2).states_
    pts = KdLearner(KdConfig(min_leaf=20, box="points")).fit(inverse_transform(z2), a2).states_
    assert len(cell) == len(pts) == 2
    mid = inverse_transform(np.array([[4.0, 3.0, 3.0, 3.0, 3.0]]))
    assert cell.classify(mid)[0] != UNKNOWN and pts.classify(mid)[0] == UNKNOWN


def test_kd_round_trip_and_controller(tmp_path):
    x, a, _ = _blobs()
    ks = KdLearner(KdConfig(min_leaf=20)).fit(x, a, np.repeat([1, 2, 2], 200)).states_
    path = ks.save(tmp_path / "kd.json")
    back = KdStates.load(path)
    assert back.to_dict() == ks.to_dict()
    probe = _blobs(300, seed=9)[0]
    np.testing.assert_array_equal(back.classify(probe), ks.classify(probe))
    assert json.loads(path.read_text())["format"] == FORMAT == "lfe-kd-states"

    class Fixed:  # a perception stand-in returning fixed features
        def __init__(self, f):
            self.f = f

        def extract(self, frame):
            return self.f

    f = Features.from_vector(x[0])
    ctl = controller_from_dict(ks.to_dict(), Fixed(f))
    assert isinstance(ctl, KdController)
    ctl.reset()
    act, info = ctl.act(np.zeros((480, 512, 3), np.uint8))
    assert info["state"] == ks.classify(x[:1])[0] >= 0
    assert act == Action(ks.action[info["state"]]) == Action.FF
    assert info["reason"] == "state" and info["level"] == 1


def test_kd_policy_hysteresis_and_the_rule_ablation():
    x, a, _ = _blobs()
    ks = KdLearner(KdConfig(min_leaf=20)).fit(x, a).states_
    pol = KdPolicy(ks, PolicyConfig(fallback="line_up"))
    pol.reset(2)
    right = np.array([1, 1])
    acts, info = pol.act(x[[0, 250]], right, right)
    assert (info["state"] >= 0).all()
    np.testing.assert_array_equal(acts, ks.action[info["state"]])
    # Ball lost: hold for hold_unknown periods, then spin towards its last side (right: FB).
    lost = np.full((2, 5), np.nan)
    for _ in range(pol.config.hold_unknown):
        held, info = pol.act(lost, right, right)
        np.testing.assert_array_equal(held, acts)
        assert (info["reason"] == 1).all()
    fb, info = pol.act(lost, right, right)
    assert (fb == int(Action.FB)).all() and (info["reason"] == 2).all()
    # With no rule (the default) the leaves' actions are held instead: never 'fallback'.
    pol = KdPolicy(ks)
    pol.reset(2)
    acts, _ = pol.act(x[[0, 250]], right, right)
    for _ in range(pol.config.hold_unknown + 3):
        held, info = pol.act(lost, right, right)
        np.testing.assert_array_equal(held, acts)
        assert (info["reason"] == 1).all()


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.update(format="lfe-state-map"), "not a kd state file"),
        (lambda d: d.update(version=99), "format version 99"),
        (lambda d: d.update(transform="raw"), "feature transform"),
        (lambda d: d["nodes"].pop("left"), "nodes.left is missing"),
        (lambda d: d["nodes"]["left"].__setitem__(0, 0), "not a tree"),
        (lambda d: d["states"]["action"].__setitem__(0, "XX"), "unknown action 'XX'"),
        (lambda d: d["states"]["lo"].pop(), "boxes have shapes"),
    ],
)
def test_kd_bad_files(tmp_path, mutate, match):
    x, a, _ = _blobs()
    d = KdLearner(KdConfig(min_leaf=20)).fit(x, a).states_.to_dict()
    mutate(d)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    with pytest.raises(StateMapError, match=match):
        KdStates.load(path)


def test_kd_corrupted_file(tmp_path):
    x, a, _ = _blobs()
    path = KdLearner().fit(x, a).states_.save(tmp_path / "kd.json")
    path.write_text(path.read_text()[:-40])
    with pytest.raises(StateMapError, match="corrupted"):
        KdStates.load(path)
    with pytest.raises(StateMapError, match="cannot read"):
        KdStates.load(tmp_path / "missing.json")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"min_leaf": 0}, "min_leaf must be"), ({"box": "ball"}, "box must be"), ({"pad": -1}, "pad")],
)
def test_kd_bad_config(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        KdConfig(**kwargs)


def test_kd_policy_vectorised_equals_one_robot_at_a_time():
    """KdPolicy on n robots at once gives each robot what it gets alone."""
    x, a, _ = _blobs()
    ks = KdLearner(KdConfig(min_leaf=20)).fit(x, a, np.repeat([1, 2, 2], 200)).states_
    rng = np.random.default_rng(5)
    n, t = 6, 40
    seq = x[rng.integers(0, len(x), (t, n))]
    seq[rng.random((t, n)) < 0.2] = np.nan  # lost views
    sides = rng.choice([-1, 1], (t, n))
    batch = KdPolicy(ks)
    batch.reset(n)
    got = np.array([batch.act(seq[k], sides[k], sides[k])[0] for k in range(t)])
    for i in range(n):
        one = KdPolicy(ks)
        one.reset(1)
        alone = [
            one.act(seq[k, i : i + 1], sides[k, i : i + 1], sides[k, i : i + 1])[0][0]
            for k in range(t)
        ]
        np.testing.assert_array_equal(got[:, i], alone)


def test_generic_fast_eval_equals_a_plain_single_robot_loop():
    """run_policy_fast(MapPolicy(map)) equals SoccerSim.step, one robot at a time."""
    from lfe_tools.rollouts.policy_eval import run_policy_fast
    from lfe_vision.control import MapPolicy
    from lfe_vision.features import Side
    from lfe_vision.states.statemap import State, StateMap
    from sim_render import PlacementSampler, SceneConfig, SoccerSim

    _, _, z = _blobs()
    e = ConcentrationEllipsoid(reg=0.0).fit(z[:200])
    smap = StateMap([State(e.mean_, e.covariance_, int(Action.FF), 1, 7.0)])
    cfg = SceneConfig(max_steps=60)
    places = PlacementSampler(cfg, "visible").sample(8, seed=4)
    got = run_policy_fast(MapPolicy(smap), places, config=cfg, seed=2)
    sim = SoccerSim(cfg)
    for i, place in enumerate(places):
        features = sim.reset(place, seed=0)
        pol = MapPolicy(smap)
        pol.reset(1)
        ball = goal = int(Side.UNKNOWN)
        while True:
            v = features.vector()
            ball = int(Side.of(v[1])) if np.isfinite(v[1]) else ball
            goal = int(Side.of(v[3])) if np.isfinite(v[3]) else goal
            action, _ = pol.act(v[None], np.array([ball]), np.array([goal]))
            res = sim.step(int(action[0]))
            features = res.features
            if res.outcome.done:
                break
        assert (int(got["outcome"][i]), int(got["steps"][i])) == (int(res.outcome), sim.steps)
    assert 0.0 <= got["unknown_share"] <= 1.0
