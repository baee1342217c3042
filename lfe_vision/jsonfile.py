"""Saved JSON files: atomic writes, and reads whose errors name the file and its fault.

Used by state maps, kd partitions, Q tables and the policy loader.

A write goes to ``NAME.tmp`` first and is renamed over ``NAME`` in one step, so an interrupted
save never leaves a half-written file in place of a good one.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from lfe_vision.errors import LfeError


def write_json(
    path: str | Path, obj: Any, *, indent: int | None = None, allow_nan: bool = True
) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (parents created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(obj, indent=indent, allow_nan=allow_nan)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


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
