"""One error hierarchy for the whole toolkit.

Every error names the value that was wrong, so a user can fix the input without reading the code.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


class LfeError(Exception):
    """Base class of every error raised on purpose by lfe-vision or sim_render."""


class ConfigError(LfeError, ValueError):
    """A configuration value is out of range or of the wrong type."""


class ActionError(LfeError, ValueError):
    """An action index or name is not one of the nine documented actions."""


class PerceptionError(LfeError, ValueError):
    """A frame handed to the perception pipeline is not a valid image."""


class DatasetError(LfeError):
    """A dataset file is missing, truncated, corrupted or of a foreign format version."""


class StateMapError(LfeError):
    """A state map is unfitted, corrupted, or of a foreign format version."""


class RenderError(LfeError, RuntimeError):
    """Off-screen rendering could not be set up (no working OpenGL backend)."""


class FeatureError(LfeError, ValueError):
    """Feature vectors handed to the library are of the wrong shape or not finite enough to use."""


class EpisodeError(LfeError, RuntimeError):
    """A simulator or environment is stepped before ``reset`` or after its episode ended."""


class OutputError(LfeError):
    """An output path cannot be written (checked before long work starts).

    Its parent is a file, it is a folder where a file is expected (or the reverse), its folder
    cannot be created, or the filesystem refuses writes there (read-only, no permission).
    """


class OutputLockedError(OutputError):
    """Another live ``lfe`` process is writing the same output (it holds the output's lock)."""


def check_keys(
    given: Iterable[Any],
    known: Iterable[Any],
    *,
    what: str = "",
    source: str | None = None,
    error: type[Exception] = ConfigError,
) -> None:
    """Refuse keys of ``given`` (a mapping or any iterable of keys) that are not in ``known``.

    The one wording of the check, everywhere a settings mapping is read::

        [<source>: ]unknown <what> key(s) ['bad', ...]; known: ['a', 'b', ...]

    Both lists are sorted (by ``str``, so mixed key types do not fail). ``what`` names the kind
    of settings (``"SceneConfig"``; empty for plain "key(s)"), ``source`` where they came from
    (a file, an option), ``error`` the error class to raise.
    """
    known_set = set(known)
    unknown = sorted(set(given) - known_set, key=str)
    if unknown:
        noun = f"{what} key(s)" if what else "key(s)"
        where = f"{source}: " if source else ""
        raise error(f"{where}unknown {noun} {unknown}; known: {sorted(known_set, key=str)}")
