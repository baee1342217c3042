"""The one cache/resume mechanism (``lfe_vision.checkpoint``): every layout, and ``RunCache``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lfe_vision.checkpoint import Checkpoint, RunCache, differences
from lfe_vision.errors import ConfigError, StateMapError

LAYOUTS = {"npz": "run.ckpt.npz", "json+npz": "run.partial.json", "dir": "checkpoint"}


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


# -- the "dir" layout (the peers: a folder with files others write) -----------------------------
def test_dir_checkpoint_holds_files_others_write(tmp_path: Path) -> None:
    ckpt = _ckpt(tmp_path, "dir")
    ckpt.save({}, {"steps": 3}, files={"model.zip": lambda p: p.write_bytes(b"weights 1")})
    ckpt.save({}, {"steps": 4}, files={"model.zip": lambda p: p.write_bytes(b"weights 2")})
    loaded = _ckpt(tmp_path, "dir")
    arrays, state = loaded.load()
    assert arrays == {} and state["steps"] == 4
    assert loaded.file("model.zip").read_bytes() == b"weights 2"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint"]  # no .new, no .old


def test_dir_checkpoint_interrupted_between_the_renames_loads_the_previous(tmp_path) -> None:
    ckpt = _ckpt(tmp_path, "dir")
    ckpt.save({}, {"steps": 3}, files={"model.zip": lambda p: p.write_bytes(b"weights 1")})
    ckpt.path.rename(tmp_path / "checkpoint.old")  # the old folder moved away, the new not in
    loaded = _ckpt(tmp_path, "dir")
    assert loaded.exists()
    assert loaded.load()[1]["steps"] == 3
    assert loaded.file("model.zip").read_bytes() == b"weights 1"
    loaded.save({}, {"steps": 4})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint"]
    loaded.remove()
    assert not loaded.exists() and not any(tmp_path.iterdir())


def test_dir_checkpoint_a_failed_file_leaves_the_last_whole_one(tmp_path: Path) -> None:
    ckpt = _ckpt(tmp_path, "dir")
    ckpt.save({}, {"steps": 3}, files={"model.zip": lambda p: p.write_bytes(b"weights 1")})

    def fails(path: Path) -> None:
        path.write_bytes(b"half")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space left"):
        ckpt.save({}, {"steps": 4}, files={"model.zip": fails})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint"]
    assert ckpt.load()[1]["steps"] == 3 and ckpt.file("model.zip").read_bytes() == b"weights 1"


def test_files_only_in_a_dir_checkpoint(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="only a 'dir' checkpoint holds other files"):
        _ckpt(tmp_path, "npz").save({}, {}, files={"model.zip": lambda p: None})


# -- the "json" layout (a run record) ------------------------------------------------------------
def test_json_checkpoint_round_trip_and_no_arrays(tmp_path: Path) -> None:
    ckpt = Checkpoint(
        tmp_path / "run.json",
        format="lfe-run",
        version=1,
        settings={"run": {"scale": {"name": "tiny", "starts": (16, 8)}}},
        what="run record",
        layout="json",
    )
    ckpt.save({}, {})
    # tuples read back as lists: the settings are compared as JSON has them
    assert ckpt.load() == ({}, {"format": "lfe-run", "version": 1, "run": ckpt.settings["run"]})
    with pytest.raises(ConfigError, match="holds no arrays"):
        ckpt.save(_arrays(), {})


# -- the one settings comparison ------------------------------------------------------------------
def test_differences_name_every_nested_field() -> None:
    saved = {"scale": {"name": "tiny", "starts": 16, "q": {"steps": 10}}, "seed": 1}
    ours = {"scale": {"name": "small", "starts": 16, "q": {"steps": 20}}, "extra": True}
    assert differences(saved, ours) == [
        "extra: saved None, now True",
        "scale.name: saved 'tiny', now 'small'",
        "scale.q.steps: saved 10, now 20",
        "seed: saved 1, now None",
    ]
    assert differences(saved, saved) == []
    assert differences(saved, ours, ignore=("scale", "seed", "extra")) == []
    assert differences(3, 4) == ["value: saved 3, now 4"]


# -- RunCache: one JSON file per finished step -----------------------------------------------------
def _settings(name: str = "tiny", starts: int = 16) -> dict:
    return {"scale": {"name": name, "starts": starts}, "held_out_seed": 5}


def test_run_cache_stores_each_step_once(tmp_path: Path) -> None:
    lines: list[str] = []
    calls: list[str] = []
    cache = RunCache(tmp_path, _settings(), lines.append)
    first = cache.get("a", lambda: calls.append("a") or {"x": np.float64(1.5), "v": np.arange(2)})
    assert first["x"] == 1.5 and calls == ["a"]
    again = RunCache(tmp_path, _settings(), lines.append)  # a second run of the same settings
    assert again.get("a", lambda: calls.append("again") or {}) == {"x": 1.5, "v": [0, 1]}
    assert calls == ["a"] and lines == [f"  a: cached ({tmp_path / 'rows' / 'a.json'})"]


def test_run_cache_refuses_other_settings_naming_them(tmp_path: Path) -> None:
    RunCache(tmp_path, _settings(), print).get("a", lambda: {"x": 1})
    with pytest.raises(
        ConfigError,
        match=r"another scale or seed \(tiny: scale\.name: saved "
        r"'tiny', now 'small'; scale\.starts: saved 16, now 40\); use another",
    ):
        RunCache(tmp_path, _settings("small", 40), print)
    assert (tmp_path / "rows" / "a.json").exists()  # refused: nothing lost


def test_run_cache_restart_discards_only_its_own_folders(tmp_path: Path) -> None:
    RunCache(tmp_path, _settings(), print, owned=("policies",)).get("a", lambda: {"x": 1})
    (tmp_path / "policies" / "map.json").write_text("{}")
    (tmp_path / "notes.txt").write_text("mine")
    lines: list[str] = []
    cache = RunCache(tmp_path, _settings("small"), lines.append, True, owned=("policies",))
    assert "other settings: starting again" in lines[0]
    assert not cache.path("a").exists() and not any((tmp_path / "policies").iterdir())
    assert (tmp_path / "notes.txt").read_text() == "mine"
    RunCache(tmp_path, _settings("small"), print)  # the new run's record is in place


def test_run_cache_an_unreadable_record_is_refused_clearly(tmp_path: Path) -> None:
    (tmp_path / "run.json").write_text("{not json")
    with pytest.raises(ConfigError, match=r"run record .*run\.json is unreadable.*--restart"):
        RunCache(tmp_path, _settings(), print)
    RunCache(tmp_path, _settings(), print, restart=True)  # --restart replaces it


def test_run_cache_without_settings_is_content_addressed(tmp_path: Path) -> None:
    RunCache(tmp_path, None, print, folder="cells").get("k1", lambda: {"x": 1})
    cache = RunCache(tmp_path, None, print, folder="cells")  # any settings: keys say it all
    assert cache.get("k1", dict) == {"x": 1} and cache.get("k2", lambda: {"y": 2}) == {"y": 2}
    assert not (tmp_path / "run.json").exists()


def test_a_signal_during_a_save_takes_effect_once_the_save_is_whole(tmp_path: Path) -> None:
    """SIGTERM (as Ctrl-C) in the middle of a folder save: the save completes, then it stops."""
    import signal

    from lfe_tools.running.shutdown import sigterm_as_interrupt
    from lfe_vision.checkpoint import signals_deferred

    ckpt = _ckpt(tmp_path, "dir")
    steps: list[str] = []

    def model_file(path: Path) -> None:
        steps.append("model started")
        signal.raise_signal(signal.SIGTERM)  # arrives while the checkpoint is half written
        path.write_bytes(b"model")
        steps.append("model written")

    with sigterm_as_interrupt(), pytest.raises(KeyboardInterrupt):
        ckpt.save(_arrays(), {"step": 7}, files={"model.zip": model_file})
    assert steps == ["model started", "model written"]
    arrays, state = ckpt.load()  # the interrupted save is the whole new checkpoint
    assert state["step"] == 7 and (ckpt.folder / "model.zip").read_bytes() == b"model"
    # Outside a save a signal acts at once, and the handlers are the ones before the save.
    with pytest.raises(KeyboardInterrupt), signals_deferred():
        signal.raise_signal(signal.SIGINT)
        steps.append("after SIGINT, still inside")
    assert steps[-1] == "after SIGINT, still inside"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with pytest.raises(KeyboardInterrupt):
        signal.raise_signal(signal.SIGINT)
