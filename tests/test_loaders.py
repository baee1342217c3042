"""Every loader validates what it loads: a corrupted file is the loader's own error, naming the
file, the field and the value; through the CLI it is one line on stderr and exit code 2."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from lfe_vision.actions import Action
from lfe_vision.baselines.peers import PeerPolicy, PeerPolicyError
from lfe_vision.baselines.qpolicy import QTableError, QTablePolicy
from lfe_vision.errors import ConfigError, DatasetError, StateMapError
from lfe_vision.perception.config import PerceptionConfig, load_smoothing
from lfe_vision.states.statemap import State, StateMap

NAN, INF = float("nan"), float("inf")


def good_map() -> dict:
    cov = (np.eye(5) * 0.1).tolist()
    states = [State(np.full(5, 0.5), np.asarray(cov), int(Action.FF), 1, 7.0)]
    return StateMap(states, {"note": "t"}).to_dict()


def good_qtable() -> dict:
    from lfe_vision.baselines import handmade

    q = np.zeros((handmade.N_STATES, 9))
    return QTablePolicy(q=q, thresholds=handmade.Thresholds(), persist=1).to_dict()


def good_peer() -> dict:
    return PeerPolicy("ppo", "features", b"zip-bytes").to_dict()


def state(**change):
    def edit(d):
        d["states"][0].update(change)

    return edit


def put(key, value):
    def edit(d):
        d[key] = value

    return edit


# (name, good document, edit, error type, field the message must name)
CASES = [
    ("map-nan-mean", good_map, state(mean=[NAN] * 5), StateMapError, "mean"),
    ("map-inf-mean", good_map, state(mean=[INF] * 5), StateMapError, "mean"),
    ("map-string-mean", good_map, state(mean=["5.37"] * 5), StateMapError, "mean"),
    ("map-inf-boundary", good_map, state(boundary=INF), StateMapError, "boundary"),
    ("map-zero-boundary", good_map, state(boundary=0), StateMapError, "boundary"),
    ("map-string-boundary", good_map, state(boundary="7"), StateMapError, "boundary"),
    ("map-nan-cov", good_map, state(covariance=[[NAN] * 5] * 5), StateMapError, "covariance"),
    (
        "map-non-pd-cov",
        good_map,
        state(covariance=(-np.eye(5)).tolist()),
        StateMapError,
        "positive definite",
    ),
    (
        "map-asymmetric-cov",
        good_map,
        state(covariance=(np.eye(5) + np.triu(np.ones((5, 5)), 1)).tolist()),
        StateMapError,
        "symmetric",
    ),
    ("map-wrong-shape", good_map, state(mean=[0.0, 0.0]), StateMapError, "mean of shape"),
    ("map-unknown-action", good_map, state(action="XX"), StateMapError, "action"),
    ("map-action-99", good_map, state(action=99), StateMapError, "action"),
    ("map-level-0", good_map, state(level=0), StateMapError, "level"),
    ("map-level-float", good_map, state(level=1.5), StateMapError, "level"),
    ("map-unknown-key", good_map, state(key="sideways"), StateMapError, "key"),
    ("map-version", good_map, put("version", 99), StateMapError, "version 99"),
    ("map-format", good_map, put("format", "other"), StateMapError, "format 'other'"),
    ("map-states-not-list", good_map, put("states", 3), StateMapError, "states"),
    ("q-nan", good_qtable, lambda d: d["q"][0].__setitem__(0, NAN), QTableError, "q"),
    ("q-string", good_qtable, lambda d: d["q"][0].__setitem__(0, "1"), QTableError, "q"),
    ("q-n-actions", good_qtable, put("n_actions", 7), QTableError, "n_actions"),
    ("q-shape", good_qtable, lambda d: d["q"].pop(), QTableError, "shape"),
    ("q-version", good_qtable, put("version", 99), QTableError, "version 99"),
    ("peer-learner", good_peer, put("learner", "sac"), PeerPolicyError, "learner"),
    ("peer-learner-type", good_peer, put("learner", 3), PeerPolicyError, "learner"),
    ("peer-observation", good_peer, put("observation", "sonar"), PeerPolicyError, "observation"),
    ("peer-base64", good_peer, put("model_zip_b64", "@@@"), PeerPolicyError, "model_zip_b64"),
    ("peer-scale", good_peer, put("obs_scale", ["1"] * 9), PeerPolicyError, "obs_scale"),
    ("peer-repeat", good_peer, put("action_repeat", 0), PeerPolicyError, "action_repeat"),
    ("peer-config", good_peer, put("config", 3), PeerPolicyError, "config"),
]

LOADERS = {
    StateMapError: StateMap.load,
    QTableError: QTablePolicy.load,
    PeerPolicyError: PeerPolicy.load,
}


def write(tmp_path: Path, doc: dict, name: str = "bad.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(doc))  # NaN / Infinity as JSON's extension, as Python writes
    return path


@pytest.mark.parametrize(
    ("name", "good", "edit", "error", "field"), CASES, ids=[c[0] for c in CASES]
)
def test_corrupted_file(tmp_path, name, good, edit, error, field):
    doc = copy.deepcopy(good())
    LOADERS[error](write(tmp_path, doc, "good.json"))  # the unedited file loads
    edit(doc)
    path = write(tmp_path, doc)
    with pytest.raises(error) as exc:
        LOADERS[error](path)
    assert type(exc.value) is error
    assert str(path) in str(exc.value) and field in str(exc.value)


@pytest.mark.parametrize("error", list(LOADERS))
@pytest.mark.parametrize("content", ["", '{"format": "lfe-state', "[1, 2]"])
def test_truncated_or_foreign_json(tmp_path, error, content):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(error, match="bad.json"):
        LOADERS[error](path)


@pytest.mark.parametrize("error", list(LOADERS))
def test_missing_file(tmp_path, error):
    with pytest.raises(error, match="missing.json: no such file"):
        LOADERS[error](tmp_path / "missing.json")


def test_kd_partition(tmp_path):
    from lfe_vision.baselines.kdtree import KdLearner, KdStates

    rng = np.random.default_rng(0)
    x = np.column_stack(
        [
            rng.uniform(20, 100, 200),
            rng.uniform(-200, 200, 200),
            rng.uniform(20, 100, 200),
            rng.uniform(-200, 200, 200),
            rng.uniform(-1, 1, 200),
        ]
    )
    kd = KdLearner().fit(x, rng.integers(0, 9, 200), np.ones(200, int)).states_
    good = kd.to_dict()
    KdStates.from_dict(good, "kd.json")
    for part, name, value, field in [
        ("nodes", "threshold", NAN, "nodes.threshold"),
        ("states", "lo", "1", "states.lo"),
        ("states", "level", 0, "states.level"),
        ("states", "action", "XX", "states.action"),
    ]:
        d = copy.deepcopy(good)
        col = d[part][name]
        if isinstance(col[0], list):
            col[0][0] = value
        else:
            col[0] = value
        with pytest.raises(StateMapError, match=field):
            KdStates.load(write(tmp_path, d, "kd.json"))


@pytest.mark.parametrize(
    ("content", "field"),
    [
        ('{"grid_step": 3}', "grid_step"),
        ('{"min_ball_area": NaN}', "min_ball_area"),
        ('{"smoothing": {"process_var": "4"}}', "process_var"),
        ('{"version": 9}', "version 9"),
        ('{"grid_st', "not JSON"),
    ],
)
def test_perception_config(tmp_path, content, field):
    path = tmp_path / "p.json"
    path.write_text(content)
    with pytest.raises(ConfigError) as exc:
        PerceptionConfig.load(path)
    assert str(path) in str(exc.value) and field in str(exc.value)


@pytest.mark.parametrize(
    ("content", "field"),
    [
        ('{"process_var": -1}', "process_var"),
        ('{"bogus": 1}', "bogus"),
        ("[1]", "JSON object"),
        ("{", "not JSON"),
    ],
)
def test_kalman_settings(tmp_path, content, field):
    path = tmp_path / "k.json"
    path.write_text(content)
    with pytest.raises(ConfigError) as exc:
        load_smoothing(path)
    assert str(path) in str(exc.value) and field in str(exc.value)
    assert load_smoothing(write(tmp_path, {"process_var": 2.0}, "ok.json")) == {"process_var": 2.0}


def test_dataset_indexing_and_open(tmp_path):
    from lfe_vision.dataset.reader import Dataset

    with pytest.raises(DatasetError, match="folder path, got None"):
        Dataset.open(None)
    with pytest.raises(DatasetError):
        Dataset.open(tmp_path / "nothing")
    ds = Dataset.__new__(Dataset)
    ds._episodes, ds.root = (), tmp_path
    with pytest.raises(DatasetError, match="episode 99 is out of range"):
        ds[99]
    with pytest.raises(DatasetError, match="must be an int, got 'x'"):
        ds["x"]


# -- the CLI: one line, exit code 2, before anything is rendered -----------------------------
def run_cli(capsys, argv):
    from lfe_tools.cli.lfe import main

    code = main(argv)
    err = capsys.readouterr().err
    return code, err


@pytest.mark.parametrize(
    "edit",
    [
        state(mean=[NAN] * 5),
        state(mean=["5.37"] * 5),
        state(boundary=INF),
        state(level=0),
        state(covariance=(-np.eye(5)).tolist()),
    ],
    ids=["nan-mean", "string-mean", "inf-boundary", "level-0", "non-pd"],
)
def test_cli_replay_bad_map(tmp_path, capsys, edit):
    doc = good_map()
    edit(doc)
    path = write(tmp_path, doc)
    code, err = run_cli(capsys, ["replay", "--state-map", str(path), "--episodes", "1"])
    assert code == 2 and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and str(path) in err


def test_cli_dataset_info_broken(tmp_path, capsys):
    (tmp_path / "dataset.json").write_text('{"format": "lfe-dat')
    code, err = run_cli(capsys, ["dataset", "info", str(tmp_path)])
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "dataset.json" in err


@pytest.mark.parametrize("content", [None, '{"process_var": "x"}'])
def test_cli_robustness_bad_kalman(tmp_path, capsys, content):
    kal = tmp_path / "missing.json"
    if content is not None:
        kal.write_text(content)
    smap = write(tmp_path, good_map(), "map.json")
    code, err = run_cli(
        capsys,
        [
            "robustness",
            "--state-map",
            str(smap),
            "--kalman",
            str(kal),
            "--out",
            str(tmp_path / "out"),
            "--quick",
        ],
    )
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert str(kal) in err


@pytest.mark.parametrize("which", ["map", "method", "policy"])
def test_cli_robustness_names_the_bad_file(tmp_path, capsys, which):
    """Every file lfe robustness reads is named in its error (a bad map was ``<dict>``)."""
    smap = write(tmp_path, good_map(), "map.json")
    argv = ["robustness", "--out", str(tmp_path / "out"), "--quick", "--base-only"]
    if which == "map":
        doc = good_map()
        state(mean=[NAN] * 5)(doc)
        bad = write(tmp_path, doc, "bad_map.json")
        argv += ["--state-map", str(bad)]
    elif which == "method":
        bad = write(tmp_path, {"format": "lfe-q-table", "version": 1}, "q.json")
        argv += ["--state-map", str(smap), "--methods", f"q={bad}"]
    else:
        bad = write(tmp_path, {"holdx": 1}, "policy.json")
        argv += ["--state-map", str(smap), "--policy", str(bad)]
    code, err = run_cli(capsys, argv)
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert str(bad) in err and "<dict>" not in err, err
    assert not (tmp_path / "out" / "cells").exists()  # refused before any episode
