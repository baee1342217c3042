import numpy as np
import pytest

from lfe_vision.actions import WHEEL_COMMANDS, Action, validate_actions
from lfe_vision.errors import ActionError


def test_numbering_is_left_major():
    assert [a.wheels for a in Action] == [
        (1, 1),
        (1, 0),
        (1, -1),
        (0, 1),
        (0, 0),
        (0, -1),
        (-1, 1),
        (-1, 0),
        (-1, -1),
    ]
    assert WHEEL_COMMANDS.shape == (9, 2)


@pytest.mark.parametrize("value", [9, -1, 3.0, "XX", None, True])
def test_unknown_actions_raise(value):
    with pytest.raises(ActionError, match="unknown action|actions must be"):
        Action.parse(value)


def test_parse_accepts_names_and_numpy_ints():
    assert Action.parse("ff") is Action.FF
    assert Action.parse(np.int64(8)) is Action.BB


def test_validate_actions_names_the_bad_entry():
    with pytest.raises(ActionError, match="unknown action 12"):
        validate_actions([0, 12, 3])
    with pytest.raises(ActionError, match="must be integers"):
        validate_actions([0.5])
