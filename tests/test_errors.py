"""``check_keys``: the one wording of "a settings mapping has unknown keys"."""

import pytest

from lfe_vision.errors import ConfigError, PerceptionError, check_keys


def test_known_keys_pass_silently():
    assert check_keys({"a": 1}, {"a", "b"}, what="X") is None
    assert check_keys({}, (), what="X") is None
    check_keys(["b"], {"a": 0, "b": 0})  # any iterable of keys, any container of known ones


def test_unknown_keys_and_the_known_ones_are_named_sorted():
    with pytest.raises(ConfigError) as exc:
        check_keys({"zeta": 1, "a": 2, "alpha": 3}, ["b", "a"], what="SceneConfig")
    assert str(exc.value) == "unknown SceneConfig key(s) ['alpha', 'zeta']; known: ['a', 'b']"


def test_source_prefix_plain_noun_and_error_class():
    with pytest.raises(PerceptionError) as exc:
        check_keys(["x"], ["y"], source="k.json", error=PerceptionError)
    assert str(exc.value) == "k.json: unknown key(s) ['x']; known: ['y']"


def test_mixed_key_types_do_not_break_the_message():
    with pytest.raises(ConfigError, match=r"unknown T key\(s\) \[1, 'b'\]; known: \['a'\]"):
        check_keys({1: 0, "b": 0, "a": 0}, {"a"}, what="T")


def _sites():
    from lfe_tools.data.recipe import Recipe
    from lfe_tools.rollouts.disturbances import Disturbances
    from lfe_vision.baselines.handmade import Thresholds
    from lfe_vision.baselines.peer_config import PeerConfig
    from lfe_vision.baselines.qlearning import QLearningConfig
    from lfe_vision.control import PolicyConfig
    from lfe_vision.perception.config import PerceptionConfig
    from sim_render.config import SceneConfig

    bogus = {"bogus": 1}
    return [
        (lambda: SceneConfig.from_dict(bogus), "unknown SceneConfig key(s)"),
        (lambda: Disturbances.from_dict(bogus), "unknown Disturbances key(s)"),
        (lambda: PerceptionConfig.from_dict(bogus), "unknown PerceptionConfig key(s)"),
        (lambda: PerceptionConfig.from_dict({"smoothing": bogus}), "unknown smoothing key(s)"),
        (lambda: PolicyConfig.from_dict(bogus, "--policy"), "--policy: unknown PolicyConfig"),
        (lambda: Thresholds.from_dict(bogus), "unknown Thresholds key(s)"),
        (lambda: QLearningConfig.from_dict(bogus), "unknown QLearningConfig key(s)"),
        (lambda: PeerConfig.from_dict(bogus), "unknown PeerConfig key(s)"),
        (lambda: Recipe.from_dict(bogus, source="r.toml"), "recipe r.toml: unknown key(s)"),
    ]


@pytest.mark.parametrize("index", range(9))
def test_every_settings_reader_words_it_the_same(index):
    call, start = _sites()[index]
    with pytest.raises(ConfigError) as exc:
        call()
    message = str(exc.value)
    assert message.startswith(start), message
    assert "['bogus']; known: [" in message, message
