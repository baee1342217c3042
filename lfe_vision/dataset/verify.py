"""Check a dataset folder completely and report every problem at once, each naming its file.

Checks: the metadata file (format, version, completeness, keys, counts); per episode its folder,
``episode.json`` (equal to the record in ``dataset.json``), every recorded file (present, size,
SHA-256), every PNG (decodes to the expected shape), the step table (columns, types, one row per
frame, values in range); files that are not part of the dataset; leftovers of an interrupted make.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from lfe_vision.dataset.format import (
    EPISODE_FILE,
    EPISODES_DIR,
    METADATA_FILE,
    OUTCOME_NAMES,
    SEGMENTATION_DIR,
    STEPS_FILE,
    TMP_DIR,
    decode_png,
    file_problem,
    load_json,
)
from lfe_vision.dataset.reader import check_metadata, read_steps_table
from lfe_vision.errors import DatasetError
from lfe_vision.features import FEATURE_NAMES
from lfe_vision.outputs import DIR_LOCK


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a dataset: the file (relative to the dataset folder) and what."""

    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


@dataclass(frozen=True)
class VerifyReport:
    """The outcome of ``verify_dataset``."""

    root: Path
    problems: tuple[Problem, ...]
    episodes: int = 0
    frames: int = 0
    files_checked: int = 0
    bytes_checked: int = 0

    @property
    def ok(self) -> bool:
        """True when nothing is wrong."""
        return not self.problems

    def to_dict(self) -> dict:
        """JSON-friendly summary."""
        return {
            "root": str(self.root),
            "ok": self.ok,
            "episodes": self.episodes,
            "frames": self.frames,
            "files_checked": self.files_checked,
            "bytes_checked": self.bytes_checked,
            "problems": [str(p) for p in self.problems],
        }


@dataclass
class _Collector:
    problems: list[Problem] = field(default_factory=list)
    files: int = 0
    nbytes: int = 0

    def add(self, path: str, message: str) -> None:
        self.problems.append(Problem(path, message))


def verify_dataset(path: str | Path, *, images: bool = True) -> VerifyReport:
    """Check every file of the dataset at ``path``; never raises for a bad dataset.

    ``images=False`` skips decoding the PNGs (the slowest check, about 5 ms a frame) and keeps
    everything else, checksums included: a PNG whose size and SHA-256 equal its record holds
    the bytes the writer encoded. ``lfe dataset export`` checks its source this way.
    """
    root = Path(path)
    out = _Collector()
    if not root.is_dir():
        return VerifyReport(root, (Problem(str(root), "no such dataset folder"),))
    try:
        meta = load_json(root / METADATA_FILE, "dataset metadata")
    except DatasetError as exc:
        return VerifyReport(root, (Problem(METADATA_FILE, _unnamed(exc, root / METADATA_FILE)),))
    found = check_metadata(meta)
    for msg in found.problems:
        out.add(METADATA_FILE, msg)
    if found.fatal:
        return VerifyReport(root, tuple(out.problems))
    cam = meta["camera"]
    shape = (int(cam["height"]), int(cam["width"]))
    frames = 0
    names = set()
    for pos, rec in enumerate(meta["episodes"]):
        if pos in found.bad_records:
            continue
        names.add(rec["name"])
        frames += rec["n_frames"]
        _verify_episode(root, rec, shape, out, images)
    ep_root = root / EPISODES_DIR
    if ep_root.is_dir():
        for child in sorted(ep_root.iterdir()):
            if child.name not in names:
                out.add(f"{EPISODES_DIR}/{child.name}", "not an episode of this dataset")
    elif meta["episodes"]:
        out.add(EPISODES_DIR, "missing folder")
    if (root / TMP_DIR).exists():
        out.add(TMP_DIR, "leftover of an interrupted make (run make again with --resume)")
    for child in sorted(root.iterdir()):
        # DIR_LOCK: the writer's advisory lock (``lfe_vision.outputs``), not data.
        if child.name not in (METADATA_FILE, EPISODES_DIR, TMP_DIR, DIR_LOCK):
            out.add(child.name, "not part of the dataset format")
    return VerifyReport(
        root, tuple(out.problems), len(meta["episodes"]), frames, out.files, out.nbytes
    )


def _unnamed(exc: DatasetError, path: Path) -> str:
    """The message of ``load_json``'s error without the path (a ``Problem`` names the file)."""
    return str(exc).replace(f" {path}", "", 1)


def _verify_episode(
    root: Path, rec: dict, shape: tuple[int, int], out: _Collector, images: bool
) -> None:
    name = rec["name"]
    folder = root / EPISODES_DIR / name
    rel_folder = f"{EPISODES_DIR}/{name}"
    if not folder.is_dir():
        out.add(rel_folder, "missing episode folder")
        return
    ep_json = f"{rel_folder}/{EPISODE_FILE}"
    try:
        own = load_json(folder / EPISODE_FILE, "episode record")
        if own != rec:
            out.add(ep_json, "differs from the episode's record in dataset.json")
    except DatasetError as exc:
        out.add(ep_json, _unnamed(exc, folder / EPISODE_FILE))
    files = rec["files"]
    for rel in sorted(files):
        entry = files[rel]
        shown = f"{rel_folder}/{rel}"
        try:
            data = (folder / rel).read_bytes()
        except FileNotFoundError:
            out.add(shown, "missing")
            continue
        except OSError as exc:
            out.add(shown, f"cannot be read ({exc})")
            continue
        out.files += 1
        out.nbytes += len(data)
        problem = file_problem(data, entry)
        bad = [] if problem is None else [problem]
        if rel.endswith(".png") and images:
            try:
                decode_png(data, shown, labels=rel.startswith(SEGMENTATION_DIR), shape=shape)
            except DatasetError as exc:
                bad.append(str(exc).split(": ", 1)[-1])
        elif rel == STEPS_FILE:
            try:
                table = read_steps_table(data, Path(shown), rec["n_frames"])
                bad.extend(_value_problems(table, rec))
            except DatasetError as exc:
                bad.append(str(exc).split(": ", 1)[-1])
        if bad:
            out.add(shown, "; ".join(bad))
    known = set(files) | {EPISODE_FILE}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if p.is_file() and rel not in known:
            out.add(f"{rel_folder}/{rel}", "not part of the episode")


def _value_problems(table: pa.Table, rec: dict) -> list[str]:
    """Range and consistency checks of a step table's values."""
    bad = []
    col = {n: table.column(n).to_numpy(zero_copy_only=False) for n in table.schema.names}
    if not (col["episode"] == rec["index"]).all():
        bad.append(f"column 'episode' is not {rec['index']} throughout")
    action = col["action"]
    if not ((action[:-1] >= 0) & (action[:-1] <= 8)).all() or action[-1] != -1:
        bad.append("column 'action' must be 0..8 on every frame but the last, -1 on the last")
    outcome = col["outcome"]
    if not np.isin(outcome, list(OUTCOME_NAMES)).all():
        bad.append("column 'outcome' holds unknown codes")
    elif (outcome[:-1] != 0).any() or OUTCOME_NAMES[int(outcome[-1])] != rec["outcome"]:
        bad.append(f"column 'outcome' must be running until the last row, then {rec['outcome']!r}")
    if np.any(np.diff(col["time"]) <= 0):
        bad.append("column 'time' is not increasing")
    for flag, names in (("ball_visible", FEATURE_NAMES[:2]), ("goal_visible", FEATURE_NAMES[2:])):
        vals = np.stack([col[n] for n in names], axis=1)
        if not np.array_equal(np.isfinite(vals).all(axis=1), col[flag]):
            bad.append(f"column {flag!r} disagrees with NaNs in {list(names)}")
    for side in ("ball_side", "goal_side"):
        if not np.isin(col[side], (-1, 0, 1)).all():
            bad.append(f"column {side!r} must be -1, 0 or 1")
    return bad


def format_report(report: VerifyReport) -> str:
    """Human-readable report: one line per problem, then a summary line."""
    lines = [f"{report.root}/{p}" for p in report.problems]
    status = "OK" if report.ok else f"{len(report.problems)} problem(s)"
    lines.append(
        f"{report.root}: {status}; {report.episodes} episodes, {report.frames} frames, "
        f"{report.files_checked} files ({report.bytes_checked / 1e6:.1f} MB) checked"
    )
    return "\n".join(lines)


__all__ = ["Problem", "VerifyReport", "format_report", "verify_dataset"]
