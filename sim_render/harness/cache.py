"""One cache/resume mechanism for experiment runs (``lfe reproduce``, ``lfe robustness``).

A ``RunCache`` stores one JSON file per finished step, ``OUT/FOLDER/KEY.json`` (``FOLDER``:
``rows`` unless told), each written through the project's one atomic writer
(``lfe_vision.jsonfile.write_json``), so an interrupted run leaves whole steps only and continues
where it stopped when started again.

A run with ``settings`` records them in ``OUT/run.json`` and refuses a folder holding a run of
other settings (``ConfigError``) unless ``restart``, which discards only the folders the cache
owns. Without ``settings`` the keys themselves name everything a step depends on (a
content-addressed cache: runs of different settings share the folder).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from lfe_vision.errors import ConfigError
from lfe_vision.jsonfile import read_json, write_json


def json_default(x: Any) -> Any:
    """``json.dumps(default=...)`` for NumPy values: arrays as lists, scalars as numbers."""
    import numpy as np

    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def _describe(settings: dict) -> str:
    """A short name of a recorded run's settings for the refusal message."""
    scale = settings.get("scale") if isinstance(settings, dict) else None
    if isinstance(scale, dict) and "name" in scale:
        return str(scale["name"])
    return "other settings"


class RunCache:
    """One JSON file per finished step under ``out/folder``; a run continues from them.

    ``settings``: what every step of the run depends on (None: the keys say it);
    ``owned``: further folders under ``out`` the run writes (created, and discarded with the
    steps on ``restart``); ``indent``: of the step files.
    """

    RUN_FILE = "run.json"

    def __init__(
        self,
        out: str | Path,
        settings: dict | None,
        say: Callable[[str], None],
        restart: bool = False,
        *,
        folder: str = "rows",
        owned: Sequence[str] = (),
        indent: int | None = 1,
    ) -> None:
        self.out, self.say, self.indent = Path(out), say, indent
        self.folder = self.out / folder
        folders = [folder, *(f for f in owned if f != folder)]
        if settings is not None:
            path = self.out / self.RUN_FILE
            if path.exists():
                recorded = read_json(path, what="run file", error=ConfigError)
                if recorded != settings:
                    if not restart:
                        raise ConfigError(
                            f"{self.out} holds a run at another scale or seed "
                            f"({_describe(recorded)}); use another --out, "
                            "or --restart to discard it"
                        )
                    say(f"  {self.out} holds a run with other settings: starting again")
                    for sub in folders:  # only what this run wrote
                        shutil.rmtree(self.out / sub, ignore_errors=True)
        for sub in folders:
            (self.out / sub).mkdir(parents=True, exist_ok=True)
        if settings is not None:
            write_json(self.out / self.RUN_FILE, settings, indent=1, default=json_default)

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
        write_json(path, value, indent=self.indent, default=json_default)
        return value
