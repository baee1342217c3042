"""The one cache/resume mechanism: a run's settings, its progress, saved atomically, resumed safely.

Every long job of the project resumes the same way. Its *settings* (what a resumed run must
share) are recorded beside its *progress* under a ``format``/``version`` header; a resume reads
them back, checks the header (``lfe_vision.fileformat.check_header``) and the settings (one
comparison, ``differences``, naming each field that differs), and continues. Every write goes
through ``lfe_vision.jsonfile.atomic_path``, so an interrupt leaves the last whole save, and
Ctrl-C or SIGTERM arriving during a save takes effect right after it (``signals_deferred``): a
save is never cut in half, not even between the two files of ``"json+npz"`` or the swap of
``"dir"``, so the interrupted command stops at that safe point with its progress whole.

Two shapes of progress, one record:

- ``Checkpoint``: a snapshot replaced as a whole (the state builder, Q-learning, the peers).
  ``save(arrays, state, files=...)``, ``load()`` -> ``(arrays, state)`` or None, ``remove()``.
  Layouts: ``"npz"`` (one NPZ; the JSON state is its ``meta`` entry; Q-learning),
  ``"json+npz"`` (the JSON state at ``path``, the arrays beside it; the builder), ``"json"``
  (state only; a run record) and ``"dir"`` (a folder replaced as a whole: ``state.json``, the
  arrays in ``arrays.npz`` and files others write, such as an SB3 model; the peers).
- ``RunCache``: one JSON file per finished step (``lfe reproduce``, ``lfe robustness``); its run
  record is a ``Checkpoint`` of layout ``"json"``. A step that trains or builds passes its own
  ``Checkpoint`` path down, so an interrupted experiment resumes inside the step too.

The dataset writer (``lfe_tools.data.dataset_writer``) resumes from its published episode
folders, which are the dataset format itself, and checks its recipe with the same ``differences``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import threading
import zipfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lfe_vision.errors import ConfigError, LfeError, StateMapError
from lfe_vision.fileformat import check_header
from lfe_vision.jsonfile import as_json, atomic_path, json_default, read_json, write_json
from lfe_vision.progress import Progress

#: What reading a damaged checkpoint raises (truncated zip, bad JSON, missing keys ...).
READ_ERRORS = (OSError, KeyError, TypeError, ValueError, EOFError, zipfile.BadZipFile)

Layout = Literal["npz", "json+npz", "json", "dir"]
LAYOUTS = ("npz", "json+npz", "json", "dir")
_META = "meta"  # the NPZ entry holding the JSON state in the one-file layout
_STATE, _ARRAYS = "state.json", "arrays.npz"  # inside a "dir" checkpoint


#: The signals that end a command cleanly (Ctrl-C; SIGTERM as Ctrl-C, see
#: ``lfe_tools.running.shutdown.sigterm_as_interrupt``).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def signals_deferred() -> Iterator[None]:
    """While inside, SIGINT and SIGTERM are held; the first one is re-raised on leaving.

    So a save is whole or not done: the signal then acts as it would have (KeyboardInterrupt,
    or the process's own SIGTERM action) right after the block. Python handlers run only in the
    main thread, so elsewhere this is a no-op, as is a handler installed outside Python.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    previous = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    if any(handler is None for handler in previous.values()):
        yield
        return
    for sig in STOP_SIGNALS:
        signal.signal(sig, lambda signum, frame: held.append(signum))
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if held:
            signal.raise_signal(held[0])


def differences(
    saved: Any, ours: Any, *, ignore: Iterable[str] = (), prefix: str = ""
) -> list[str]:
    """Every field where ``saved`` and ``ours`` differ, as ``"a.b: saved X, now Y"``.

    Nested mappings are compared field by field (``prefix`` starts every name); top-level
    names in ``ignore`` may differ.
    """
    if not (isinstance(saved, Mapping) and isinstance(ours, Mapping)):
        return [] if saved == ours else [f"{prefix or 'value'}: saved {saved!r}, now {ours!r}"]
    skip = frozenset(ignore)
    found: list[str] = []
    for name in sorted(set(saved) | set(ours), key=str):
        if name not in skip:
            path = f"{prefix}.{name}" if prefix else str(name)
            found += differences(saved.get(name), ours.get(name), prefix=path)
    return found


def replace_folder(
    path: str | Path, fill: Callable[[Path], Any], *, scratch: str | Path | None = None
) -> Any:
    """Fill a fresh folder, then swap it in at ``path`` whole; returns ``fill``'s result.

    The one folder swap of the project (a ``"dir"`` checkpoint, ``lfe dataset export``, every
    published dataset episode): ``fill(SCRATCH)`` writes the content into an empty ``SCRATCH``
    (default ``PATH.new``; a dataset's episodes use ``.tmp/NAME``), leftovers of a killed run
    removed first; when it raises, ``SCRATCH`` is removed and ``path`` is untouched. Then the
    old ``path`` (if any) is renamed to ``PATH.old``, ``SCRATCH`` to ``path``, and ``PATH.old``
    removed, with SIGINT/SIGTERM held for those renames: at every moment ``path`` is either the
    old whole folder, absent (the old one whole at ``PATH.old``), or the new one.
    """
    path = Path(path)
    new = Path(scratch) if scratch is not None else path.with_name(path.name + ".new")
    old = path.with_name(path.name + ".old")
    shutil.rmtree(new, ignore_errors=True)
    new.mkdir(parents=True)
    try:
        result = fill(new)
    except BaseException:
        shutil.rmtree(new, ignore_errors=True)  # the last whole folder stays
        raise
    with signals_deferred():
        if path.exists():
            shutil.rmtree(old, ignore_errors=True)
            os.replace(path, old)
        os.replace(new, path)
        shutil.rmtree(old, ignore_errors=True)
    return result


class Checkpoint:
    """A run's checkpoint at ``path``; see the module docstring.

    ``settings``: a mapping of state keys to dicts of fields (``{"builder": params}``) a resume
    must share; fields named in ``ignore`` may differ. A resume with other settings is a
    ``ConfigError`` naming the differing fields; a damaged or truncated checkpoint is ``error``
    naming the file.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        format: str,
        version: int,
        settings: dict[str, dict[str, Any]],
        what: str,
        error: type[LfeError] = StateMapError,
        layout: Layout = "npz",
        ignore: Iterable[str] = (),
        unreadable_hint: str = "remove it",
        mismatch_hint: str = "remove it or resume with the same settings",
    ) -> None:
        if layout not in LAYOUTS:
            raise ConfigError(f"checkpoint layout must be one of {LAYOUTS}, got {layout!r}")
        self.path = Path(path)
        self.format, self.version = format, version
        self.settings = as_json(settings)
        self.what, self.error, self.layout = what, error, layout
        self.ignore = frozenset(ignore)
        self.unreadable_hint, self.mismatch_hint = unreadable_hint, mismatch_hint
        self.folder = self.path  # "dir": the folder last loaded (the previous one after a crash)

    @property
    def arrays_path(self) -> Path:
        """The file holding the arrays."""
        if self.layout == "json+npz":
            return self.path.with_suffix(".npz")
        return self.folder / _ARRAYS if self.layout == "dir" else self.path

    @property
    def files(self) -> tuple[Path, ...]:
        """Every file (or, for ``"dir"``, the folder) of the checkpoint."""
        return (self.path, self.arrays_path) if self.layout == "json+npz" else (self.path,)

    def _previous(self) -> Path:
        """A ``"dir"`` checkpoint's last folder while a save replaces it."""
        return self.path.with_name(self.path.name + ".old")

    def exists(self) -> bool:
        """Whether there is a checkpoint to resume."""
        return self.path.exists() or (self.layout == "dir" and self._previous().exists())

    def file(self, name: str) -> Path:
        """A file others wrote into a ``"dir"`` checkpoint (``save(files=...)``), as loaded."""
        return self.folder / name

    # -- writing ------------------------------------------------------------------------------
    def save(
        self,
        arrays: dict[str, np.ndarray],
        state: dict[str, Any],
        *,
        files: Mapping[str, Callable[[Path], Any]] | None = None,
    ) -> None:
        """Save ``arrays`` and the JSON-able ``state`` (with the header and settings).

        ``files`` (``"dir"`` only): name -> a function writing that file at the path it is given.
        """
        doc = {"format": self.format, "version": self.version, **self.settings, **state}
        if files and self.layout != "dir":
            raise ConfigError(f"only a 'dir' checkpoint holds other files, not {self.layout!r}")
        with signals_deferred():  # an interrupt takes effect once the save is whole
            self._save(arrays, doc, files)

    def _save(self, arrays: dict[str, np.ndarray], doc: dict, files: Mapping | None) -> None:
        if self.layout == "dir":
            self._save_dir(arrays, doc, files or {})
        elif self.layout == "json":
            if arrays:
                raise ConfigError("a 'json' checkpoint holds no arrays")
            write_json(self.path, doc, indent=1, default=json_default)
        elif self.layout == "json+npz":
            with atomic_path(self.arrays_path) as tmp, open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
            write_json(self.path, doc, default=json_default)  # last: marks a whole checkpoint
        else:
            if _META in arrays:
                raise ConfigError(f"checkpoint array name {_META!r} is reserved for the state")
            meta = np.frombuffer(json.dumps(doc, default=json_default).encode(), dtype=np.uint8)
            with atomic_path(self.path) as tmp, open(tmp, "wb") as fh:
                np.savez(fh, **arrays, **{_META: meta})

    def _save_dir(
        self, arrays: dict, doc: dict, files: Mapping[str, Callable[[Path], Any]]
    ) -> None:
        """Write a new folder, then swap it in: the old one stays whole until the swap."""

        def fill(new: Path) -> None:
            for name, write in files.items():
                write(new / name)
            if arrays:
                with atomic_path(new / _ARRAYS) as tmp, open(tmp, "wb") as fh:
                    np.savez(fh, **arrays)
            write_json(new / _STATE, doc, default=json_default)

        replace_folder(self.path, fill)
        self.folder = self.path

    def remove(self) -> None:
        """Delete the checkpoint's files (none is fine)."""
        if self.layout == "dir":
            for folder in (self.path, self._previous()):
                shutil.rmtree(folder, ignore_errors=True)
            return
        for path in self.files:
            path.unlink(missing_ok=True)

    # -- reading ------------------------------------------------------------------------------
    def unreadable(self, exc: BaseException, part: Path | None = None) -> LfeError:
        """The ``error`` for a damaged checkpoint (``exc`` says how), naming its files.

        ``part``: the file of a ``"dir"`` checkpoint that failed to read.
        """
        files = f"{self.folder if self.layout == 'dir' else self.path}"
        if self.layout == "json+npz":
            files += f" (with {self.arrays_path.name})"
        how = f"{type(exc).__name__}: {exc}"
        if part is not None and self.layout == "dir":
            how = f"{part.name}: {how}"
        return self.error(f"{self.what} {files} is unreadable ({how}); {self.unreadable_hint}")

    def load(self) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
        """``(arrays, state)`` of the saved checkpoint, or None when there is none.

        ``state`` is the whole JSON document (header and settings included). Raises ``error``
        for a damaged file or header, ``ConfigError`` when the saved settings differ.
        """
        if not self.exists():
            return None
        if self.layout == "dir":
            self.folder = self.path if self.path.exists() else self._previous()
        state_path = self.folder / _STATE if self.layout == "dir" else self.path
        arrays: dict[str, np.ndarray] = {}
        reading = state_path
        try:
            if self.layout != "npz":
                state = json.loads(state_path.read_text())
            if self.layout in ("npz", "json+npz") or (
                self.layout == "dir" and self.arrays_path.exists()
            ):
                reading = self.arrays_path
                with np.load(self.arrays_path, allow_pickle=False) as z:
                    arrays = {k: z[k] for k in z.files}
            if self.layout == "npz":
                state = json.loads(arrays.pop(_META).tobytes().decode())
        except READ_ERRORS as exc:
            raise self.unreadable(exc, reading) from None
        check_header(
            state, self.format, self.version, what=self.what, error=self.error, source=state_path
        )
        self._check_settings(state)
        return arrays, state

    def _check_settings(self, state: dict[str, Any]) -> None:
        differ = []
        for key, ours in self.settings.items():
            theirs = state.get(key)
            if not isinstance(theirs, dict):
                raise self.unreadable(KeyError(f"no {key!r} settings object"))
            differ += differences(theirs, ours, ignore=self.ignore, prefix=key)
        if differ:
            raise ConfigError(
                f"{self.what} {self.path} was written with other settings "
                f"({'; '.join(differ)}); {self.mismatch_hint}"
            )


def _describe(settings: Any) -> str:
    """A short name of a recorded run's settings for the refusal message."""
    scale = settings.get("scale") if isinstance(settings, dict) else None
    if isinstance(scale, dict) and "name" in scale:
        return str(scale["name"])
    return "other settings"


class RunCache:
    """One JSON file per finished step under ``out/folder``; a run continues from them.

    Each step file, ``OUT/FOLDER/KEY.json``, is written atomically, so an interrupted run keeps
    whole steps only and goes on where it stopped. A run with ``settings`` records them in
    ``OUT/run.json`` (a ``Checkpoint`` of layout ``"json"``) and refuses a folder holding a run
    of other settings (``ConfigError`` naming the fields) unless ``restart``, which discards only
    the folders the cache owns. Without ``settings`` the keys themselves name everything a step
    depends on (a content-addressed cache: runs of different settings share the folder).

    ``owned``: further folders under ``out`` the run writes (created, and discarded with the
    steps on ``restart``); ``indent``: of the step files.
    """

    RUN_FILE = "run.json"
    FORMAT, VERSION = "lfe-run", 1

    def __init__(
        self,
        out: str | Path,
        settings: dict | None,
        say: Progress,
        restart: bool = False,
        *,
        folder: str = "rows",
        owned: Sequence[str] = (),
        indent: int | None = 1,
    ) -> None:
        self.out, self.say, self.indent = Path(out), say, indent
        self.folder = self.out / folder
        folders = [folder, *(f for f in owned if f != folder)]
        record = None
        if settings is not None:
            record = Checkpoint(
                self.out / self.RUN_FILE,
                format=self.FORMAT,
                version=self.VERSION,
                settings={"run": settings},
                what="run record",
                error=ConfigError,
                layout="json",
                unreadable_hint="use another --out, or --restart to discard it",
            )
            try:
                record.load()
            except ConfigError as exc:
                if not restart:
                    raise ConfigError(self._refusal(record, exc)) from None
                say(f"  {self.out} holds a run with other settings: starting again")
                for sub in folders:  # only what this run wrote
                    shutil.rmtree(self.out / sub, ignore_errors=True)
        for sub in folders:
            (self.out / sub).mkdir(parents=True, exist_ok=True)
        if record is not None:
            record.save({}, {})

    def _refusal(self, record: Checkpoint, exc: ConfigError) -> str:
        """Why ``out`` is refused: the recorded run's scale and the fields that differ."""
        try:
            saved = read_json(record.path, what=record.what, error=record.error).get("run")
        except (LfeError, AttributeError):
            saved = None
        if saved is None:
            return str(exc)
        fields = "; ".join(differences(saved, record.settings["run"])) or "unreadable"
        return (
            f"{self.out} holds a run at another scale or seed ({_describe(saved)}: {fields}); "
            "use another --out, or --restart to discard it"
        )

    def path(self, key: str) -> Path:
        """The file of step ``key``."""
        return self.folder / f"{key}.json"

    def get(self, key: str, make: Callable[[], dict], *, note: str | None = None) -> dict:
        """Step ``key``'s stored value, or ``make()``'s, stored first.

        A cached step says ``"  KEY: cached (PATH)"``, or ``note`` when given.
        """
        path = self.path(key)
        if path.exists():
            self.say(note if note is not None else f"  {key}: cached ({path})")
            return read_json(path, what="cached step", error=ConfigError)
        value = make()
        with signals_deferred():
            write_json(path, value, indent=self.indent, default=json_default)
        return value
