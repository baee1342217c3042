"""Argument checks of the ``lfe`` options, and how the harness's processes end.

**Numeric options.** Every numeric option of every ``lfe`` subcommand is parsed by one of the
type functions below (``type=positive_int`` ...). A bad value is argparse's one-line usage
error (``lfe CMD: error: argument --x: must be an integer >= 1, got '0'``, exit status 2)
before anything runs. Options whose default depends on something else default to None in the
parser, and the harness functions they feed use ``x if x is not None else default``, so a 0
is never silently replaced by a default.

**Worker processes die with their parent.** ``die_with_parent`` is the initializer (or the first
call of the initializer) of every spawned worker (``dataset_writer``'s pool, the
``episodes`` pool): on Linux it asks the kernel (``prctl(PR_SET_PDEATHSIG, SIGKILL)``) to kill
the worker when its parent dies, whatever killed the parent (SIGKILL included), then checks
``os.getppid()`` in case the parent died before the request was made. The signal is tied to the
parent *thread* that started the worker; both pools start their workers from the main thread
(``multiprocessing.Pool`` replaces a dead worker from its handler thread, which lives as long as
the pool). Elsewhere than Linux it only makes the ``getppid`` check.

**SIGTERM behaves like Ctrl-C.** ``sigterm_as_interrupt`` (a context manager and decorator)
makes SIGTERM raise ``KeyboardInterrupt`` in the main thread while the long harness functions
run, and restores the previous handler afterwards: finished work is kept, the pool is stopped,
temporary work removed and the resume hint printed exactly as after Ctrl-C, and ``lfe`` prints
"interrupted" and exits with status 130.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import threading
from collections.abc import Iterator

_INT_WORDS = {1: "an integer >= 1", 0: "an integer >= 0"}


def _int(text: str, lo: int) -> int:
    try:
        value = int(text)
    except (TypeError, ValueError):
        value = None
    if value is None or value < lo:
        raise argparse.ArgumentTypeError(f"must be {_INT_WORDS[lo]}, got {text!r}")
    return value


def _float(text: str, ok, what: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        value = math.nan
    if not math.isfinite(value) or not ok(value):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1: counts for which 0 makes no sense (episodes, workers, steps, ...)."""
    return _int(text, 1)


def nonnegative_int(text: str) -> int:
    """An integer >= 0: seeds, and counts for which 0 means none (episodes to record)."""
    return _int(text, 0)


def positive_float(text: str) -> float:
    """A finite number > 0."""
    return _float(text, lambda v: v > 0, "a number > 0")


def probability(text: str) -> float:
    """A number in [0, 1]."""
    return _float(text, lambda v: 0 <= v <= 1, "a number in [0, 1]")


def positive_probability(text: str) -> float:
    """A number in (0, 1]: rates, discounts, precision and coverage targets."""
    return _float(text, lambda v: 0 < v <= 1, "a number in (0, 1]")


def index_list(text: str) -> list[int]:
    """Comma-separated indices, each an integer >= 0 (``lfe dataset view --episodes 0,2``)."""
    try:
        values = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        values = [-1]
    if not values or min(values) < 0:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers >= 0, got {text!r}")
    return values


# Process lifetime ---------------------------------------------------------------------------
_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int | None = None) -> None:
    """In a worker: be killed (SIGKILL) when the parent process dies; exit now if it has.

    ``parent_pid``: the parent's pid as the parent saw it (default: the current parent).
    """
    parent_pid = os.getppid() if parent_pid is None else parent_pid
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl: the check below only
            pass
    if os.getppid() != parent_pid:  # the parent died before the request took effect
        os._exit(1)


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While inside: SIGTERM raises KeyboardInterrupt (main thread only; else a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)
