"""Saved files: the project's one atomic writer, and JSON reads whose errors name the file.

Every file the project writes goes through ``atomic_path`` (or ``write_text_atomic``,
``write_bytes_atomic``, ``write_json``, ``write_figure`` on top of it; Rerun recordings through
``lfe_vision.rrd.rrd_file``): the content goes to a unique temporary
name beside the target (``.NAME.XXXXXX.tmp``, so two processes never share one) and is renamed
over ``NAME`` in one step, so an interrupted save never leaves a half-written file in place of a
good one, and a failed write leaves no temporary file behind.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from lfe_vision.errors import LfeError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A unique temporary path beside ``path`` (parents created) to write into.

    When the block ends normally the temporary file is renamed over ``path`` (with the usual
    file mode, not ``mkstemp``'s private one); when it raises, the temporary file is removed.
    Write through an open file handle: ``np.savez`` appends ``.npz`` to a bare path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.filename is None:
            exc.filename = str(path)  # a bare write() error names no file: name the target
        raise


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_figure(fig: Any, path: str | Path, **savefig: Any) -> Path:
    """Save the Matplotlib figure ``fig`` to ``path`` atomically (format from the suffix)."""
    path = Path(path)
    fmt = savefig.pop("format", path.suffix.lstrip(".") or "png")
    with atomic_path(path) as tmp, tmp.open("wb") as fh:
        fig.savefig(fh, format=fmt, **savefig)
    return path


def as_json(obj: Any, *, strict: bool = False) -> Any:
    """``obj`` as it reads back from JSON (the one numpy-to-JSON conversion).

    NumPy values become Python ones, tuples lists, keys strings; with ``strict``, NaN and
    infinities become None (what strict JSON can hold). ``json_default`` is the same for
    ``json.dumps``.
    """
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): as_json(v, strict=strict) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [as_json(v, strict=strict) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return None if strict and not np.isfinite(value) else value
    if obj is None or isinstance(obj, (int, str)):
        return obj
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def json_default(x: Any) -> Any:
    """``json.dumps(default=...)`` for NumPy values: arrays as lists, scalars as numbers."""
    import numpy as np

    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def write_json(
    path: str | Path,
    obj: Any,
    *,
    indent: int | None = None,
    allow_nan: bool = True,
    default: Any = None,
) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (parents created); returns the path."""
    return write_text_atomic(
        path, json.dumps(obj, indent=indent, allow_nan=allow_nan, default=default)
    )


def read_json(path: str | Path, *, what: str, error: type[LfeError]) -> Any:
    """Parse the JSON file ``path``; ``error`` names it when missing, unreadable or not JSON."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise error(f"cannot read {what} {path}: no such file") from None
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{what} {path} is corrupted (not JSON text: {exc})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{what} {path} is corrupted (not JSON: {exc})") from None


class JsonFile:
    """``save``/``load`` for a class that round-trips through ``to_dict``/``from_dict``.

    One JSON file, written atomically with strict JSON (no NaN); ``load`` reads it through
    ``read_json`` and names the file in every error. Subclasses set ``FILE_WHAT`` (the words
    errors use) and ``FILE_ERROR`` (their ``LfeError`` subclass).
    """

    FILE_WHAT: str = "file"
    FILE_ERROR: type[LfeError] = LfeError

    def save(self, path: str | Path) -> Path:
        """Write the JSON file atomically (parents created); returns the path."""
        return write_json(path, self.to_dict(), allow_nan=False)  # type: ignore[attr-defined]

    @classmethod
    def load(cls, path: str | Path) -> Any:
        """Read a file written by ``save`` (``FILE_ERROR`` if missing, corrupted or foreign)."""
        d = read_json(path, what=cls.FILE_WHAT, error=cls.FILE_ERROR)
        try:
            return cls.from_dict(d)  # type: ignore[attr-defined]
        except cls.FILE_ERROR as exc:
            raise cls.FILE_ERROR(f"{path}: {exc}") from None
