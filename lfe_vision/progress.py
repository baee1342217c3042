"""Progress of long work: one callback type, one line of text per step, an ETA on counted work.

Every long-running function takes ``progress: Progress | None`` (None: quiet) and calls it with
one line of text per step (a level built, a chunk of episodes run, an episode written), never
per internal candidate. ``Steps`` counts the steps of work whose total is known and writes each
line with an ETA. The CLI shows progress one way: ``cli_progress`` (each line on stderr).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable

#: The one progress callback: called with one line of text per step of long work.
Progress = Callable[[str], None]


def eta_text(seconds: float) -> str:
    """``"12 s"``, ``"3 min 05 s"``; ``"?"`` before any step has been timed."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = round(seconds)
    return f"{s} s" if s < 120 else f"{s // 60} min {s % 60:02d} s"


class Steps:
    """``LABEL: 3/16 UNIT, NOTE, ETA 12 s`` after each step (to ``progress``; None: quiet).

    The ETA is the mean time of the steps done so far (since construction) times the steps
    left. ``every``: at most one line per ``every`` seconds, and always the last one, so that
    logs of fast work stay short. ``clock``: the time source (tests give their own).
    """

    def __init__(
        self,
        progress: Progress | None,
        total: int,
        *,
        label: str,
        unit: str = "steps",
        done: int = 0,
        every: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.progress, self.total, self.done = progress, total, done
        self.label, self.unit, self.every, self.clock = label, unit, every, clock
        self.start = clock()
        self.first = done
        self.last = -math.inf

    @property
    def elapsed(self) -> float:
        """Seconds since construction."""
        return self.clock() - self.start

    def eta(self) -> float:
        """Seconds left at the mean pace so far (NaN before any step of this run)."""
        ran = self.done - self.first
        if ran <= 0:
            return float("nan")
        return (self.total - self.done) * self.elapsed / ran

    def advance(self, n: int = 1, note: str = "") -> None:
        """``n`` more steps are done; report them (``note``: what else to say about them)."""
        self.done += n
        if self.progress is None:
            return
        now = self.clock()
        if now - self.last < self.every and self.done < self.total:
            return
        self.last = now
        extra = f", {note}" if note else ""
        self.progress(
            f"{self.label}: {self.done}/{self.total} {self.unit}{extra}, "
            f"ETA {eta_text(self.eta())}"
        )


def cli_progress(quiet: bool = False) -> Progress | None:
    """How the CLI shows progress: each line on stderr at once; None (quiet) with ``quiet``."""
    if quiet:
        return None
    return lambda line: print(line, file=sys.stderr, flush=True)


__all__ = ["Progress", "Steps", "cli_progress", "eta_text"]
