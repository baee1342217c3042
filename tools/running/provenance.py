"""What wrote a results file: the command and the commit (recorded in every committed JSON)."""

from __future__ import annotations

import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

_ROOT = Path(__file__).resolve().parents[2]


def _git(*args: str) -> str | None:
    try:
        res = subprocess.run(
            ["git", "-C", str(_ROOT), *args], capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() if res.returncode == 0 else None


def provenance(argv: list[str] | None = None) -> dict[str, Any]:
    """``command`` (as typed: ``lfe ...``), ``commit`` (None outside a git checkout), ``dirty``."""
    args = sys.argv[1:] if argv is None else argv
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "command": "lfe " + shlex.join(args) if args else None,
        "commit": _git("rev-parse", "HEAD"),
        "dirty": bool(status) if status is not None else None,
    }
