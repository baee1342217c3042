"""Table 1's cached rows stay tied to the policy they measured.

A row's cached steps (``rows/NAME.build.json``, ``NAME.vision.json``, ``NAME.fast.json``,
``NAME.report.json``, ...) are keyed by the row's name. Its build step records the SHA-256 of the
policy file it made or reused (``policy_sha256``), so that a policy replaced since (a peer
trained again into the ``--peers-from`` folder, a new ``--q-table``) is measured again instead of
showing the old policy's figures under the new one's name. A build step cached before the digest
was recorded gets it on first sight: the policy it names is taken as the one it measured. A
policy that is not there at all is an error (a run started from another folder would otherwise
lose its whole cache); deleting the row's files makes it again.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

from lfe_vision.checkpoint import RunCache
from lfe_vision.dataset.format import sha256_file
from lfe_vision.errors import ConfigError
from lfe_vision.jsonfile import json_default, read_json, write_json
from lfe_vision.progress import Progress

__all__ = ["DIGEST", "drop_stale_rows", "records_policy_digest", "with_policy_digest"]

#: The build step's field holding its policy file's SHA-256.
DIGEST = "policy_sha256"
#: Cached steps that depend on another row's policy: step -> the row it reads.
DEPENDENT_STEPS = {"failures": "default"}


def with_policy_digest(row: dict) -> dict:
    """``row`` (a build step's value) with the SHA-256 of the policy file it names."""
    return {**row, DIGEST: sha256_file(Path(row["policy"]))}


def records_policy_digest(make: Callable[..., dict]) -> Callable[..., dict]:
    """``make`` (a row's learning step), its value carrying its policy file's SHA-256."""

    @functools.wraps(make)  # the same name and module: a job on another node pickles it
    def made(*args: Any, **kwargs: Any) -> dict:
        return with_policy_digest(make(*args, **kwargs))

    return made


def drop_stale_rows(cache: RunCache, derived: dict[str, str], say: Progress) -> list[str]:
    """Discard the cached steps of every row whose policy file changed since it was measured.

    ``derived``: row -> the row its build reads (kd reads paper's trials), discarded with it.
    Returns the names of the rows discarded, in order.
    """
    stale: list[str] = []
    for build in sorted(cache.folder.glob("*.build.json")):
        name = build.name[: -len(".build.json")]
        row = read_json(build, what="cached step", error=ConfigError)
        policy = Path(row.get("policy", ""))
        if not row.get("policy") or not policy.is_file():
            raise ConfigError(
                f"{build} names the policy {policy or '(none)'}, which is not there: run from the "
                f"folder the run started in, or delete {cache.folder / name}.*.json to make the "
                "row again"
            )
        if DIGEST not in row:
            write_json(build, with_policy_digest(row), indent=cache.indent, default=json_default)
        elif sha256_file(policy) != row[DIGEST]:
            stale.append(name)
            say(f"  {name}: {policy} changed since the row was measured: measuring it again")
    stale += [child for child, parent in derived.items() if parent in stale and child not in stale]
    for name in stale:
        for path in cache.folder.glob(f"{name}.*.json"):
            path.unlink()
    for step, row_name in DEPENDENT_STEPS.items():
        if row_name in stale and cache.path(step).exists():
            cache.path(step).unlink()
    return stale
