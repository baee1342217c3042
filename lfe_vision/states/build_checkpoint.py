"""A build's checkpoint, written after every level and read on resume.

The map, the level reports and the counters (JSON) beside the kept positives and the last
coverage check's episodes (NPZ).
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from lfe_vision.checkpoint import READ_ERRORS, Checkpoint
from lfe_vision.errors import StateMapError
from lfe_vision.states import runner as proto
from lfe_vision.states.levels import LevelReport, Positives
from lfe_vision.states.statemap import StateMap

#: A kept level's positives: (vectors, actions, level, keys).
KeptPart = tuple[np.ndarray, np.ndarray, int, np.ndarray]


def build_checkpoint(path: Path, params: dict[str, Any]) -> Checkpoint:
    """The checkpoint pair ``path`` (JSON) + ``path.with_suffix(".npz")`` of a build."""
    return Checkpoint(
        path,
        format="lfe-build-checkpoint",
        version=3,
        settings={"builder": params},
        ignore=("max_levels",),
        what="build checkpoint",
        error=StateMapError,
        layout="json+npz",
        unreadable_hint="remove both files or build without --resume",
        mismatch_hint="remove it or build with the same settings",
    )


def save_build(
    ckpt: Checkpoint,
    smap: StateMap,
    reports: list[LevelReport],
    steps: int,
    cov: float,
    done: bool,
    kept: list[KeptPart],
    check_log: proto.EpisodeLog | None,
    stored: proto.TrialResults | None = None,
) -> None:
    """Progress after a level: JSON (map, reports, counters) + NPZ (the rest).

    The NPZ holds the kept positives, the last check's episodes and the stored trials of
    unsolved starts (``reuse_trials``).
    """
    positives = Positives.concat(kept)
    arrays = {
        "vectors": positives.vectors,
        "actions": positives.actions,
        "levels": positives.levels,
        "keys": positives.keys,
    }
    if check_log is not None:
        arrays.update(check_log.arrays("check_"))
    if stored is not None:
        arrays.update(stored.arrays("stored_"))
    state = {
        "state_map": smap.to_dict(),
        "levels": [asdict(r) for r in reports],
        "search_steps": int(steps),
        "coverage": cov,
        "finished": bool(done),
    }
    ckpt.save(arrays, state)


def load_build(ckpt: Checkpoint):
    """Read a build's checkpoint (None when there is none); errors name the damaged file.

    Returns ``(state map, reports, search steps, coverage, finished, kept parts, check log,
    stored trials)``.
    """
    loaded = ckpt.load()
    if loaded is None:
        return None
    arrays, doc = loaded
    try:
        smap = StateMap.from_dict(doc["state_map"], source=str(ckpt.path))
        reports = [LevelReport(**r) for r in doc["levels"]]
        vec, act, lev, key = (arrays[k] for k in ("vectors", "actions", "levels", "keys"))
        steps, cov, finished = int(doc["search_steps"]), float(doc["coverage"]), doc["finished"]
        check_log = proto.EpisodeLog.from_arrays(arrays, "check_")
        stored = proto.TrialResults.from_arrays(arrays, "stored_")
    except READ_ERRORS as exc:
        raise ckpt.unreadable(exc) from None
    kept = [(vec[lev == lv], act[lev == lv], int(lv), key[lev == lv]) for lv in np.unique(lev)]
    return smap, reports, steps, cov, finished, kept, check_log, stored
