"""How the harness's processes end: workers die with their parent; SIGTERM acts as Ctrl-C.

**Worker processes die with their parent.** ``die_with_parent`` runs first in every spawned
worker (the local backend of ``execution.run_jobs``, which the dataset writer and the rendered
episodes use): on Linux it asks the kernel (``prctl(PR_SET_PDEATHSIG, SIGKILL)``) to kill the
worker when its parent dies, whatever killed the parent (SIGKILL included), then checks
``os.getppid()`` in case the parent died before the request was made. The signal is tied to the
parent *thread* that started the worker; the pools start their workers from the main thread.
Elsewhere than Linux it only makes the ``getppid`` check.

**SIGTERM behaves like Ctrl-C.** ``sigterm_as_interrupt`` (a context manager and decorator)
makes SIGTERM raise ``KeyboardInterrupt`` in the main thread while the long harness functions
run, and restores the previous handler afterwards: finished work is kept, the pool is stopped,
temporary work removed and the resume hint printed exactly as after Ctrl-C, and ``lfe`` prints
"interrupted" and exits with status 130.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator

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


def ignore_sigterm() -> None:
    """Ignore SIGTERM from now on: the ``lfe`` script's last ``atexit`` hook (``console_main``).

    After it, the interpreter puts the signals Python handles back to their default action (a
    SIGTERM would then report a finished run as "killed by SIGTERM") but leaves an ignored one
    ignored; no Python handler could run there anyway.
    """
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
