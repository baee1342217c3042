"""The one checkpoint mechanism (``lfe_vision.checkpoint``), both layouts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lfe_vision.checkpoint import Checkpoint
from lfe_vision.errors import ConfigError, StateMapError

LAYOUTS = {"npz": "run.ckpt.npz", "json+npz": "run.partial.json"}


def _ckpt(tmp_path: Path, layout: str, **settings) -> Checkpoint:
    return Checkpoint(
        tmp_path / LAYOUTS[layout],
        format="lfe-test-checkpoint",
        version=1,
        settings={"config": {"rate": 0.1, "seed": 1, "limit": 5, **settings}},
        ignore=("limit",),
        what="test checkpoint",
        error=StateMapError,
        layout=layout,
        unreadable_hint="remove it or run without --resume",
    )


def _arrays() -> dict[str, np.ndarray]:
    return {"q": np.arange(12.0).reshape(3, 4), "env.rows": np.array([1, 2, 3], np.int64)}


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_round_trip_and_remove(tmp_path: Path, layout: str) -> None:
    ckpt = _ckpt(tmp_path, layout)
    assert ckpt.load() is None  # no checkpoint yet
    ckpt.save(_arrays(), {"steps": 7, "curve": [[1, 0.5]]})
    # an ignored field may differ
    arrays, state = _ckpt(tmp_path, layout, limit=99).load()
    assert set(arrays) == set(_arrays())
    for k, v in _arrays().items():
        np.testing.assert_array_equal(arrays[k], v)
        assert arrays[k].dtype == v.dtype
    assert state["steps"] == 7 and state["curve"] == [[1, 0.5]]
    assert state["format"] == "lfe-test-checkpoint" and state["config"]["rate"] == 0.1
    assert all(p.exists() for p in ckpt.files)
    ckpt.remove()
    assert not any(tmp_path.iterdir()) and ckpt.load() is None
    ckpt.remove()  # nothing to remove is fine


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_other_settings_name_the_field(tmp_path: Path, layout: str) -> None:
    _ckpt(tmp_path, layout).save(_arrays(), {})
    with pytest.raises(ConfigError, match=r"other settings \(config\.rate: saved 0\.1, now 0\.2\)"):
        _ckpt(tmp_path, layout, rate=0.2).load()


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_another_format_is_refused(tmp_path: Path, layout: str) -> None:
    ckpt = _ckpt(tmp_path, layout)
    ckpt.save(_arrays(), {})
    other = Checkpoint(
        ckpt.path, format="other", version=1, settings={}, what="other checkpoint", layout=layout
    )
    with pytest.raises(StateMapError, match=r"format 'lfe-test-checkpoint', expected 'other'"):
        other.load()


@pytest.mark.parametrize("layout", list(LAYOUTS))
@pytest.mark.parametrize("keep", [0, 10, 0.5])
def test_truncated_file_is_the_loaders_error_naming_it(tmp_path: Path, layout, keep) -> None:
    ckpt = _ckpt(tmp_path, layout)
    ckpt.save(_arrays(), {"steps": 1})
    npz = ckpt.arrays_path
    data = npz.read_bytes()
    npz.write_bytes(data[: int(keep * len(data)) if isinstance(keep, float) else keep])
    with pytest.raises(StateMapError, match=r"unreadable .*without --resume") as info:
        ckpt.load()
    assert npz.name in str(info.value)


def test_corrupt_json_state_is_the_loaders_error(tmp_path: Path) -> None:
    ckpt = _ckpt(tmp_path, "json+npz")
    ckpt.save(_arrays(), {})
    ckpt.path.write_text("{not json")
    with pytest.raises(StateMapError, match=r"run\.partial\.json .*unreadable"):
        ckpt.load()


class _Unsavable:
    def __array__(self, *args, **kwargs):
        raise RuntimeError("disk on fire")


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_failed_save_leaves_no_temporary_file_and_the_old_checkpoint(
    tmp_path: Path, layout: str
) -> None:
    ckpt = _ckpt(tmp_path, layout)
    ckpt.save(_arrays(), {"steps": 1})
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(RuntimeError, match="disk on fire"):
        ckpt.save({"q": _Unsavable()}, {"steps": 2})
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no .tmp left
    assert ckpt.load()[1]["steps"] == 1
