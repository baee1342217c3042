"""The ``lfe`` command: one subcommand per module of ``tools/``.

Each subcommand lives in its own module in ``tools/`` (installed as ``lfe_vision.tools``) and
provides ``register(subparsers)``, which adds its parser and sets
``func`` to a function taking the parsed arguments and returning an exit status.

Examples::

    lfe demo --out out/demo
    lfe bench sim --json
"""

from __future__ import annotations

import argparse
import importlib
import shlex
import sys

#: Subcommand modules, in the order ``lfe --help`` lists them.
SUBCOMMANDS = (
    "demo",
    "build-states",
    "replay",
    "qlearn",
    "peers",
    "robustness",
    "reproduce",
    "study",
    "bench",
    "dataset",
    "tune",
)


#: How an interrupted long command resumes: run it again with this flag added ("": the same
#: command resumes by itself). Their checkpoints are docs/architecture.md's "Resume" table.
RESUME_FLAGS = {
    "build-states": "--resume",
    "qlearn": "--resume",
    "peers": "--resume",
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


def build_parser() -> argparse.ArgumentParser:
    """The ``lfe`` argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="lfe",
        description="lfe-vision: a camera-driven robot learns to shoot a ball into a goal from "
        "pixels (simulator, perception, datasets, state-space construction, benchmarks).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMANDS:
        importlib.import_module(f"lfe_vision.tools.{name.replace('-', '_')}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``lfe`` console script."""
    from lfe_vision.errors import LfeError
    from sim_render.harness.shutdown import sigterm_as_interrupt

    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    try:
        with sigterm_as_interrupt():  # SIGTERM (kill, a scheduler's stop) ends it like Ctrl-C
            return int(args.func(args) or 0)
    except LfeError as exc:
        print(f"lfe {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lfe {args.command}: interrupted", file=sys.stderr)
        again = resume_command(args.command, argv)
        if again is not None:
            print(
                f"lfe {args.command}: finished work is kept; resume with: {again}", file=sys.stderr
            )
        return 130
    except OSError as exc:  # a full disk, a read-only filesystem, ... during the command
        import errno

        writing = exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG)
        verb = "write" if writing else "read" if exc.errno == errno.ENOENT else "write/read"
        paths = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
        what = f"cannot {verb} {paths}" if paths else f"cannot {verb} a file"
        print(f"lfe {args.command}: error: {what}: {exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
