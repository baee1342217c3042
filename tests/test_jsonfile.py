"""The shared JSON file helpers: atomic writes that never clobber good files, named errors."""

from __future__ import annotations

import math

import pytest

from lfe_vision.errors import StateMapError
from lfe_vision.jsonfile import read_json, write_json


def test_round_trip_creates_parents(tmp_path):
    path = write_json(tmp_path / "a" / "b.json", {"x": [1, 2.5, "s"]}, indent=1)
    assert read_json(path, what="thing", error=StateMapError) == {"x": [1, 2.5, "s"]}
    assert not list(path.parent.glob("*.tmp"))


def test_a_failed_write_keeps_the_old_file(tmp_path):
    path = write_json(tmp_path / "m.json", {"good": True})
    with pytest.raises(ValueError):
        write_json(path, {"bad": math.nan}, allow_nan=False)
    with pytest.raises(TypeError):
        write_json(path, {"bad": object()})
    assert read_json(path, what="thing", error=StateMapError) == {"good": True}


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (None, r"cannot read widget .*missing\.json: no such file"),
        (b"{truncated", r"widget .* is corrupted \(not JSON"),
        (b"\xff\xfe\x00garbage", r"widget .* is corrupted \(not JSON text"),
    ],
)
def test_read_errors_name_the_file_and_the_fault(tmp_path, content, match):
    path = tmp_path / "missing.json"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(StateMapError, match=match):
        read_json(path, what="widget", error=StateMapError)
