"""``lfe bench export --format coco|lerobot``: frames exported per second, against the reader.

The source is the committed ``reference_clean`` dataset tiled to the size wanted (its episodes
repeated, frames and labels hard-linked, each step table rewritten with its new episode index:
a valid dataset that ``verify`` accepts), so no rendering is needed. Each repeat first reads the
whole source with the dataset reader (every frame decoded, every step table read: the reader's
own speed), then runs ``lfe dataset export`` on it in a fresh process, whose own timing
(``--json``: source check to swap, without the interpreter's start) gives frames/s and whose
peak RSS is taken from the kernel (``wait4``). Reported: the medians of both speeds, the
median of the per-repeat ratios export / read, and the peak RSS of the export at the workload's
size (2,000 frames) and at ten times it (20,000 frames): equal RSS means memory bounded by one
episode, not by the dataset.
Targets: >= 200 frames/s for COCO, >= 100 frames/s for LeRobot.

Examples::

    lfe bench export --format coco --json
    lfe bench export --format lerobot --json --repeats 3 --out out/bench_export_lerobot.json
"""

from __future__ import annotations

import copy
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from lfe_vision.dataset import Dataset
from lfe_vision.dataset.format import (
    EPISODE_FILE,
    EPISODES_DIR,
    METADATA_FILE,
    PARQUET_COMPRESSION,
    STEPS_FILE,
    dump_json,
    episode_name,
    sha256_file,
)
from lfe_vision.errors import ConfigError
from lfe_vision.evaluation import paired_ratio

REFERENCE = Path(__file__).resolve().parents[2] / "datasets" / "reference" / "reference_clean"
TARGET_FPS = {"coco": 200.0, "lerobot": 100.0}


def tiled_source(root: Path, episodes: int, reference: Path = REFERENCE) -> Path:
    """Write at ``root`` a dataset of ``episodes`` episodes, the reference's repeated."""
    ref = Dataset.open(reference)
    records = []
    for i in range(episodes):
        src = ref[i % len(ref)]
        rec = copy.deepcopy(src.record)
        rec["index"], rec["name"] = i, episode_name(i)
        folder = root / EPISODES_DIR / rec["name"]
        for rel in rec["files"]:
            if rel != STEPS_FILE:
                (folder / rel).parent.mkdir(parents=True, exist_ok=True)
                os.link(src.path / rel, folder / rel)
        table = src.table()
        col = table.schema.get_field_index("episode")
        table = table.set_column(col, "episode", pa.array([i] * len(src), pa.int32()))
        pq.write_table(table, folder / STEPS_FILE, compression=PARQUET_COMPRESSION)
        size = (folder / STEPS_FILE).stat().st_size
        rec["files"][STEPS_FILE] = {"sha256": sha256_file(folder / STEPS_FILE), "bytes": size}
        (folder / EPISODE_FILE).write_bytes(dump_json(rec))
        records.append(rec)
    meta = dict(ref.metadata, name=f"{ref.name}_x{episodes}", episodes=records)
    meta["n_episodes"], meta["n_frames"] = episodes, sum(r["n_frames"] for r in records)
    (root / METADATA_FILE).write_bytes(dump_json(meta))
    return root


def read_speed(source: Path) -> float:
    """Frames per second of the dataset reader over ``source`` (frames decoded, tables read)."""
    start = time.perf_counter()
    ds = Dataset.open(source)
    for ep in ds:
        ep.steps()
        for _ in ep.frames:
            pass
    return ds.n_frames / (time.perf_counter() - start)


def export_run(source: Path, fmt: str, out: Path) -> dict[str, Any]:
    """``lfe dataset export`` in a fresh process: its speed and peak RSS (MB).

    ``frames_per_second`` is the export's own (from the source check to the swap, as
    ``--json`` reports it); ``command_seconds`` adds the interpreter's start and imports.
    """
    cmd = [sys.executable, "-m", "lfe_tools.cli.lfe", "dataset", "export", str(source)]
    cmd += ["--format", fmt, "--out", str(out), "--quiet", "--json"]
    start = time.perf_counter()
    with tempfile.TemporaryFile() as stdout, tempfile.TemporaryFile() as stderr:
        proc = subprocess.Popen(cmd, stdout=stdout, stderr=stderr)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        seconds = time.perf_counter() - start
        stdout.seek(0)
        stderr.seek(0)
        if proc.returncode != 0:
            err = stderr.read().decode().strip()
            raise ConfigError(f"the export failed (exit {proc.returncode}): {err}")
        result = json.loads(stdout.read())
    return {
        "frames": result["frames"],
        "seconds": result["seconds"],
        "frames_per_second": result["frames_per_second"],
        "command_seconds": round(seconds, 3),
        "peak_rss_mb": round(usage.ru_maxrss / 1024, 1),  # Linux: kB
    }


def run(settings: Any) -> dict[str, Any]:
    """Measure and return the benchmark's JSON object (``settings.format``: coco or lerobot)."""
    fmt = getattr(settings, "format", None) or "coco"
    if fmt not in TARGET_FPS:
        raise ConfigError(f"--format must be one of {sorted(TARGET_FPS)}, got {fmt!r}")
    quick = bool(getattr(settings, "quick", False))
    repeats = 1 if quick else max(1, int(getattr(settings, "repeats", 5)))
    episodes = 6 if quick else 50  # 40 frames each
    load_before = os.getloadavg()[0]
    runs, rss = [], {}
    with tempfile.TemporaryDirectory(prefix="lfe-bench-export-") as tmp:
        small = tiled_source(Path(tmp) / "source", episodes)
        for r in range(repeats):
            read = read_speed(small)
            res = export_run(small, fmt, Path(tmp) / f"out{r}")
            shutil.rmtree(Path(tmp) / f"out{r}")
            runs.append({"read_frames_per_second": round(read, 2), **res})
        rss[runs[0]["frames"]] = statistics.median(x["peak_rss_mb"] for x in runs)
        big = tiled_source(Path(tmp) / "big", episodes * 10)
        big_run = export_run(big, fmt, Path(tmp) / "out_big")
        rss[big_run["frames"]] = big_run["peak_rss_mb"]
    read = statistics.median(x["read_frames_per_second"] for x in runs)
    fps = statistics.median(x["frames_per_second"] for x in runs)
    pairs = [v for x in runs for v in (x["read_frames_per_second"], x["frames_per_second"])]
    return {
        "target": "export",
        "format": fmt,
        "workload": {
            "source": "reference_clean tiled",
            "episodes": episodes,
            "frames": runs[0]["frames"],
            "frames_per_episode": 40,
            "repeats": repeats,
            "quick": quick,
        },
        "read_frames_per_second": round(read, 2),
        "export_frames_per_second": round(fps, 2),
        "export_over_read": round(paired_ratio(pairs), 3),
        "target_frames_per_second": TARGET_FPS[fmt],
        "meets_frames_per_second": bool(fps >= TARGET_FPS[fmt]),
        "peak_rss_mb_by_frames": {str(k): v for k, v in sorted(rss.items())},
        "large_export_frames_per_second": big_run["frames_per_second"],
        "load_average_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        "runs": runs,
    }
