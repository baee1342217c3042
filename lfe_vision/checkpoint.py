"""The one checkpoint of a long training: arrays plus JSON state, saved atomically, resumed safely.

``Checkpoint(path, format=..., version=..., settings=..., what=...)`` saves a run's progress
(``save(arrays, state)``), reads it back (``load()``: ``(arrays, state)``, or None when there is
no checkpoint) and deletes it (``remove()``). Two on-disk layouts:

- ``layout="npz"`` (Q-learning, ``OUT.ckpt.npz``): one NPZ file; the JSON state is the
  ``meta`` array (UTF-8 bytes).
- ``layout="json+npz"`` (the state builder, ``OUT.partial.json``): the JSON state at ``path``
  and the arrays beside it at ``path.with_suffix(".npz")``; the arrays are written first, so
  the JSON file, written last, marks a complete checkpoint.

Every save goes through ``lfe_vision.jsonfile.atomic_path``. The JSON state carries the
``format``/``version`` header (checked with ``lfe_vision.fileformat.check_header``) and the
run's ``settings``: a mapping of state keys to dicts of fields (``{"builder": params}``) that
a resume must share; fields named in ``ignore`` may differ. A resume with other settings is a
``ConfigError`` naming the differing fields; a truncated or corrupted file is ``error``
naming the file.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lfe_vision.errors import ConfigError, LfeError, StateMapError
from lfe_vision.fileformat import check_header
from lfe_vision.jsonfile import atomic_path, write_json

#: What reading a damaged checkpoint raises (truncated zip, bad JSON, missing keys ...).
READ_ERRORS = (OSError, KeyError, TypeError, ValueError, EOFError, zipfile.BadZipFile)

_META = "meta"  # the NPZ entry holding the JSON state in the one-file layout


class Checkpoint:
    """A run's checkpoint at ``path``; see the module docstring."""

    def __init__(
        self,
        path: str | Path,
        *,
        format: str,
        version: int,
        settings: dict[str, dict[str, Any]],
        what: str,
        error: type[LfeError] = StateMapError,
        layout: Literal["npz", "json+npz"] = "npz",
        ignore: Iterable[str] = (),
        unreadable_hint: str = "remove it",
        mismatch_hint: str = "remove it or resume with the same settings",
    ) -> None:
        if layout not in ("npz", "json+npz"):
            raise ConfigError(f"checkpoint layout must be 'npz' or 'json+npz', got {layout!r}")
        self.path = Path(path)
        self.format, self.version = format, version
        self.settings = settings
        self.what, self.error, self.layout = what, error, layout
        self.ignore = frozenset(ignore)
        self.unreadable_hint, self.mismatch_hint = unreadable_hint, mismatch_hint

    @property
    def arrays_path(self) -> Path:
        """The file holding the arrays (``path`` itself in the one-file layout)."""
        return self.path.with_suffix(".npz") if self.layout == "json+npz" else self.path

    @property
    def files(self) -> tuple[Path, ...]:
        """Every file of the checkpoint."""
        return (self.path,) if self.layout == "npz" else (self.path, self.arrays_path)

    def exists(self) -> bool:
        """Whether there is a checkpoint to resume (its main file exists)."""
        return self.path.exists()

    # -- writing ------------------------------------------------------------------------------
    def save(self, arrays: dict[str, np.ndarray], state: dict[str, Any]) -> None:
        """Save ``arrays`` and the JSON-able ``state`` (with the header and settings)."""
        doc = {"format": self.format, "version": self.version, **self.settings, **state}
        if self.layout == "json+npz":
            with atomic_path(self.arrays_path) as tmp, open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
            write_json(self.path, doc)
            return
        if _META in arrays:
            raise ConfigError(f"checkpoint array name {_META!r} is reserved for the state")
        meta = np.frombuffer(json.dumps(doc).encode(), dtype=np.uint8)
        with atomic_path(self.path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays, **{_META: meta})

    def remove(self) -> None:
        """Delete the checkpoint's files (none is fine)."""
        for path in self.files:
            path.unlink(missing_ok=True)

    # -- reading ------------------------------------------------------------------------------
    def unreadable(self, exc: BaseException) -> LfeError:
        """The ``error`` for a damaged checkpoint (``exc`` says how), naming its files."""
        files = f"{self.path}"
        if self.layout == "json+npz":
            files += f" (with {self.arrays_path.name})"
        return self.error(
            f"{self.what} {files} is unreadable ({type(exc).__name__}: {exc}); "
            f"{self.unreadable_hint}"
        )

    def load(self) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
        """``(arrays, state)`` of the saved checkpoint, or None when there is none.

        ``state`` is the whole JSON document (header and settings included). Raises ``error``
        for a damaged file or header, ``ConfigError`` when the saved settings differ.
        """
        if not self.exists():
            return None
        try:
            if self.layout == "json+npz":
                state = json.loads(self.path.read_text())
            with np.load(self.arrays_path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            if self.layout == "npz":
                state = json.loads(arrays.pop(_META).tobytes().decode())
        except READ_ERRORS as exc:
            raise self.unreadable(exc) from None
        check_header(
            state,
            self.format,
            self.version,
            what=self.what,
            error=self.error,
            source=self.path,
        )
        self._check_settings(state)
        return arrays, state

    def _check_settings(self, state: dict[str, Any]) -> None:
        differ = []
        for key, ours in self.settings.items():
            theirs = state.get(key)
            if not isinstance(theirs, dict):
                raise self.unreadable(KeyError(f"no {key!r} settings object"))
            for name in sorted(set(ours) | set(theirs)):
                if name not in self.ignore and ours.get(name) != theirs.get(name):
                    differ.append(
                        f"{key}.{name}: saved {theirs.get(name)!r}, now {ours.get(name)!r}"
                    )
        if differ:
            raise ConfigError(
                f"{self.what} {self.path} was written with other settings "
                f"({'; '.join(differ)}); {self.mismatch_hint}"
            )
