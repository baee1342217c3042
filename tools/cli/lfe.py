"""The ``lfe`` command: one subcommand per module of ``tools/``.

Each subcommand lives in its own module in ``tools/`` (installed as ``lfe_tools.cli``) and
provides ``register(subparsers)``, which adds its parser and sets
``func`` to a function taking the parsed arguments and returning an exit status.

Examples::

    lfe demo --out out/demo
    lfe bench sim --json
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import importlib
import os
import shlex
import signal
import sys

#: Subcommand modules, in the order ``lfe --help`` lists them.
SUBCOMMANDS = (
    *("demo", "build-states", "replay", "qlearn", "peers", "tune-peers", "robustness"),
    *("reproduce", "study", "bench", "dataset", "tune"),
)


#: How an interrupted long command resumes: run it again with this flag added ("": the same
#: command resumes by itself). Their checkpoints are docs/architecture.md's "Resume" table.
RESUME_FLAGS = {
    "build-states": "--resume",
    "qlearn": "--resume",
    "peers": "--resume",
    "tune-peers": "",
    "reproduce": "",
    "robustness": "",
    "study": "",
}


def resume_command(command: str, argv: list[str]) -> str | None:
    """The command line that resumes ``lfe ARGV`` after an interrupt (None: not resumable)."""
    flag = RESUME_FLAGS.get(command)
    if flag is None:
        return None
    extra = [flag] if flag and flag not in argv else []
    return shlex.join(["lfe", *argv, *extra])


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``lfe`` parser: every subcommand, or only ``command`` (all a run needs)."""
    parser = argparse.ArgumentParser(
        prog="lfe",
        description="lfe-vision: a camera-driven robot learns to shoot a ball into a goal from "
        "pixels (simulator, perception, datasets, state-space construction, benchmarks).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    # each module imports what its defaults come from (the builder, trainers): seconds for all
    for name in (command,) if command in SUBCOMMANDS else SUBCOMMANDS:
        importlib.import_module(f"lfe_tools.cli.{name.replace('-', '_')}").register(sub)
    return parser


def console_main() -> None:
    """The ``lfe`` console script: ``main``, with SIGTERM handled for the process's whole life.

    While the command runs, SIGTERM ends it like Ctrl-C (status 130, resume hint). Once the
    command has ended, its status is decided and its files are written: a SIGTERM then (during
    the interpreter's teardown, which can take a second with native libraries loaded) ends the
    process at once with that status instead of the default action's "killed by SIGTERM".
    The interpreter's last stage, after every other ``atexit`` hook, puts Python's signal
    handlers back to the default action; from there on SIGTERM is ignored (``ignore_sigterm``),
    so that a SIGTERM then cannot turn the finished run into "killed by SIGTERM" either.
    """
    from lfe_tools.running.shutdown import ignore_sigterm

    status: list[int | None] = [None]
    atexit.register(ignore_sigterm)  # the first registered runs last

    def on_sigterm(signum, frame) -> None:
        if status[0] is None:
            raise KeyboardInterrupt(f"signal {signum}")
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, RuntimeError, ValueError):  # closed, or flushed by the main thread
                pass
        os._exit(status[0])

    signal.signal(signal.SIGTERM, on_sigterm)
    try:
        sys.exit(main(status=status))
    except SystemExit as exc:  # also argparse's --help and usage errors, before any status
        if status[0] is None:
            status[0] = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
        raise


def main(argv: list[str] | None = None, *, status: list[int | None] | None = None) -> int:
    """Run ``lfe ARGV`` and return its exit status (the console script is ``console_main``).

    ``status``: a one-item list the status is written into the moment it is known (the console
    script's SIGTERM handler reads it); without it SIGTERM acts as Ctrl-C only while the command
    runs, and the caller's handler is restored afterwards (``lfe`` run inside another program).
    """
    from lfe_tools.running.shutdown import sigterm_as_interrupt
    from lfe_vision.errors import LfeError

    # SIGTERM (kill, a scheduler's stop) ends the command like Ctrl-C; the console script's
    # handler does so already
    during = sigterm_as_interrupt() if status is None else contextlib.nullcontext()
    status = [None] if status is None else status
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((arg for arg in argv if not arg.startswith("-")), None)  # the subcommand
    args = build_parser(command).parse_args(argv)
    try:
        with during:
            status[0] = int(args.func(args) or 0)
        return status[0]
    except LfeError as exc:
        status[0] = 2
        print(f"lfe {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        status[0] = 130
        print(f"lfe {args.command}: interrupted", file=sys.stderr)
        again = resume_command(args.command, argv)
        if again is not None:
            print(
                f"lfe {args.command}: finished work is kept; resume with: {again}", file=sys.stderr
            )
        return 130
    except OSError as exc:  # a full disk, a read-only filesystem, ... during the command
        status[0] = 2
        import errno

        writing = exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG)
        verb = "write" if writing else "read" if exc.errno == errno.ENOENT else "write/read"
        paths = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
        what = f"cannot {verb} {paths}" if paths else f"cannot {verb} a file"
        print(f"lfe {args.command}: error: {what}: {exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    console_main()
