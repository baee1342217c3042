"""Soak: run each ``lfe`` command that loads pyarrow many times under load; count bad exits.

``make test-soak`` runs it. Why: a command that printed its result and then aborted in the
interpreter's teardown (``terminate called without an active exception``, exit 134, Apache
Arrow issue 34314) did so about once in 30 runs on a loaded 2-core machine, so a single run
proves nothing; 100 runs of each of the four commands beside two CPU-bound processes do
(they share the reader whose teardown aborted: a 1-in-30 fault there is missed by 400 runs
with probability (29/30)**400, about 1e-6).

Every command reads the committed reference dataset (3 episodes, 120 frames), so its expected
exit status is 0; any other status fails the soak, with the first lines of its stderr.
Runs go ``--jobs`` at a time (each is a fresh ``lfe`` process, as a user or a CI job starts
it). ``--record FILE`` writes the counts as JSON (docs/reliability.md quotes them).

    python tests/soak.py --runs 100 --jobs 2 --record out/soak.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATASET = ROOT / "datasets" / "reference" / "reference_clean"
LFE = [str(Path(sys.executable).parent / "lfe")]  # the console script a user runs
#: Every command that loads pyarrow without rendering (``lfe dataset make`` renders: its own
#: tests run it), with the exit status it must end with on the reference dataset.
COMMANDS: dict[str, tuple[list[str], int]] = {
    "dataset verify": (["dataset", "verify", str(DATASET)], 0),
    "dataset info": (["dataset", "info", str(DATASET), "--json"], 0),
    "dataset replay": (["dataset", "replay", str(DATASET), "--json"], 0),
    "dataset view": (["dataset", "view", str(DATASET), "--rrd", "{tmp}/view{n}.rrd"], 0),
}
#: Two busy processes: the load under which the teardown race showed (2 cores).
BURNER = "while True: pass"


def run_once(argv: list[str], n: int, tmp: Path, env: dict[str, str]) -> tuple[int, str]:
    """One run of ``lfe argv``: its exit status and the tail of its stderr."""
    args = [a.format(tmp=tmp, n=n) for a in argv]
    res = subprocess.run([*LFE, *args], capture_output=True, text=True, cwd=tmp, env=env)
    return res.returncode, res.stderr[-400:]


def soak(names: list[str], runs: int, jobs: int, tmp: Path, code: Path | None = None) -> dict:
    """Run each command ``runs`` times, ``jobs`` at a time, beside two CPU burners.

    ``code``: a checkout to import the project from instead (``PYTHONPATH``), to measure an
    older version with the same soak.
    """
    env = dict(os.environ)
    if code is not None:
        env["PYTHONPATH"] = str(code)
    burners = [subprocess.Popen([sys.executable, "-c", BURNER]) for _ in range(2)]
    record: dict = {"runs_per_command": runs, "jobs": jobs, "burners": 2, "commands": {}}
    try:
        for name in names:
            argv, expected = COMMANDS[name]
            t0 = time.perf_counter()
            with ThreadPoolExecutor(jobs) as pool:
                futures = [pool.submit(run_once, argv, n, tmp, env) for n in range(runs)]
                results = [f.result() for f in futures]
            statuses = Counter(code for code, _ in results)
            bad = [(code, err) for code, err in results if code != expected]
            record["commands"][name] = {
                "expected": expected,
                "statuses": {str(k): v for k, v in sorted(statuses.items())},
                "unexpected": len(bad),
                "seconds": round(time.perf_counter() - t0, 1),
                "first_unexpected_stderr": bad[0][1] if bad else None,
            }
            print(
                f"soak: lfe {name}: {runs} runs, {len(bad)} unexpected exit statuses "
                f"{dict(statuses)} ({record['commands'][name]['seconds']} s)",
                flush=True,
            )
    finally:
        for b in burners:
            b.kill()
            b.wait()
    record["unexpected"] = sum(c["unexpected"] for c in record["commands"].values())
    return record


def main(argv: list[str] | None = None) -> int:
    """Parse the options, soak, print the verdict; exit 1 on any unexpected status."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=100, help="runs of each command")
    p.add_argument("--jobs", type=int, default=2, help="runs at a time")
    p.add_argument("--commands", nargs="*", choices=list(COMMANDS), default=list(COMMANDS))
    p.add_argument("--record", type=Path, help="write the counts as JSON here")
    p.add_argument("--code", type=Path, help="import the project from this checkout instead")
    p.add_argument("--tmp", type=Path, default=ROOT / "out" / "soak", help="scratch folder")
    args = p.parse_args(argv)
    args.tmp.mkdir(parents=True, exist_ok=True)
    record = soak(args.commands, args.runs, args.jobs, args.tmp, args.code)
    if args.record:
        args.record.parent.mkdir(parents=True, exist_ok=True)
        args.record.write_text(json.dumps(record, indent=1) + "\n")
    for name, c in record["commands"].items():
        if c["unexpected"]:
            print(f"soak: lfe {name} first unexpected stderr:\n{c['first_unexpected_stderr']}")
    print(f"soak: {record['unexpected']} unexpected exit statuses in total")
    return 1 if record["unexpected"] else 0


if __name__ == "__main__":
    sys.exit(main())
