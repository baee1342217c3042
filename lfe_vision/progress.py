"""Progress of long per-episode work on a stream (``lfe dataset make``, ``lfe dataset export``).

On a terminal one line is updated in place; otherwise (a log file, a pipe) a line is printed
at most every two seconds and once at the end, so logs stay short. ``None`` as the stream is
quiet.
"""

from __future__ import annotations

import time
from typing import IO


class EpisodeProgress:
    """``LABEL: 3/16 episodes, 180 frames VERB, 95.2 frames/s, ETA 12 s`` after each episode."""

    def __init__(
        self,
        stream: IO[str] | None,
        total: int,
        done: int,
        frames_hint: float,
        *,
        label: str = "make",
        verb: str = "written",
    ) -> None:
        self.stream, self.total, self.done = stream, total, done
        self.start = time.perf_counter()
        self.frames = 0
        self.frames_hint = frames_hint  # frames an episode still to do holds (for the ETA)
        self.label, self.verb = label, verb
        self.last = 0.0
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())

    def update(self, frames: int) -> None:
        """One more episode of ``frames`` frames is done."""
        self.done += 1
        self.frames += frames
        now = time.perf_counter()
        if self.stream is None or (
            not self.tty and now - self.last < 2.0 and self.done < self.total
        ):
            return
        self.last = now
        dt = now - self.start
        fps = self.frames / dt if dt > 0 else 0.0
        left = (self.total - self.done) * self.frames_hint / fps if fps > 0 else float("nan")
        line = (
            f"{self.label}: {self.done}/{self.total} episodes, {self.frames} frames {self.verb}, "
            f"{fps:.1f} frames/s, ETA {left:.0f} s"
        )
        end = "\n" if not self.tty or self.done == self.total else ""
        print(("\r" if self.tty else "") + line, end=end, file=self.stream, flush=True)
