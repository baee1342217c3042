"""The saved Q-table policy: exact round trip, clear errors, the controller on rendered frames."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from lfe_vision.actions import Action
from lfe_vision.baselines import handmade
from lfe_vision.baselines.qpolicy import QController, QPolicy, QTableError, QTablePolicy
from lfe_vision.errors import ConfigError, StateMapError
from lfe_vision.features import Features, Side
from lfe_vision.policies import controller_from_dict, load_policy_dict


@pytest.fixture()
def policy() -> QTablePolicy:
    rng = np.random.default_rng(7)
    return QTablePolicy(
        q=rng.random((319, 9)) / 3.0,
        thresholds=handmade.Thresholds(ball_pos=70.0),
        persist=3,
        visits=rng.integers(0, 50, (319, 9)),
        config={"learning_rate": 0.1},
        report={"search_steps": 123},
    )


def test_save_load_round_trip_is_exact(policy, tmp_path):
    path = policy.save(tmp_path / "q.json")
    back = QTablePolicy.load(path)
    np.testing.assert_array_equal(back.q, policy.q)
    np.testing.assert_array_equal(back.visits, policy.visits)
    assert back.thresholds == policy.thresholds and back.persist == 3
    assert back.config == policy.config and back.report == policy.report
    assert back.to_dict() == policy.to_dict()
    assert load_policy_dict(path)["format"] == "lfe-q-table"


def _write(tmp_path, text):
    p = tmp_path / "bad.json"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.update(format="lfe-state-map"), "format 'lfe-state-map'"),
        (lambda d: d.update(version=99), "version 99"),
        (lambda d: d.pop("q"), r"lacks \['q'\]"),
        (lambda d: d.update(q=d["q"][:-1]), r"shape \(319, 9\)"),
        (lambda d: d.update(q=[["x"] * 9] * 319), "q holds .x., not a number"),
        (lambda d: d["q"][3].__setitem__(2, float("nan")), "q holds nan, not a finite number"),
        (lambda d: d.update(thresholds={"ball_pos": -5}), "ball_pos"),
        (lambda d: d.update(persist=0), "persist"),
    ],
)
def test_corrupted_or_foreign_files_are_named(policy, tmp_path, mutate, match):
    d = policy.to_dict()
    mutate(d)
    path = _write(tmp_path, json.dumps(d))
    with pytest.raises(QTableError, match=match):
        QTablePolicy.load(path)


def test_unreadable_files(tmp_path):
    with pytest.raises(QTableError, match="not JSON"):
        QTablePolicy.load(_write(tmp_path, '{"format": "lfe-q-table", "q": [1, 2'))
    with pytest.raises(QTableError, match="no such"):
        QTablePolicy.load(tmp_path / "missing.json")
    assert issubclass(QTableError, StateMapError)  # one family with the other policy errors


def test_registered_with_the_policy_registry(policy):
    ctrl = controller_from_dict(policy.to_dict(), perception=None)
    assert isinstance(ctrl, QController)
    with pytest.raises(ConfigError, match="decision-rule options"):
        controller_from_dict(policy.to_dict(), perception=None, policy={"hold_unknown": 2})


def test_controller_holds_the_greedy_action_with_hysteresis(policy):
    q = np.zeros((319, 9))
    near = Features.from_vector(np.array([200.0, 0.0, 70.0, 0.0, 0.0]))  # state 151
    right = Features.from_vector(np.array([200.0, 100.0, 70.0, 0.0, 0.0]))  # ball R/near: 232
    s_near = int(handmade.classify(near.vector()[None], [0], [0])[0])
    s_right = int(handmade.classify(right.vector()[None], [0], [0])[0])
    q[s_near, Action.FF] = 1.0
    q[s_right, Action.FB] = 1.0
    ctrl = QController(replace(policy, q=q, persist=2), perception=None)
    seq = [near, right, near, right, right, right]
    got = [ctrl.act_features(f) for f in seq]
    assert [a for a, _ in got] == [Action.FF, Action.FF, Action.FF, Action.FF, Action.FB, Action.FB]
    # A new action only when the (hysteresis-held) state changes; every period a state acts.
    assert [i["new"] for _, i in got] == [True, False, False, False, True, False]
    assert all(i["reason"] == "state" for _, i in got)
    assert got[4][1]["state"] == s_right and got[1][1]["raw_state"] == s_right
    # The vectorised rule gives the same for a batch of one.
    rule = QPolicy(replace(policy, q=q, persist=2))
    rule.reset(1)
    acts = [int(rule.act(f.vector()[None], np.array([0]), np.array([0]))[0][0]) for f in seq]
    assert acts == [int(a) for a, _ in got]


def test_lost_ball_uses_the_last_seen_side(policy):
    ctrl = QController(replace(policy, persist=1), perception=None)
    lost_left = Features.from_vector(
        np.array([np.nan, np.nan, 70.0, 0.0, 0.0]), ball_side=Side.LEFT
    )
    _, info = ctrl.act_features(lost_left)
    assert info["state"] == 243 + 16 and info["state_name"].startswith("ball lost left")


def test_controller_acts_on_rendered_frames(policy, sim, renderer):
    from lfe_vision.perception import Perception

    ctrl = QController(policy, Perception())
    sim.reset(seed=5)
    ctrl.reset()
    for _ in range(4):
        action, info = ctrl.act(renderer.render(sim.data))
        assert isinstance(action, Action)
        assert 0 <= info["state"] < 319 and info["reason"] == "state"
        sim.step(action, observe=False)
    # A visible start (ball and goal in view) is one of the 243 visible states.
    sim.reset(seed=5)
    ctrl.reset()
    _, info = ctrl.act(renderer.render(sim.data))
    assert info["state"] < 243


def test_rendered_episodes_run_the_q_table_format(policy, config):
    from lfe_tools.rollouts.episodes import EpisodeSpec, run_episodes
    from sim_render import PlacementSampler

    short = replace(config, max_steps=25)
    places = PlacementSampler(short, "visible").sample(2, seed=4)
    out = run_episodes(EpisodeSpec(short, policy.to_dict()), places, seed=1, workers=1)
    assert out["episodes"] == 2
    assert all(d["steps"] <= 25 for d in out["episodes_detail"])
    assert out["mean_states_visited"] >= 1


def test_replay_tool_takes_a_q_table(policy, tmp_path, capsys):
    from lfe_tools.cli.lfe import main

    # All zeros: FF everywhere, which scores from most visible starts (a short episode).
    path = replace(policy, q=np.zeros((319, 9))).save(tmp_path / "q.json")
    args = ["replay", "--state-map", str(path), "--episodes", "1", "--workers", "1", "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_states"] == 319 and out["format"] == "lfe-q-table" and out["episodes"] == 1
    assert main([*args, "--rrd", str(tmp_path / "r.rrd")]) == 2
    assert "records state maps" in capsys.readouterr().err
