"""Recipes: loading TOML/JSON, validation that names the key, policies."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lfe_tools.data.episode_render import episode_seeds, make_policy
from lfe_tools.data.recipe import PolicySpec, Recipe, load_recipe
from lfe_vision.errors import ConfigError

RECIPES = Path(__file__).resolve().parents[1] / "datasets" / "recipes"
BASE = {"name": "t", "seed": 1, "episodes": 2, "frames": 5}


@pytest.mark.parametrize("path", sorted(RECIPES.glob("*.*")), ids=lambda p: p.name)
def test_committed_recipes_load(path: Path) -> None:
    recipe = load_recipe(path)
    assert recipe.name == path.stem
    assert Recipe.from_dict(recipe.to_dict()) == recipe


def test_toml_and_json_give_the_same_recipe(tmp_path: Path) -> None:
    values = {
        **BASE,
        "segmentation": True,
        "placement": {"kind": "anywhere", "difficulty": 0.5},
        "policy": {"kind": "repeat", "action": "fs"},
        "randomise": {"light": 0.1},
    }
    (tmp_path / "r.json").write_text(json.dumps(values))
    (tmp_path / "r.toml").write_text(
        'name = "t"\nseed = 1\nepisodes = 2\nframes = 5\nsegmentation = true\n'
        '[placement]\nkind = "anywhere"\ndifficulty = 0.5\n'
        '[policy]\nkind = "repeat"\naction = "fs"\n[randomise]\nlight = 0.1\n'
    )
    a, b = load_recipe(tmp_path / "r.json"), load_recipe(tmp_path / "r.toml")
    assert a == b
    assert a.policy.action == "FS" and a.placement.difficulty == (0.5, 0.5)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"episdes": 3}, r"unknown key\(s\) \['episdes'\]"),
        ({"policy": {"kind": "random", "hld": 2}}, r"unknown key\(s\) \['policy\.hld'\]"),
        ({"randomise": {"nois": 1.0}}, r"unknown key\(s\) \['randomise\.nois'\]"),
        ({"scene": {"ball_radus": 0.1}}, r"scene: unknown SceneConfig key.*ball_radus"),
        ({"scene": {"ball_radius": -1.0}}, r"scene: ball_radius must be a positive"),
        ({"episodes": 0}, r"episodes must be an int in \[1, 100000\], got 0"),
        ({"frames": 2.5}, r"frames must be an int"),
        ({"seed": -3}, r"seed must be an int"),
        ({"name": "a b"}, r"name must be"),
        ({"segmentation": "yes"}, r"segmentation must be true or false"),
        ({"placement": {"kind": "everywhere"}}, r"placement.kind must be one of"),
        ({"placement": {"difficulty": [0.8, 0.2]}}, r"placement.difficulty must have lo <= hi"),
        ({"placement": {"difficulty": [0.0, 1.5]}}, r"placement.difficulty must be a number in"),
        ({"policy": {"kind": "teleport"}}, r"policy.kind must be one of"),
        ({"policy": {"kind": "repeat"}}, r"policy.action is required"),
        ({"policy": {"kind": "repeat", "action": "XX"}}, r"policy.action: unknown action 'XX'"),
        (
            {"policy": {"kind": "random", "action": "FF"}},
            r"policy.action is only used by kind 'repeat'",
        ),
        ({"policy": {"hold": 0}}, r"policy.hold must be an int"),
        ({"policy": {"actions": ["FF", 12]}}, r"policy.actions\[1\]: unknown action 12"),
        ({"policy": {"actions": []}}, r"policy.actions must be a non-empty list"),
        (
            {"policy": {"kind": "state_map"}},
            r"policy.path is required when policy.kind is 'state_map'",
        ),
        (
            {"policy": {"kind": "state_map", "path": "no/such/map.json"}},
            r"policy.path: no state map file at 'no/such/map.json'",
        ),
        ({"randomise": {"light": 1.0}}, r"randomise.light must be a number in \[0.0, 1.0\)"),
        ({"randomise": {"noise_sigma": -1}}, r"randomise.noise_sigma must be a number"),
        ({"policy": "random"}, r"policy must be a table"),
        ({"scene": {"sensor_delay": True}}, r"scene: sensor_delay must be an int in \[0, 30\]"),
        ({"scene": {"motor_lag": False}}, r"scene: motor_lag must be a finite number >= 0"),
        ({"scene": {"ball_radius": True}}, r"scene: ball_radius must be a positive finite"),
        ({"scene": {"camera_tilt_deg": "20"}}, r"scene: camera_tilt_deg must be in"),
        ({"scene": {"command_drop_prob": [0.1]}}, r"scene: command_drop_prob must be in"),
    ],
)
def test_bad_recipe_names_the_key(change: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=r"recipe src: " + match):
        Recipe.from_dict({**BASE, **change}, source="src")


@pytest.mark.parametrize("missing", ["name", "seed", "episodes", "frames"])
def test_missing_required_key(missing: str) -> None:
    values = {k: v for k, v in BASE.items() if k != missing}
    with pytest.raises(ConfigError, match=rf"missing required key\(s\) \['{missing}'\]"):
        Recipe.from_dict(values)


def test_bad_files_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ConfigError, match=r"recipe .*bad.toml: not valid TOML"):
        load_recipe(bad)
    with pytest.raises(ConfigError, match=r"recipe .*missing.json: cannot be read"):
        load_recipe(tmp_path / "missing.json")
    with pytest.raises(ConfigError, match=r"expected a .toml or .json file"):
        load_recipe(tmp_path / "r.yaml")


def test_policies() -> None:
    rng = np.random.default_rng(0)
    repeat = make_policy(PolicySpec(kind="repeat", action="SF"), rng)
    frame = np.zeros((480, 512, 3), dtype=np.uint8)
    assert {repeat(k, frame) for k in range(10)} == {3}
    rand = make_policy(PolicySpec(kind="random", hold=3, actions=("FF", "BB")), rng)
    seq = [rand(k, frame) for k in range(30)]
    assert set(seq) <= {0, 8} and len(set(seq)) == 2
    assert all(seq[3 * i] == seq[3 * i + 1] == seq[3 * i + 2] for i in range(10))


def test_episode_seeds_depend_on_seed_and_index_only() -> None:
    a = episode_seeds(5, 3)
    b = np.random.SeedSequence(5).spawn(4)[3].spawn(5)
    assert [s.generate_state(2).tolist() for s in a.values()] == [
        s.generate_state(2).tolist() for s in b
    ]
    assert episode_seeds(5, 2)["policy"].generate_state(1) != a["policy"].generate_state(1)


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        (
            {
                "format": "lfe-state-map",
                "version": 2,
                "transform": "log-size-relative-pos-v1",
                "states": [{}],
            },
            r"states\[0\]",
        ),
        ({"format": "lfe-q-table", "version": 1}, r"Q-table policy lacks"),
        ({"format": "lfe-unknown"}, r"not a saved policy: format 'lfe-unknown'"),
        ([1, 2], r"is not a policy file"),
    ],
    ids=["bad-state", "bad-q-table", "unknown-format", "not-a-policy"],
)
def test_a_recipes_policy_file_is_checked_when_the_recipe_is_loaded(tmp_path, doc, match):
    """Field by field, as every loader: the policy's own error, naming the field and the file."""
    import json

    path = tmp_path / "policy.json"
    path.write_text(json.dumps(doc))
    policy = {"kind": "state_map", "path": str(path)}
    with pytest.raises(ConfigError, match=r"recipe src: policy.path: .*" + match) as err:
        Recipe.from_dict({**BASE, "policy": policy}, source="src")
    assert str(path) in str(err.value)
