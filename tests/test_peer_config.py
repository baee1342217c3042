"""The peers' settings, saved-file checks and the shared observation encoding (no extra needed).

These run in ``make test``: nothing here imports Stable-Baselines3 or torch.
"""

from __future__ import annotations

import base64
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from lfe_vision import features as observations
from lfe_vision.baselines.peer_config import PeerConfig
from lfe_vision.baselines.peers import PeerPolicy, PeerPolicyError, require_sb3
from lfe_vision.baselines.qlearning import DEFAULT_LEM, QLearningConfig
from lfe_vision.errors import ConfigError, StateMapError


def test_defaults_follow_the_q_learning_protocol():
    cfg, q = PeerConfig(), QLearningConfig()
    assert cfg.lem_stages == DEFAULT_LEM and cfg.anywhere_share == q.anywhere_share
    assert cfg.plateau_window == q.plateau_window
    assert cfg.plateau_tolerance == q.plateau_tolerance
    assert cfg.max_episode_steps == q.max_episode_steps and cfg.gamma == q.discount
    assert cfg.n_envs == 16 and cfg.eval_interval == cfg.total_steps // 12
    assert PeerConfig(observation="pixels").n_envs == 4
    # Discount per decision keeps the horizon in control periods.
    assert cfg.action_repeat == 4
    assert cfg.learner_kwargs()["gamma"] == pytest.approx(q.discount**4)
    every = PeerConfig(action_repeat=1)
    assert every.learner_kwargs()["gamma"] == q.discount
    assert cfg.decisions(10) == 3 and every.decisions(10) == 10


def test_starts_follow_the_lem_schedule():
    cfg = PeerConfig(total_steps=1000, anywhere_share=0.5)
    rng = np.random.default_rng(0)
    difficulty, anywhere = cfg.starts(0, 200, rng)
    assert difficulty == DEFAULT_LEM[0][1:] and not anywhere.any()
    difficulty, anywhere = cfg.starts(999, 2000, rng)
    assert difficulty == DEFAULT_LEM[-1][1:]
    assert 0.45 < anywhere.mean() < 0.55  # from the last stage on


def test_round_trip_and_resumable_settings():
    cfg = PeerConfig(learner="dqn", total_steps=5000, seed=3, net_arch=(32, 16))
    back = PeerConfig.from_dict(cfg.to_dict())
    assert back == cfg
    longer = PeerConfig(learner="dqn", total_steps=9000, seed=3, net_arch=(32, 16))
    assert longer.resumable_dict() == cfg.resumable_dict()
    assert PeerConfig(learner="dqn", seed=4).resumable_dict() != cfg.resumable_dict()


@pytest.mark.parametrize(
    ("over", "match"),
    [
        ({"learner": "sac"}, "unknown learner 'sac'"),
        ({"observation": "depth"}, "unknown observation 'depth'"),
        ({"learner": "dqn", "observation": "pixels"}, "PPO \\(CnnPolicy\\) only"),
        ({"total_steps": 0}, "total_steps must be an int >= 1, got 0"),
        ({"action_repeat": 0}, "action_repeat must be an int >= 1, got 0"),
        ({"gamma": 0.0}, "gamma must be in \\(0, 1\\]"),
        ({"anywhere_share": 1.5}, "anywhere_share must be in \\[0, 1\\]"),
        ({"net_arch": ()}, "net_arch must be"),
        ({"pixel_shape": (20, 20)}, "pixel_shape must be"),
        ({"lem_stages": ((0.5, 0.0, 0.3),)}, "PeerConfig.lem_stages must be"),
        ({"observation": "stack", "frame_stack": 1}, "frame_stack must be an int >= 2, got 1"),
        ({"learner": "recurrent_ppo", "observation": "stack"}, "keeps its own memory"),
        ({"lstm_hidden_size": 0}, "lstm_hidden_size must be an int >= 1"),
    ],
)
def test_bad_settings_are_named(over, match):
    with pytest.raises(ConfigError, match=match):
        PeerConfig(**over)
    with pytest.raises(ConfigError, match=r"unknown PeerConfig key\(s\) \['speed'\]"):
        PeerConfig.from_dict({"speed": 3})


def test_environment_encoding_is_the_library_one():
    from sim_render import gym_obs

    assert gym_obs.encode is observations.encode
    assert gym_obs.OBS_COLUMNS == observations.OBS_COLUMNS
    vec = np.array([[40.0, -20.0, np.nan, np.nan, np.nan]])
    obs = observations.encode(vec, np.array([-1]), np.array([1]))
    np.testing.assert_array_equal(obs, [[40, -20, 0, 0, 0, 1, 0, -1, 1]])


def _file(**over) -> dict:
    d = {
        "format": "lfe-sb3-policy",
        "version": 1,
        "learner": "ppo",
        "observation": "features",
        "action_repeat": 4,
        "obs_scale": [1.0] * 9,
        "pixel_shape": None,
        "model_zip_b64": base64.b64encode(b"PK-not-really").decode(),
    }
    d.update(over)
    return d


@pytest.mark.parametrize(
    ("over", "match"),
    [
        ({"format": "lfe-q-table"}, "format 'lfe-q-table'"),
        ({"version": 7}, "version 7"),
        ({"model_zip_b64": "***"}, "not base64"),
        ({"learner": "a2c"}, "unknown learner 'a2c'"),
        ({"obs_scale": [1.0] * 3}, "obs_scale must be 9 positive"),
        ({"action_repeat": 0}, "action_repeat must be an int >= 1"),
        ({"observation": "pixels"}, "needs pixel_shape"),
        ({"observation": "memory"}, "obs_scale must be 20 positive"),
        ({"observation": "stack"}, "frame_stack must be an int, > 1 exactly for the stack"),
        ({"frame_stack": 4}, "frame_stack must be an int, > 1 exactly for the stack"),
        ({"frame_stack": "4"}, "frame_stack"),
        ({"observation": "depth"}, "unknown observation 'depth'"),
    ],
)
def test_corrupted_peer_files_are_named(over, match):
    with pytest.raises(PeerPolicyError, match=match):
        PeerPolicy.from_dict(_file(**over))
    assert issubclass(PeerPolicyError, StateMapError)


def test_the_new_peers_settings():
    """What each issue-22 peer sees and how its network is named (no extra needed)."""
    memory = PeerConfig(observation="memory")
    assert memory.n_envs == 16 and memory.stacked == 1 and memory.policy_name == "MlpPolicy"
    stack = PeerConfig(observation="stack")
    assert stack.stacked == stack.frame_stack == 4
    lstm = PeerConfig(learner="recurrent_ppo")
    assert lstm.policy_name == "MlpLstmPolicy" and lstm.stacked == 1
    kwargs = lstm.learner_kwargs()
    assert kwargs["policy_kwargs"] == {"net_arch": [64, 64], "lstm_hidden_size": 64}
    assert kwargs["n_steps"] == 128 and kwargs["gamma"] == PeerConfig().learner_kwargs()["gamma"]
    # A config written before these fields existed still loads, with their defaults.
    old = PeerConfig().to_dict()
    del old["frame_stack"], old["lstm_hidden_size"]
    assert PeerConfig.from_dict(old) == PeerConfig()
    from lfe_vision.baselines.peer_config import peer_config

    cfg = peer_config("recurrent-ppo", steps=10, anywhere_share=0.25)
    assert cfg.learner == "recurrent_ppo" and cfg.anywhere_share == 0.25
    assert peer_config("ppo", steps=10, observation="stack", frame_stack=3).stacked == 3


def test_a_file_without_frame_stack_is_memoryless_and_scales_follow_the_observation():
    from lfe_vision.baselines.peers import FEATURE_SCALE, MEMORY_SCALE

    old = PeerPolicy.from_dict(_file(obs_scale=None))  # a file older than frame stacking
    assert old.observation == "features" and old.frame_stack == 1
    np.testing.assert_array_equal(old.obs_scale, FEATURE_SCALE)
    mem = PeerPolicy.from_dict(_file(observation="memory", obs_scale=None))
    np.testing.assert_array_equal(mem.obs_scale, np.concatenate([FEATURE_SCALE, MEMORY_SCALE]))
    stack = PeerPolicy.from_dict(_file(observation="stack", frame_stack=4))
    assert stack.to_dict()["frame_stack"] == 4 and stack.to_dict()["observation"] == "stack"


def test_round_trip_of_the_file_keeps_the_model_bytes(tmp_path):
    p = PeerPolicy.from_dict(_file())
    back = PeerPolicy.load(p.save(tmp_path / "p.json"))
    assert back.model_zip == b"PK-not-really" and back.action_repeat == 4
    assert back.to_dict() == p.to_dict()


def test_without_the_extra_the_error_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # import fails
    with pytest.raises(PeerPolicyError, match=r"pip install -e '\.\[peers\]'"):
        require_sb3()


def test_named_settings_are_the_zoo_entries_on_the_protocol():
    """``--settings``: rl-baselines3-zoo's values where it sets them, the protocol's elsewhere."""
    from lfe_vision.baselines.peer_config import SETTINGS, peer_config

    base = peer_config("ppo", steps=1000)
    assert peer_config("ppo", steps=1000, settings="default") == base == PeerConfig(total_steps=1000)
    lunar = peer_config("ppo", steps=1000, settings="zoo_lunarlander").learner_kwargs()
    assert (lunar["n_steps"], lunar["batch_size"], lunar["gae_lambda"]) == (1024, 64, 0.98)
    assert lunar["gamma"] == base.learner_kwargs()["gamma"]  # the task's horizon stays
    assert base.learner_kwargs()["gae_lambda"] == 0.95  # SB3's default, as before
    dqn = peer_config("dqn", steps=1000, settings="zoo_lunarlander")
    kwargs = dqn.learner_kwargs()
    # The zoo's one world steps 16 transitions per update round, one gradient step each.
    assert kwargs["train_freq"] * dqn.n_envs == 16 and kwargs["gradient_steps"] == 16
    assert kwargs["policy_kwargs"] == {"net_arch": [256, 256]}
    assert (dqn.total_steps, dqn.action_repeat, dqn.n_envs) == (1000, 4, 16)
    mountain = peer_config("dqn", steps=1000, settings="zoo_mountaincar").learner_kwargs()
    assert (mountain["learning_rate"], mountain["gradient_steps"]) == (4e-3, 8)
    assert set(SETTINGS) == {"ppo", "dqn"}
    with pytest.raises(ConfigError, match="unknown settings 'zoo_cartpole' for ppo; expected"):
        peer_config("ppo", steps=1000, settings="zoo_cartpole")
    with pytest.raises(ConfigError, match="unknown settings 'zoo_lunarlander' for recurrent_ppo"):
        peer_config("recurrent-ppo", steps=1000, settings="zoo_lunarlander")


def test_a_checkpoint_from_before_gae_lambda_still_resumes():
    """``resumable_dict`` leaves a later field out at its default, so old settings compare equal."""
    from lfe_vision.checkpoint import differences

    old = PeerConfig().resumable_dict()
    assert "gae_lambda" not in old
    assert differences(old, PeerConfig(total_steps=9).resumable_dict()) == []
    changed = PeerConfig(gae_lambda=0.98).resumable_dict()
    assert differences(old, changed) == ["gae_lambda: saved None, now 0.98"]


def test_tuning_chooses_the_best_plateau_then_the_fastest():
    from lfe_tools.training.peer_tuning import choose

    runs = {
        "default": {"plateau": 0.867, "search_steps": 954_845},
        "zoo_a": {"plateau": 0.860, "search_steps": 400_000},  # within 0.01: equal, faster
        "zoo_b": {"plateau": 0.80, "search_steps": 100_000},  # fastest, but lower
    }
    assert choose(runs, tolerance=0.01) == "zoo_a"
    assert choose(runs, tolerance=0.0) == "default"
    runs["zoo_c"] = {"plateau": 0.90, "search_steps": 1_400_000}
    assert choose(runs, tolerance=0.01) == "zoo_c"


def test_the_tuning_and_the_rows_settings_are_stated():
    """The tuning table marks the choice and sums the cost; Table 1 names untuned peers."""
    from lfe_tools.experiments.table1 import settings_markdown
    from lfe_tools.training.peer_tuning import tuning_markdown

    tuning = {
        "learner": "ppo",
        "steps": 1000,
        "seed": 0,
        "validation_seed": 7,
        "rule": "highest plateau",
        "best": "zoo_lunarlander",
        "cost_steps": 2500,
        "candidates": {
            "default": {"settings": {}, "plateau": 0.5, "search_steps": 900, "cost_steps": 1200},
            "zoo_lunarlander": {
                "settings": {"n_steps": 1024},
                "plateau": 0.6,
                "search_steps": 800,
                "cost_steps": 1300,
            },
        },
    }
    md = tuning_markdown(tuning)
    assert "| `zoo_lunarlander` (chosen) | n_steps 1024 | 60.0% | 800 | 1,300 |" in md
    assert "| `default` | today's settings |" in md and "2,500 steps" in md
    rows = [
        {"label": "PPO", "settings": "zoo_lunarlander", "search_steps": 800,
         "tuning": {"candidates": ["default", "zoo_lunarlander"], "rule": "r", "cost_steps": 2500}},
        {"label": "PPO, memory", "settings": "default", "tuning": None, "search_steps": 5},
        {"label": "builder", "search_steps": 9},
    ]  # fmt: skip
    text = settings_markdown({"rows": rows})
    assert "PPO uses the settings `zoo_lunarlander`" in text and "ran 2,500 steps" in text
    assert "not tuned in this run: PPO, memory (`default`)" in text and "builder" not in text
    assert settings_markdown({"rows": rows[2:]}) == ""


def test_a_damaged_tuning_file_is_a_clear_error(tmp_path):
    from lfe_tools.training.peer_tuning import read_tuning

    path = tmp_path / "tuning.json"
    path.write_text('{"best": "default"}')
    with pytest.raises(ConfigError, match="peer tuning"):
        read_tuning(path)
    path.write_text('{"format": "lfe-peer-tuning", "version": 1, "best": "default"}')
    with pytest.raises(ConfigError, match=r"peer tuning .*tuning.json is incomplete"):
        read_tuning(path)
    good = json.loads((Path(__file__).parents[1] / "docs/results/tuning_ppo.json").read_text())
    path.write_text(json.dumps(good))
    assert read_tuning(path) == {
        "best": "default",
        "candidates": ["default", "zoo_lunarlander", "zoo_mountaincar"],
        "cost_steps": 4_942_045,
        "rule": good["rule"],
    }
