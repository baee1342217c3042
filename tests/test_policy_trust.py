"""A policy file holds data, never code: a cloudpickle payload in its SB3 zip never runs.

An ``lfe-sb3-policy`` file embeds a Stable-Baselines3 zip whose ``data`` JSON SB3's own loader
deserialises with cloudpickle (every ``:serialized:`` entry). The crafted file here adds one
whose unpickling writes a marker file. The test first shows the payload is live (SB3's
``PPO.load`` writes the marker), then loads the same file the ways a user can hand someone's
policy to the project: the library, ``lfe replay``, ``lfe robustness --methods`` and a dataset
recipe. None may write the marker, and each must act exactly as the clean file does.
Marked ``peers`` (needs Stable-Baselines3, ``make test-peers``).
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import craft_payload

from lfe_vision.actions import N_ACTIONS, Action
from lfe_vision.baselines.peer_config import PeerConfig
from lfe_vision.baselines.peers import WEIGHTS_MEMBER, PeerPolicy, PeerPolicyError
from lfe_vision.features import N_OBS
from lfe_vision.states.statemap import State, StateMap

pytestmark = pytest.mark.peers
LFE = [str(Path(sys.executable).parent / "lfe")]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A clean PPO policy file, the crafted one, a marker path, and a tiny state map."""
    import gymnasium as gym
    from gymnasium import spaces
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    class Env(gym.Env):  # the spaces of the peers' feature worlds; the steps do not matter
        observation_space = spaces.Box(-4.0, 4.0, (N_OBS,), np.float32)
        action_space = spaces.Discrete(N_ACTIONS)

        def reset(self, seed=None, options=None):
            return np.zeros(N_OBS, np.float32), {}

        def step(self, action):
            return np.zeros(N_OBS, np.float32), 0.0, False, False, {}

    cfg = PeerConfig(learner="ppo", total_steps=1000, net_arch=(16, 16), seed=3)
    model = PPO(cfg.policy_name, make_vec_env(Env, 1), seed=3, device="cpu", **cfg.learner_kwargs())
    folder = tmp_path_factory.mktemp("trust")
    marker = folder / "payload-ran"
    clean = PeerPolicy.from_model(model, cfg.to_dict())
    crafted = PeerPolicy.from_dict({**clean.to_dict()})
    crafted.model_zip = craft_payload(clean.model_zip, marker)
    smap = StateMap([State(np.array([5.0, 0, 4.5, 0, 0]), np.eye(5) * 0.3, int(Action.FF), 1, 7.0)])
    return {
        "clean": clean.save(folder / "clean.json"),
        "crafted": crafted.save(folder / "crafted.json"),
        "marker": marker,
        "map": smap.save(folder / "map.json"),
        "folder": folder,
    }


def test_the_payload_is_live_for_sb3s_own_loader(files):
    """The crafted zip really runs code through PPO.load: the test below can fail."""
    from stable_baselines3 import PPO

    zipped = PeerPolicy.load(files["crafted"]).model_zip
    PPO.load(io.BytesIO(zipped), device="cpu")
    assert files["marker"].exists()
    files["marker"].unlink()


def test_the_library_reads_only_the_weights(files):
    clean, crafted = PeerPolicy.load(files["clean"]), PeerPolicy.load(files["crafted"])
    rng = np.random.default_rng(0)
    vectors = rng.uniform(-3, 3, (500, 5))
    sides = rng.integers(-1, 2, (2, 500))
    acts = [p.rule().act(vectors, *sides)[0] for p in (clean, crafted)]
    assert not files["marker"].exists()
    np.testing.assert_array_equal(acts[0], acts[1])
    assert len(np.unique(acts[0])) > 1  # a network that chooses, not a constant


def test_weights_that_do_not_fit_the_config_are_refused_in_one_line(files):
    d = json.loads(files["clean"].read_text())
    d["config"]["net_arch"] = [32, 32]
    with pytest.raises(PeerPolicyError, match=WEIGHTS_MEMBER) as err:
        PeerPolicy.from_dict(d).rule()
    assert "\n" not in str(err.value)


def _lfe(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*LFE, *args], capture_output=True, text=True)


def _without_times(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if "seconds" not in k and "wall" not in k}


def test_lfe_replay_runs_the_weights_not_the_payload(files):
    out = []
    for name in ("clean", "crafted"):
        res = _lfe(
            "replay", "--state-map", str(files[name]), "--episodes", "2", "--workers", "1", "--json"
        )
        assert res.returncode == 0, res.stderr
        out.append(json.loads(res.stdout))
    assert not files["marker"].exists()
    a, b = (_without_times(s) for s in out)
    a.pop("state_map"), b.pop("state_map")
    assert a == b


def test_lfe_robustness_runs_the_weights_not_the_payload(files):
    out = []
    for name in ("clean", "crafted"):
        res = _lfe(
            "robustness",
            "--state-map",
            str(files["map"]),
            "--methods",
            f"peer={files[name]}",
            "--base-only",
            "--quick",
            "--variants",
            "raw",
            "--workers",
            "1",
            "--out",
            str(files["folder"] / f"rob-{name}"),
            "--json",
        )
        assert res.returncode == 0, res.stderr
        out.append(json.loads(res.stdout))
    assert not files["marker"].exists()
    cells = [r["base"] if "base" in r else r for r in out]
    assert json.dumps(cells[0].get("sweeps")) == json.dumps(cells[1].get("sweeps"))
    rows = [
        json.loads(p.read_text())["summary"]["outcomes"]
        for name in ("clean", "crafted")
        for p in sorted((files["folder"] / f"rob-{name}" / "cells").glob("peer__*.json"))
    ]
    assert len(rows) == 2 and rows[0] == rows[1]


def test_a_recipe_drives_with_the_weights_not_the_payload(files):
    from lfe_vision.dataset import Dataset

    actions = []
    for name in ("clean", "crafted"):
        recipe = files["folder"] / f"recipe-{name}.json"
        recipe.write_text(
            json.dumps(
                {
                    "name": name,
                    "seed": 5,
                    "episodes": 1,
                    "frames": 12,
                    "placement": {"kind": "visible", "difficulty": [0.0, 0.3]},
                    "policy": {"kind": "state_map", "path": str(files[name])},
                }
            )
        )
        out = files["folder"] / f"ds-{name}"
        res = _lfe("dataset", "make", str(recipe), "--out", str(out), "--workers", "1", "--quiet")
        assert res.returncode == 0, res.stderr
        actions.append(Dataset.open(out)[0].table().column("action").to_pylist())
    assert not files["marker"].exists()
    assert actions[0] == actions[1]
