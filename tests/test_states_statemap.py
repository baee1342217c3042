"""StateMap classification against a plain loop, overlaps, and exact save/load."""

import json

import numpy as np
import pytest

from lfe_vision.actions import Action
from lfe_vision.errors import StateMapError
from lfe_vision.features import Features
from lfe_vision.states.statemap import UNKNOWN, State, StateMap
from lfe_vision.states.transform import inverse_transform, transform


def random_map(rng, k=12):
    states = []
    for j in range(k):
        a = rng.standard_normal((5, 5)) * 0.3
        cov = a @ a.T + 0.05 * np.eye(5)
        mean = np.array([4.5, 0.0, 4.0, 0.0, 0.0]) + rng.standard_normal(5) * 0.4
        states.append(
            State(mean, cov, int(rng.integers(0, 9)), 1 + j % 3, float(rng.uniform(3, 7)))
        )
    return StateMap(states, {"note": "test"})


def plain_classify(smap, X):
    out = []
    for z in transform(X):
        best, best_d = UNKNOWN, np.inf
        for j, s in enumerate(smap.states):
            if not np.isfinite(z).all():
                continue
            d = (z - s.mean) @ np.linalg.inv(s.covariance) @ (z - s.mean)
            if d <= s.boundary and d < best_d:
                best, best_d = j, d
        out.append(best)
    return np.array(out)


def test_classify_equals_plain_loop():
    rng = np.random.default_rng(1)
    smap = random_map(rng)
    z = np.array([4.5, 0.0, 4.0, 0.0, 0.0]) + rng.standard_normal((2000, 5)) * 0.6
    X = inverse_transform(z)
    X[::17, 2:] = np.nan  # goal not visible
    got = smap.classify(X)
    np.testing.assert_array_equal(got, plain_classify(smap, X))
    assert (got == UNKNOWN).any() and (got != UNKNOWN).any()
    assert (got[::17] == UNKNOWN).all()


def test_overlap_picks_smallest_delta():
    cov = np.eye(5) * 0.1
    near = State(np.zeros(5), cov, int(Action.FF), 1, 7.0)
    wide = State(np.full(5, 0.2), cov * 10, int(Action.SF), 2, 7.0)
    smap = StateMap([wide, near])
    x = inverse_transform(np.array([[0.05, 0.0, 0.0, 0.0, 0.0]]))
    d = smap.deltas(x)[0]
    assert (d <= 7).all()  # inside both
    assert smap.classify(x)[0] == int(np.argmin(d)) == 1
    f = Features.from_vector(x[0])
    assert smap.action_for(f) is Action.FF


def test_save_load_exact(tmp_path):
    smap = random_map(np.random.default_rng(2))
    path = smap.save(tmp_path / "map.json")
    back = StateMap.load(path)
    assert len(back) == len(smap) and back.metadata == smap.metadata
    for a, b in zip(smap.states, back.states, strict=True):
        np.testing.assert_array_equal(a.mean, b.mean)
        np.testing.assert_array_equal(a.covariance, b.covariance)
        assert (a.action, a.level, a.boundary) == (b.action, b.level, b.boundary)
    X = inverse_transform(np.random.default_rng(3).normal(4, 0.5, (300, 5)))
    np.testing.assert_array_equal(smap.classify(X), back.classify(X))


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("{not json", "corrupted"),
        (json.dumps({"format": "something-else"}), "not a state map: format 'something-else'"),
        (json.dumps({"format": "lfe-state-map", "version": 99}), "format version 99"),
        (
            json.dumps(
                {
                    "format": "lfe-state-map",
                    "version": 1,
                    "transform": "log-size-relative-pos-v1",
                    "states": [
                        {
                            "mean": [0, 0],
                            "covariance": [[1]],
                            "action": "FF",
                            "level": 1,
                            "boundary": 7,
                        }
                    ],
                }
            ),
            "has mean of shape",
        ),
    ],
)
def test_bad_files_raise(tmp_path, content, match):
    p = tmp_path / "bad.json"
    p.write_text(content)
    with pytest.raises(StateMapError, match=match):
        StateMap.load(p)


def test_missing_file_raises(tmp_path):
    with pytest.raises(StateMapError, match="cannot read state map"):
        StateMap.load(tmp_path / "nope.json")


def test_transform_round_trip():
    X = np.array([[120.0, -30.0, 80.0, 40.0, 0.2], [20.0, 5.0, 300.0, -100.0, -1.0]])
    np.testing.assert_allclose(inverse_transform(transform(X)), X)
