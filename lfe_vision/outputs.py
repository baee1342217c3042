"""Outputs of writing commands: checked up front, and locked while a command writes them.

``check_output(path, kind=...)`` fails at once, with an ``OutputError`` naming the path and the
reason, when an output cannot be written: a parent is a file, the path is a folder where a file
is expected (or the reverse), the folder cannot be created, or the filesystem refuses to create
a file there (read-only, no permission, full) -- tried with a probe file, since ``os.access``
says yes to root on a read-only mount.

``output_lock(path, command, kind=...)`` holds an advisory ``fcntl.flock`` lock on a lock file
beside the output while a command writes it: ``DIR/.lfe.lock`` for a folder output,
``.NAME.lock`` beside a file output ``NAME``. The lock file holds the holder's pid and command
line (JSON); a second writer is refused at once with an ``OutputLockedError`` naming them. The
kernel drops the lock when its holder dies, so a killed run never blocks the next one: the next
writer takes the stale lock file over and says so on stderr, naming the dead holder. A process
may take a lock it already holds again (nested calls). ``locks_outputs(out="dir", ...)``
decorates a harness entry point: it checks and locks the named arguments' paths (None: no such
output) before the function's body runs.

The lock file is written in place, not by ``jsonfile.atomic_path``: its inode is the lock.
"""

from __future__ import annotations

import fcntl
import functools
import inspect
import json
import os
import secrets
import shlex
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, Literal, TypeVar

from lfe_vision.errors import OutputError, OutputLockedError

#: The lock file of a folder output, inside the folder.
DIR_LOCK = ".lfe.lock"

Kind = Literal["file", "dir"]
F = TypeVar("F", bound=Callable[..., Any])

# lock path -> [depth, fd, pid] of the locks this process holds (re-entry from nested calls).
_HELD: dict[str, list[int]] = {}


def lock_path(path: str | Path, kind: Kind = "file") -> Path:
    """The lock file of the output ``path`` (``DIR/.lfe.lock`` or ``.NAME.lock`` beside it)."""
    path = Path(path)
    return path / DIR_LOCK if kind == "dir" else path.with_name(f".{path.name}.lock")


def command_line() -> str:
    """This process's command line as the lock reports it: ``lfe ARGS...``."""
    return "lfe " + shlex.join(sys.argv[1:])


def _probe(folder: Path) -> None:
    """Create and remove a file in ``folder``; raises the filesystem's ``OSError``."""
    name = folder / f".lfe-probe.{os.getpid()}.{secrets.token_hex(4)}"
    fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    os.close(fd)
    os.unlink(name)


def check_output(path: str | Path, *, kind: Kind = "file") -> Path:
    """Check that ``path`` can be written as a ``kind`` output; create its folder; return it.

    Raises:
        OutputError: naming ``path`` and why it cannot be written.
    """
    if kind not in ("file", "dir"):
        raise ValueError(f"kind must be 'file' or 'dir', got {kind!r}")
    path = Path(path)
    if kind == "file" and path.is_dir():
        raise OutputError(f"cannot write {path}: it is a folder, and a file is expected there")
    if kind == "dir" and path.exists() and not path.is_dir():
        raise OutputError(f"cannot write {path}: it is a file, and a folder is expected there")
    folder = path if kind == "dir" else path.parent
    for ancestor in (folder, *folder.parents):
        if ancestor.is_dir():
            break
        if ancestor.exists() or ancestor.is_symlink():
            raise OutputError(f"cannot write {path}: {ancestor} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the folder {folder} for {path}: {exc.strerror}") from None
    try:
        _probe(folder)
    except OSError as exc:
        reason = f"{folder} refuses new files ({exc.strerror})"
        raise OutputError(f"cannot write {path}: {reason}") from None
    return path


def _holder(fd: int) -> str:
    """``pid N (COMMAND)`` from a lock file, or a vaguer phrase when it is unreadable."""
    try:
        doc = json.loads(os.pread(fd, 65536, 0).decode())
        return f"pid {int(doc['pid'])} ({doc['command']})"
    except (OSError, ValueError, KeyError, TypeError):
        return "another process"


def _acquire(lock: Path, path: Path, command: str, option: str) -> int:
    """Open and flock ``lock``; write the holder; return the fd. Refuses a held lock at once."""
    for _ in range(20):  # retried only when a releasing holder removed the file meanwhile
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        except OSError as exc:
            raise OutputError(f"cannot create the lock file {lock}: {exc.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise OutputLockedError(
                f"{path} is being written by {holder}; wait for it or choose another {option}"
            ) from None
        except OSError as exc:
            os.close(fd)
            raise OutputError(f"cannot lock {lock}: {exc.strerror}") from None
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if not same:  # the previous holder removed this file while we waited for it
            os.close(fd)
            continue
        stale = _holder(fd) if os.fstat(fd).st_size else None
        if stale is not None:  # its holder died without releasing it (SIGKILL, power loss)
            print(
                f"lfe: removed the stale lock {lock} of {stale}, which ended without releasing it",
                file=sys.stderr,
            )
        doc = {"pid": os.getpid(), "command": command, "started": time.time()}
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(doc).encode(), 0)
        except OSError as exc:
            os.close(fd)
            raise OutputError(f"cannot write the lock file {lock}: {exc.strerror}") from None
        return fd
    raise OutputError(f"cannot lock {lock}: it keeps being replaced")  # pragma: no cover


@contextmanager
def output_lock(
    path: str | Path,
    command: str | None = None,
    *,
    kind: Kind = "file",
    option: str = "--out",
) -> Iterator[Path]:
    """Check ``path`` (``check_output``) and hold its lock for the block; yields the lock file.

    ``command``: what the refusal of a second writer reports (default: ``command_line()``);
    ``option``: the option the refusal tells the user to change.

    Raises:
        OutputLockedError: a live process holds the lock (named by pid and command line).
        OutputError: ``path`` cannot be written.
    """
    path = check_output(path, kind=kind)
    lock = lock_path(path, kind)
    key = os.path.realpath(lock)
    held = _HELD.get(key)
    if held is not None and held[2] == os.getpid():
        held[0] += 1
        try:
            yield lock
        finally:
            held[0] -= 1
        return
    fd = _acquire(lock, path, command or command_line(), option)
    _HELD[key] = [1, fd, os.getpid()]
    try:
        yield lock
    finally:
        del _HELD[key]
        try:
            os.unlink(lock)  # still holding it: a waiter re-checks the inode and retries
        except OSError:
            pass
        os.close(fd)


def locks_outputs(**kinds: Kind) -> Callable[[F], F]:
    """Decorate an entry point: lock its arguments named in ``kinds`` for the whole call.

    ``@locks_outputs(out="dir", rrd="file")``: before the body runs, every such argument that is
    not None is checked and locked (``output_lock``; the refusal names the option ``--NAME``).
    """

    def decorate(func: F) -> F:
        signature = inspect.signature(func)
        unknown = set(kinds) - set(signature.parameters)
        if unknown:
            raise TypeError(f"{func.__name__} has no arguments {sorted(unknown)}")

        @functools.wraps(func)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            bound = signature.bind(*args, **kwargs)
            bound.apply_defaults()
            with ExitStack() as stack:
                for name, kind in kinds.items():
                    value = bound.arguments[name]
                    if value is not None:
                        option = "--" + name.replace("_", "-")
                        stack.enter_context(output_lock(value, kind=kind, option=option))
                return func(*args, **kwargs)

        return wrapper  # type: ignore[return-value]

    return decorate
