"""The one check of a saved file's header: its ``format`` name and its version.

Every file the project saves is a JSON object (or, for NPZ checkpoints, carries one) whose
``format`` field names what it is and whose ``version`` field (``format_version`` in the dataset
metadata) says which layout it has. Loaders check both with ``check_header`` (raising) or
``header_problem`` (reporting), so every loader words the same faults the same way:

- ``not a state map: expected a JSON object, got list``
- ``not a state map: format 'other', expected 'lfe-state-map'``
- ``state map format version 99 is not supported; this version reads 1, 2``

prefixed with ``"{source}: "`` when the file is named.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from lfe_vision.errors import LfeError


def _article(what: str) -> str:
    return "an" if what[:1].lower() in "aeio" else "a"


def header_problem(
    d: Any,
    fmt: str,
    versions: int | Iterable[int],
    *,
    what: str,
    version_key: str = "version",
) -> str | None:
    """What is wrong with the header of ``d`` (a parsed file), or None when it is ``fmt``.

    ``versions``: the version (or versions) this code reads; ``what`` names the kind of file.
    """
    readable = (versions,) if isinstance(versions, int) else tuple(versions)
    if not isinstance(d, dict):
        return f"not {_article(what)} {what}: expected a JSON object, got {type(d).__name__}"
    if d.get("format") != fmt:
        return f"not {_article(what)} {what}: format {d.get('format')!r}, expected {fmt!r}"
    version = d.get(version_key)
    if isinstance(version, bool) or version not in readable:
        return (
            f"{what} format version {version!r} is not supported; "
            f"this version reads {', '.join(map(str, readable))}"
        )
    return None


def check_header(
    d: Any,
    fmt: str,
    versions: int | Iterable[int],
    *,
    what: str,
    error: type[LfeError],
    source: object | None = None,
    version_key: str = "version",
) -> None:
    """Raise ``error`` (naming ``source`` when given) unless ``d`` has a ``fmt`` header.

    See ``header_problem`` for the arguments and the messages.
    """
    problem = header_problem(d, fmt, versions, what=what, version_key=version_key)
    if problem is not None:
        raise error(problem if source is None else f"{source}: {problem}")


def _where(source: object | None, field: str) -> str:
    return f"{field}" if source is None else f"{source}: {field}"


def check_numbers(
    value: Any,
    field: str,
    *,
    error: type[LfeError],
    source: object | None = None,
    finite: bool = True,
) -> None:
    """Raise ``error`` naming ``source``, ``field`` and the value unless ``value`` is numbers.

    Numbers: a JSON number or a (nested) list of them; no strings, booleans or nulls, and
    (``finite``) no NaN or inf.
    """
    if isinstance(value, list):
        for v in value:
            check_numbers(v, field, error=error, source=source, finite=finite)
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(f"{_where(source, field)} holds {value!r}, not a number")
    if finite and not math.isfinite(value):
        raise error(f"{_where(source, field)} holds {value!r}, not a finite number")


def check_int(
    value: Any,
    field: str,
    *,
    error: type[LfeError],
    source: object | None = None,
    minimum: int | None = None,
) -> int:
    """``value`` as an int, or ``error`` naming ``source``, ``field`` and the value."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int)
        or (minimum is not None and value < minimum)
    ):
        at_least = "" if minimum is None else f" >= {minimum}"
        raise error(f"{_where(source, field)} must be an int{at_least}, got {value!r}")
    return value


def check_object(
    value: Any, field: str, *, error: type[LfeError], source: object | None = None
) -> dict:
    """``value`` as a dict (None gives ``{}``), or ``error`` naming the field and the value."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise error(f"{_where(source, field)} must be a JSON object, got {value!r}")
    return value
