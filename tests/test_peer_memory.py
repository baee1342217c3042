"""The peers that see what left the view: PPO and DQN on the memory observation, PPO
on stacked frames, RecurrentPPO (LSTM). Marked ``peers`` (they need the ``[peers]`` extra).

The saved policy must run the network it trained on a robot: given what a robot has (the feature
vectors, the last-seen sides, ``lfe_vision.memory.Memory`` fed every period with the view and
the command sent), its rule chooses what the SB3 model's own ``predict`` chooses on the
training environment's observations (stacked by SB3's ``VecFrameStack``, the LSTM state carried
as RecurrentPPO carries it). Each check is set against the same rule without what it keeps
(memory zeroed, no stack, the LSTM state forgotten), which must choose otherwise somewhere.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_lfe

from lfe_vision.baselines.peer_config import PeerConfig
from lfe_vision.memory import Memory
from lfe_vision.policies import controller_from_dict, load_policy_dict
from sim_render import PlacementSampler, SceneConfig

pytestmark = pytest.mark.peers

KINDS = {
    "ppo_memory": {"learner": "ppo", "observation": "memory"},
    "dqn_memory": {"learner": "dqn", "observation": "memory"},
    "ppo_stack": {"learner": "ppo", "observation": "stack", "frame_stack": 4},
    "recurrent_ppo": {"learner": "recurrent_ppo", "observation": "features"},
}


def _trajectory(run, decisions: int, seed: int):
    """Step the run's training env with random actions; per decision the model's own choice
    (on SB3's observation) and what a robot has then (vectors, Memory)."""
    model, venv, inner = run.model, run.env, run._features.env
    periods: list[tuple[np.ndarray, np.ndarray]] = []  # (action sent, view after it)
    step = inner.step

    def logged(actions):
        out = step(actions)
        periods.append((np.asarray(actions).copy(), inner._vectors.copy()))
        return out

    inner.step = logged
    obs = venv.reset()
    n = venv.num_envs
    vectors = inner._vectors.copy()
    memory = Memory(n)
    memory.update(vectors)
    rng = np.random.default_rng(seed)
    recurrent = run.config.learner == "recurrent_ppo"
    state, starts = None, np.ones(n, dtype=bool)
    out = []
    for _ in range(decisions):
        if recurrent:
            want, state = model.predict(obs, state=state, episode_start=starts, deterministic=True)
            starts = np.zeros(n, dtype=bool)
        else:
            want, _ = model.predict(obs, deterministic=True)
        out.append(
            (
                np.asarray(want),
                vectors.copy(),
                memory.ball.copy(),
                memory.goal.copy(),
                memory.columns(),
            )
        )
        periods.clear()
        obs, _, dones, _ = venv.step(rng.integers(0, 9, n))
        for action, view in periods:
            memory.acted(action)
            memory.update(view)
            vectors = view
        if dones.any():  # the rule's robots start their episodes together: stop at an end
            break
    inner.step = step
    return out


@pytest.mark.parametrize("kind", list(KINDS))
def test_saved_policy_acts_as_the_model_on_its_training_observations(sb3, tmp_path, kind):
    from lfe_tools.training.peer_training import PeerRun
    from lfe_vision.baselines.peers import PeerPolicy

    cfg = PeerConfig(
        **KINDS[kind],
        n_envs=6,
        total_steps=10_000,
        seed=1,
        anywhere_share=0.5,
        lem_stages=((0.0, 0.0, 1.0),),
    )
    run = PeerRun(cfg, tmp_path / kind, scene=SceneConfig(), validation=[], threads=1)
    run._new_model()
    try:
        steps = _trajectory(run, decisions=40, seed=3)
    finally:
        run.close()
    path = PeerPolicy.from_model(run.model, cfg.to_dict()).save(tmp_path / "policy.json")
    d = load_policy_dict(path)
    assert d["observation"] == cfg.observation and d["frame_stack"] == cfg.stacked
    assert len(steps) >= 20, len(steps)

    def replay(rule, broken=None):
        rule.action_repeat = 1  # one call per decision
        rule.reset(cfg.n_envs)
        got = []
        for _, vec, ball, goal, mem in steps:
            if broken == "memory":
                mem = np.where(np.isnan(mem), np.nan, 0.0)
            if broken == "lstm":
                rule.state, rule.starts = None, np.ones(cfg.n_envs, dtype=bool)
            if broken == "stack":
                rule.frames = None
            got.append(rule.act(vec, ball, goal, mem)[0])
        return np.array(got)

    want = np.array([w for w, *_ in steps])
    got = replay(PeerPolicy.load(path).rule())
    np.testing.assert_array_equal(got, want)
    assert len(np.unique(want)) >= 2  # the network's choices vary: the comparison says something
    broken = {"memory": "memory", "stack": "stack", "features": "lstm"}[cfg.observation]
    assert (replay(PeerPolicy.load(path).rule(), broken) != want).any(), broken


def test_short_memory_ppo_run_end_to_end(sb3, tmp_path, capsys, renderer, sim):
    """``lfe peers ppo --observation memory`` trains, validates, tests, saves; the file runs on
    exact features and on frames (its controller keeps the robot's memory)."""
    from lfe_tools.rollouts.policy_eval import run_policy_fast
    from lfe_vision.actions import Action
    from lfe_vision.baselines.peers import PeerController
    from lfe_vision.features import Features
    from lfe_vision.memory import MemoryTracker
    from lfe_vision.perception import Perception

    out = tmp_path / "ppo_memory"
    args = ["peers", "ppo", "--observation", "memory", "--steps", "4096", "--envs", "4",
            "--eval-interval", "2048", "--eval-episodes", "4", "--test-episodes", "6",
            "--anywhere-share", "0.3", "--threads", "1", "--out", str(out)]  # fmt: skip
    code, stdout, err = run_lfe(args, capsys)
    assert code == 0, err
    report = json.loads((out / "report.json").read_text())
    assert report["observation"] == "memory" and report["steps"] >= 4096 - 4 * 4
    assert report["config"]["anywhere_share"] == 0.3 and len(report["curve"]) >= 2
    assert report["held_out"]["anywhere"]["episodes"] == 6
    d = load_policy_dict(out / "policy.json")
    assert d["observation"] == "memory" and len(d["obs_scale"]) == 20
    from lfe_vision.policies import rule_from_dict

    places = PlacementSampler(SceneConfig(), "anywhere").sample(6, seed=9)
    res = run_policy_fast(rule_from_dict(d), places, seed=1)
    assert res["episodes"] == 6
    # On frames: Perception -> features -> the robot's memory -> the same network input.
    ctrl = controller_from_dict(d, perception=Perception())
    assert isinstance(ctrl, PeerController)
    rule = rule_from_dict(d)
    rule.reset(1)
    tracker, perception = MemoryTracker(), Perception()
    sim.reset(seed=5)
    ctrl.reset()
    for _ in range(6):
        frame = renderer.render(sim.data)
        action, info = ctrl.act(frame)
        f: Features = perception.extract(frame)
        mem = tracker.update(f)
        want = rule.act(
            f.vector()[None], np.array([int(f.ball_side)]), np.array([int(f.goal_side)]), mem[None]
        )[0]
        tracker.acted(int(want[0]))
        assert action == Action(int(want[0])) and np.array_equal(
            info["memory"], mem, equal_nan=True
        )
        sim.step(action)


def test_recurrent_ppo_by_its_cli_name(sb3, tmp_path, capsys):
    out = tmp_path / "lstm"
    args = ["peers", "recurrent-ppo", "--steps", "2048", "--envs", "2", "--eval-episodes", "2",
            "--test-episodes", "0", "--threads", "1", "--out", str(out)]  # fmt: skip
    code, stdout, err = run_lfe(args, capsys)
    assert code == 0, err
    assert "MlpLstmPolicy" in stdout
    d = load_policy_dict(out / "policy.json")
    assert d["learner"] == "recurrent_ppo" and d["observation"] == "features"
