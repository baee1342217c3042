"""The Stable-Baselines3 peers: a short run learns, the saved network replays, the CLI, resume.

Every test here needs the ``[peers]`` extra and is marked ``peers`` (``make test-peers``; ``make
test`` deselects them). Without the extra they fail, never skip: the ``sb3`` fixture imports
Stable-Baselines3 and torch and fails with how to install them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import craft_payload, run_lfe

from lfe_vision.actions import Action
from lfe_vision.baselines.peer_config import PeerConfig
from lfe_vision.baselines.reference import AlwaysForward
from lfe_vision.features import Features, remember_sides
from lfe_vision.policies import controller_from_dict, load_policy_dict
from sim_render import PlacementSampler, SceneConfig
from sim_render.sim import Outcome

pytestmark = pytest.mark.peers

#: The easy start set: ``visible`` placements of low difficulty (only stage of the schedule).
EASY = (0.0, 0.3)
#: Held-out starts beyond the training set, where always-forward is clearly not enough: on
#: EASY itself FF scores 98.5 % (the short run's peer 98 %: it learned nothing FF lacks there).
HARD = (0.5, 1.0)


class UniformRandom:
    """A uniformly random action every period (the vectorised rule shape)."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self, n: int) -> None:
        pass

    def act(self, vectors, ball_side, goal_side, memory=None):
        n = len(vectors)
        return self.rng.integers(0, 9, n), {"state": np.full(n, -1), "reason": np.zeros(n, int)}


def _easy_config(**over) -> PeerConfig:
    base = {
        "learner": "ppo",
        "total_steps": 100_000,
        "eval_interval": 50_000,
        "eval_episodes": 20,
        "lem_stages": ((0.0, *EASY),),
        "anywhere_share": 0.0,
        "seed": 0,
    }
    return PeerConfig(**{**base, **over})


@pytest.fixture(scope="module")
def easy_run(sb3, tmp_path_factory):
    """A short PPO run (about 20-40 s) on the easy start set, and its untrained twin."""
    from lfe_tools.training.peer_training import PeerRun

    scene = SceneConfig()
    cfg = _easy_config()
    val = PlacementSampler(scene, "visible", difficulty=EASY).sample(20, seed=31)
    out = tmp_path_factory.mktemp("easy")
    untrained = PeerRun(cfg, out / "untrained", scene=scene, validation=val, threads=1)
    untrained._new_model()
    untrained.close()
    run = PeerRun(cfg, out / "trained", scene=scene, validation=val, threads=1)
    report = run.fit().report_
    run.close()
    return {
        "config": cfg,
        "scene": scene,
        "report": report,
        "model": run.model,
        "untrained": untrained.model,
        "out": out / "trained",
        "validation": val,
    }


def test_the_extra_is_installed(sb3):
    import torch

    major, minor = (int(v) for v in sb3.__version__.split(".")[:2])
    assert (major, minor) >= (2, 3)
    assert torch.get_num_threads() == 1


def test_short_ppo_run_learns_on_easy_starts(easy_run):
    """Trained on easy starts, the peer beats its untrained twin, random actions and FF.

    Measured on the 200 held-out HARD starts (seed 4242): the peer 47 %, always-forward 32 %;
    the peer scores 40 of the 136 starts FF fails and fails 10 that FF scores.
    """
    from lfe_tools.rollouts.policy_eval import run_policy_fast
    from lfe_tools.training.peer_training import FeatureEvaluator
    from lfe_vision.evaluation import wilson_interval

    cfg, scene = easy_run["config"], easy_run["scene"]
    held = PlacementSampler(scene, "visible", difficulty=HARD).sample(200, seed=4242)
    ev = FeatureEvaluator(held, scene, action_repeat=cfg.action_repeat, seed=3, threads=1)
    try:
        trained = ev.run(easy_run["model"])
        untrained = ev.run(easy_run["untrained"])
    finally:
        ev.close()
    rand = run_policy_fast(UniformRandom(5), held, config=scene, seed=3)
    forward = run_policy_fast(AlwaysForward(), held, config=scene, seed=3)
    runs = {"trained": trained, "untrained": untrained, "uniform random": rand, "FF": forward}
    for name, r in runs.items():
        ci = wilson_interval(r["successes"], r["episodes"])
        print(f"{name}: {r['successes']}/{r['episodes']} ({ci[0]:.1%}-{ci[1]:.1%})")  # with -s
    lo = wilson_interval(trained["successes"], trained["episodes"])[0]
    # Outside the noise: the trained network's 95 % interval lies above the others'.
    assert lo > wilson_interval(untrained["successes"], untrained["episodes"])[1], (
        trained["success_rate"],
        untrained["success_rate"],
    )
    assert lo > wilson_interval(rand["successes"], rand["episodes"])[1], rand["success_rate"]
    # More than "always FF": measured +15 points; half of that is required. Paired on the
    # same starts, the peer gains more (measured 40) than it loses (10) against FF.
    assert trained["success_rate"] >= forward["success_rate"] + 0.07, (
        trained["success_rate"],
        forward["success_rate"],
    )
    won = np.asarray(trained["outcome"]) == Outcome.SCORED
    ff_won = np.asarray(forward["outcome"]) == Outcome.SCORED
    assert (won & ~ff_won).sum() >= 2 * (~won & ff_won).sum() + 5
    report = easy_run["report"]
    assert report["steps"] >= cfg.total_steps * 0.9 and len(report["curve"]) >= 2
    # Validation periods count as search, as in Q-learning's protocol.
    assert report["search_steps"] > report["curve"][0][0]


def test_saved_network_replays_the_same_actions(easy_run, tmp_path, renderer, sim):
    from lfe_vision.baselines.peers import PeerController, PeerPolicy, PeerRule
    from lfe_vision.perception import Perception

    cfg, model = easy_run["config"], easy_run["model"]
    path = PeerPolicy.from_model(model, cfg.to_dict(), report={"x": 1}).save(tmp_path / "p.json")
    d = load_policy_dict(path)
    assert d["format"] == "lfe-sb3-policy" and d["action_repeat"] == cfg.action_repeat
    # Feature vectors of every kind: both seen, ball or goal hidden, far off-centre.
    rng = np.random.default_rng(0)
    n = 400
    vecs = np.c_[
        rng.uniform(5, 270, n),
        rng.uniform(-300, 300, n),
        rng.uniform(10, 480, n),
        rng.uniform(-256, 256, n),
        rng.uniform(-1, 1, n),
    ]
    vecs[::5, :2] = np.nan
    vecs[1::7, 2:] = np.nan
    bside, gside = rng.integers(-1, 2, n), rng.integers(-1, 2, n)  # last seen, when hidden
    remember_sides(vecs, bside, gside)  # a visible object is on its own side, as in the env
    memory = PeerRule(model, action_repeat=1)
    loaded = PeerPolicy.load(path).rule()
    loaded.action_repeat = 1  # decide every call, to compare all vectors
    memory.reset(n)
    loaded.reset(n)
    want = memory.act(vecs, bside, gside)[0]
    got, info = loaded.act(vecs, bside, gside)
    np.testing.assert_array_equal(got, want)
    assert (info["state"] == -1).all() and (info["reason"] == 0).all()
    # The registry's controller on single records gives the same actions.
    ctrl = controller_from_dict(d, perception=None)
    assert isinstance(ctrl, PeerController)
    for i in range(0, n, 7):
        ctrl.reset()
        f = Features.from_vector(vecs[i], ball_side=int(bside[i]), goal_side=int(gside[i]))
        action, info = ctrl.act_features(f)
        assert action == Action(int(want[i])) and info["state"] == -1
    # With an action repeat, a decision is held that many periods, as in training.
    held = PeerPolicy.from_model(model, {**cfg.to_dict(), "action_repeat": 3}).to_dict()
    ctrl = controller_from_dict(held, perception=None)
    ctrl.reset()
    seq = [
        Features.from_vector(vecs[i], ball_side=int(bside[i]), goal_side=int(gside[i]))
        for i in range(7)
    ]
    got = [int(ctrl.act_features(f)[0]) for f in seq]
    assert got == [want[0]] * 3 + [want[3]] * 3 + [want[6]]
    # With vision in the loop: frames -> Perception -> the same encoding -> the network.
    ctrl = controller_from_dict(d, perception=Perception())
    sim.reset(seed=5)
    ctrl.reset()
    frame = renderer.render(sim.data)
    action, info = ctrl.act(frame)
    f = Perception().extract(frame)
    memory.reset(1)
    expect = memory.act(
        f.vector()[None], np.array([int(f.ball_side)]), np.array([int(f.goal_side)])
    )
    assert action == Action(int(expect[0][0])) and info["reason"] == "state"


def test_fast_evaluation_runs_the_loaded_rule_like_the_model(easy_run, tmp_path):
    from lfe_tools.rollouts.policy_eval import run_policy_fast
    from lfe_tools.training.peer_training import FeatureEvaluator
    from lfe_vision.baselines.peers import PeerPolicy

    cfg, scene = easy_run["config"], easy_run["scene"]
    policy = PeerPolicy.load(
        PeerPolicy.from_model(easy_run["model"], cfg.to_dict()).save(tmp_path / "p.json")
    )
    places = PlacementSampler(scene, "visible").sample(30, seed=8)
    ev = FeatureEvaluator(places, scene, action_repeat=cfg.action_repeat, seed=2, threads=1)
    try:
        a = ev.run(easy_run["model"])
    finally:
        ev.close()
    b = run_policy_fast(policy.rule(), places, config=scene, seed=2)
    np.testing.assert_array_equal(a["outcome"], b["outcome"])
    np.testing.assert_array_equal(a["steps"], b["steps"])


def test_every_curve_point_keeps_its_network(easy_run):
    """The snapshot of each validation point is the network validated there (report set)."""
    from lfe_tools.experiments.report_set import snapshots
    from lfe_tools.training.peer_training import FeatureEvaluator
    from lfe_vision.baselines.peers import PeerPolicy

    cfg, scene, curve = easy_run["config"], easy_run["scene"], easy_run["report"]["curve"]
    files = sorted((easy_run["out"] / "snapshots").glob("*.json"))
    assert [int(f.stem) for f in files] == [s for s, _, _ in curve]
    ev = FeatureEvaluator(easy_run["validation"], scene, action_repeat=cfg.action_repeat,
                          threads=1, config=cfg)  # fmt: skip
    try:
        for path, (_steps, success, _periods) in zip(files, curve, strict=True):
            assert ev.run(PeerPolicy.load(path).model())["success_rate"] == pytest.approx(success)
    finally:
        ev.close()
    points = snapshots({"policy": str(easy_run["out"] / "policy.json")})
    assert [p["search_steps"] for p in points] == [s + p for s, _, p in curve]


def test_pixels_ppo_runs(sb3, tmp_path, capsys, renderer, sim):
    from lfe_vision.baselines.peers import PixelPeerController

    out = tmp_path / "pix"
    code, stdout, err = run_lfe(
        [
            "peers",
            "ppo",
            "--observation",
            "pixels",
            "--steps",
            "256",
            "--envs",
            "2",
            "--eval-episodes",
            "1",
            "--test-episodes",
            "0",
            "--out",
            str(out),
            "--threads",
            "1",
        ],
        capsys,
    )
    assert code == 0, err
    assert "CnnPolicy" in stdout and "success" in err
    report = json.loads((out / "report.json").read_text())
    assert report["observation"] == "pixels" and report["steps"] >= 256
    ctrl = controller_from_dict(load_policy_dict(out / "policy.json"), perception=None)
    assert isinstance(ctrl, PixelPeerController)
    sim.reset(seed=2)
    ctrl.reset()
    action, info = ctrl.act(renderer.render(sim.data))
    assert isinstance(action, Action) and info["state"] == -1


def test_resume_continues_the_run(sb3, tmp_path, capsys):
    out = tmp_path / "dqn"
    common = [
        "peers",
        "dqn",
        "--out",
        str(out),
        "--envs",
        "4",
        "--eval-interval",
        "2000",
        "--eval-episodes",
        "5",
        "--test-episodes",
        "0",
        "--threads",
        "1",
    ]
    code, _, err = run_lfe([*common, "--steps", "4000"], capsys)
    assert code == 0, err
    first = json.loads((out / "report.json").read_text())
    model_zip = out / "checkpoint" / "model.zip"
    buffer = np.load(out / "checkpoint" / "replay_buffer.npz", allow_pickle=False)
    assert buffer["observations"].shape[0] > 0 and int(buffer["pos"]) > 0  # arrays, no pickle
    # The checkpoint's SB3 data now carries a payload: resuming must not run it.
    marker = tmp_path / "payload-ran"
    model_zip.write_bytes(craft_payload(model_zip.read_bytes(), marker))
    code, _, err = run_lfe([*common, "--steps", "8000", "--resume"], capsys)
    assert code == 0, err
    assert not marker.exists()
    assert "resuming dqn at" in err
    second = json.loads((out / "report.json").read_text())
    assert second["resumed"] and second["steps"] > first["steps"]
    n = len(first["curve"])
    assert second["curve"][:n] == first["curve"] and len(second["curve"]) > n
    assert second["decisions"] > first["decisions"]
    assert second["episodes"] >= first["episodes"]
    # Other settings than the checkpoint's: a clear error naming them.
    code, _, err = run_lfe([*common, "--steps", "8000", "--resume", "--seed", "3"], capsys)
    errors = [line for line in err.splitlines() if line.startswith("lfe peers: error: ")]
    assert code == 2 and len(errors) == 1 and "config.seed: saved 0, now 3" in errors[0]
    # A damaged model in the checkpoint: the loader's one-line error naming the folder.
    (out / "checkpoint" / "model.zip").write_bytes(b"not a zip")
    code, _, err = run_lfe([*common, "--steps", "12000", "--resume"], capsys)
    errors = [line for line in err.splitlines() if line.startswith("lfe peers: error: ")]
    assert code == 2 and len(errors) == 1, err
    assert f"peer checkpoint {out / 'checkpoint'} is unreadable" in errors[0]


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["ppo", "--steps", "0"], "argument --steps: must be an integer >= 1, got '0'"),
        (["sac", "--steps", "10"], "unknown learner 'sac'; expected one of"),
        (["ppo", "--steps", "10", "--observation", "depth"], "unknown observation 'depth'"),
        (["dqn", "--steps", "10", "--observation", "pixels"], "PPO \\(CnnPolicy\\) only"),
        (["ppo", "--steps", "10", "--action-repeat", "0"], "argument --action-repeat: must be"),
    ],
)
def test_bad_arguments_give_one_line_errors(sb3, tmp_path, capsys, args, match):
    """One error line (argparse may print its usage line before it), exit 2, nothing trained."""
    import re

    code, _, err = run_lfe(["peers", *args, "--out", str(tmp_path / "x")], capsys)
    assert code == 2 and "Traceback" not in err
    errors = [ln for ln in err.strip().splitlines() if not ln.startswith(("usage:", " "))]
    assert len(errors) == 1 and errors[0].startswith("lfe peers: error: ")
    assert re.search(match, err), err
    assert not (tmp_path / "x" / "policy.json").exists()


def test_runs_are_seeded(sb3, tmp_path, capsys):
    import base64
    import io
    import zipfile

    def run(name: str, seed: int) -> tuple[dict, bytes]:
        out = tmp_path / name
        code, _, err = run_lfe(
            [
                "peers",
                "ppo",
                "--steps",
                "2048",
                "--envs",
                "2",
                "--eval-interval",
                "1024",
                "--eval-episodes",
                "5",
                "--test-episodes",
                "10",
                "--threads",
                "1",
                "--seed",
                str(seed),
                "--out",
                str(out),
            ],
            capsys,
        )
        assert code == 0, err
        policy = json.loads((out / "policy.json").read_text())
        blob = zipfile.ZipFile(io.BytesIO(base64.b64decode(policy["model_zip_b64"])))
        return json.loads((out / "report.json").read_text()), blob.read("policy.pth")

    a, wa = run("a", 0)
    b, wb = run("b", 0)
    c, wc = run("c", 1)
    assert a["curve"] == b["curve"] and a["held_out"] == b["held_out"] and wa == wb
    assert wc != wa  # another seed, another network


def test_vector_env_follows_the_protocol(sb3):
    from lfe_tools.training.peer_envs import FeatureVecEnv

    cfg = PeerConfig(n_envs=4, action_repeat=4, max_episode_steps=8, total_steps=1000)
    env = FeatureVecEnv(cfg, seed=3)
    try:
        obs = env.reset()
        assert obs.shape == (4, 9) and env.observation_space.contains(obs[0])
        stay = np.full(4, int(Action.SS))
        _, rewards, dones, infos = env.step(stay)
        assert not dones.any() and env.steps == 16  # 4 worlds x 4 periods
        obs, rewards, dones, infos = env.step(stay)
        # Standing still never scores: every episode is cut at 8 periods, as a truncation.
        assert dones.all() and env.steps == 32 and env.counter.episodes == 4
        assert all(i["TimeLimit.truncated"] and i["outcome"] == "TIMEOUT" for i in infos)
        assert all(i["terminal_observation"].shape == (9,) for i in infos)
        assert (env.episode_len == 0).all()  # restarted from the schedule
    finally:
        env.close()


def test_validation_placements_are_q_learnings(sb3):
    """The peers validate on the documented placements (seed 777), as Q-learning does."""
    from lfe_tools.training.peer_training import validation_placements

    scene = SceneConfig()
    want = PlacementSampler(scene, "visible").sample(5, seed=777)
    assert validation_placements(scene, 5) == want
    assert validation_placements(scene, 5, 778) != want


def test_reproduce_has_the_peer_rows(sb3, tmp_path):
    """Table 1 at the tiny scale gains the peers: trained, then measured like every row."""
    from lfe_tools.experiments.reproduce import LABELS, METHODS, PEER_METHODS, SCALES, reproduce

    lines: list[str] = []
    table = reproduce(tmp_path, scale="tiny", say=lines.append)
    rows = {r["method"]: r for r in table["rows"]}
    assert [r["method"] for r in table["rows"]] == list(METHODS)
    tiny = SCALES["tiny"]
    assert {LABELS[k] for k in PEER_METHODS[2:]} == {
        "PPO, features + memory",
        "DQN, features + memory",
        "PPO, 4 stacked frames",
        "RecurrentPPO (LSTM)",
    }
    for key in PEER_METHODS:
        r = rows[key]
        assert r["n_states"] == 0 and r["states_note"] == "none (a network)"
        assert not r["uses_rule"] and r["vision_visible"]["fallback_share"] == 0.0
        assert r["vision_visible"]["episodes"] == tiny.episodes
        assert r["exact_anywhere"]["episodes"] == tiny.fast_episodes
        assert load_policy_dict(r["policy"])["format"] == "lfe-sb3-policy"
        report = json.loads((tmp_path / "policies" / key / "report.json").read_text())
        assert r["search_steps"] == report["search_steps"] > 0
        assert report["steps"] >= tiny.peer_steps - 4 * 16  # the budget, up to one decision
        curve = r["curve"]
        assert [p["training_steps"] for p in curve] == [s for s, _, _ in report["curve"]]
        assert f"| {r['label']} | no | none (a network) |" in table["markdown"]
    assert set(PEER_METHODS) <= set(table["reach"])
    assert table["peers"] == "included"
    # Every peer's curve again on the report set, and vision on the randomized look.
    for key in PEER_METHODS:
        assert len(rows[key]["report_curve"]) == len(rows[key]["curve"])
        assert rows[key]["vision_randomized"]["episodes"] == tiny.episodes
    # The strongest peer from anywhere placements is run with three learner seeds.
    best = max((rows[k] for k in PEER_METHODS), key=lambda r: (
        r["vision_anywhere"]["success_rate"], r["vision_visible"]["success_rate"]))  # fmt: skip
    assert [e["seed"] for e in best["seeds"]] == [0, 1, 2]
    for seed in (1, 2):
        report = json.loads(
            (tmp_path / "policies" / f"{best['method']}_seed{seed}" / "report.json").read_text()
        )
        assert report["config"]["seed"] == seed
    assert not any(rows[k].get("seeds") for k in PEER_METHODS if k != best["method"])
    want = {"ppo_memory": "memory", "ppo_stack": "stack", "recurrent_ppo": "features"}
    for key, observation in want.items():
        assert load_policy_dict(rows[key]["policy"])["observation"] == observation
    # --peers-from reuses trained ones; rows it lacks are left out with one line.
    import shutil

    lines.clear()
    gone = next(k for k in ("ppo_stack", "dqn") if k != best["method"])
    shutil.rmtree(tmp_path / "policies" / gone)
    shutil.rmtree(tmp_path / "policies" / f"{best['method']}_seed2")
    third = reproduce(tmp_path / "third", scale="tiny", say=lines.append,
                      peers_from=tmp_path / "policies")  # fmt: skip
    assert gone not in {r["method"] for r in third["rows"]}
    assert gone in third["peers"] and any("left out" in ln for ln in lines)
    # It trains no peer: the strongest peer's seed it lacks is left out, and the table says so.
    again = {r["method"]: r for r in third["rows"]}[best["method"]]
    assert [e["seed"] for e in again["seeds"]] == [0, 1]
    assert f"{best['method']}_seed2/policy.json" in third["seeds_note"]
    assert not (tmp_path / "third" / "policies" / f"{best['method']}_seed2").exists()


def test_tune_peers_trains_each_candidate_reuses_a_finished_one_and_chooses(
    sb3, tmp_path, capsys, monkeypatch
):
    """``lfe tune-peers``: a reused run is checked and not retrained; the choice follows the rule."""
    from lfe_tools.training.peer_tuning import choose

    small = ["--steps", "3000", "--eval-interval", "1500", "--eval-episodes", "5", "--threads", "1"]
    code, _, err = run_lfe(["peers", "dqn", "--out", str(tmp_path / "dqn"), "--test-episodes",
                            "0", *small], capsys)  # fmt: skip
    assert code == 0, err
    finished = json.loads((tmp_path / "dqn" / "report.json").read_text())
    out = tmp_path / "tune"
    args = ["tune-peers", "dqn", "--out", str(out), "--candidates", "default,zoo_mountaincar"]
    code, stdout, err = run_lfe(
        [*args, *small, "--reuse", f"default={tmp_path / 'dqn' / 'policy.json'}"], capsys
    )
    assert code == 0, err
    tuning = json.loads((out / "tuning.json").read_text())
    assert tuning["format"] == "lfe-peer-tuning" and list(tuning["candidates"]) == [
        "default",
        "zoo_mountaincar",
    ]
    reused, zoo = tuning["candidates"]["default"], tuning["candidates"]["zoo_mountaincar"]
    assert not (out / "default").exists()  # reused, not trained again
    assert reused["search_steps"] == finished["search_steps"]
    assert reused["curve"] == finished["curve"]
    trained = json.loads((out / "zoo_mountaincar" / "report.json").read_text())
    assert trained["config"]["gradient_steps"] == 8 and trained["config"]["net_arch"] == [256, 256]
    assert zoo["cost_steps"] == trained["steps"] + trained["validation_periods"]
    assert tuning["cost_steps"] == reused["cost_steps"] + zoo["cost_steps"]
    assert tuning["best"] == choose(tuning["candidates"], 0.01)
    assert f"best: {tuning['best']}" in stdout
    # A reused run of other settings than the candidate's: one line naming them, exit 2.
    code, _, err = run_lfe(
        [*args, *small, "--reuse", f"zoo_mountaincar={tmp_path / 'dqn' / 'policy.json'}"], capsys
    )
    errors = [line for line in err.splitlines() if line.startswith("lfe tune-peers: error: ")]
    assert code == 2 and len(errors) == 1, err
    assert "trained with other settings than the candidate's" in errors[0]
    assert "gradient_steps: 1, candidate 8" in errors[0]
    # OUT is a peer folder holding the chosen run: Table 1's row shows it and the tuning's cost,
    # and refuses it under other settings than the chosen ones.
    from lfe_tools.experiments import table1_policies
    from lfe_tools.experiments.table1_scales import SCALES
    from lfe_vision.errors import ConfigError

    assert (out / "policy.json").read_bytes() == Path(tuning["candidates"][tuning["best"]][
        "policy"]).read_bytes()  # fmt: skip
    peers = tmp_path / "peers"
    peers.mkdir()
    (peers / "dqn").symlink_to(out)
    other = next(n for n in tuning["candidates"] if n != tuning["best"])
    for name in (tuning["best"], other):
        monkeypatch.setitem(table1_policies.PEER_ROWS, "dqn", {"learner": "dqn", "settings": name})
        if name == other:
            with pytest.raises(ConfigError, match="trained with other settings than its row's"):
                table1_policies.train_peer_row("dqn", SCALES["tiny"], tmp_path, print, peers)
            continue
        row = table1_policies.train_peer_row("dqn", SCALES["tiny"], tmp_path, print, peers)
        assert row["settings"] == tuning["best"] and row["tuning"]["best"] == tuning["best"]
        assert row["tuning"]["cost_steps"] == tuning["cost_steps"]
        assert row["search_steps"] == tuning["candidates"][tuning["best"]]["search_steps"]
