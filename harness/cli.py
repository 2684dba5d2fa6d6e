"""``shbench`` command line: a thin layer over the Python API.

Each sub-command lives in ``harness/commands/<name>.py`` and exposes
``add_parser(subparsers)`` and ``run(args) -> int``. A :class:`UserError`
becomes one line on stderr and exit status 2; a real bug keeps its traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import importlib
import signal
import sys
import warnings

from .errors import UserError

INTERRUPTED = "interrupted; finished results are kept"
COMMANDS = ("project", "envmaps", "render", "sweep", "report", "compare", "bench", "gate", "representations", "scaleout",
            "estimate", "score")


class _OneLineParser(argparse.ArgumentParser):
    """An argument error is one line (what is wrong, and where the usage is), not the usage block; exit 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (usage: {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = _OneLineParser(
        prog="shbench",
        description="Benchmark spherical-harmonics lighting against Mitsuba 3 path tracing.",
    )
    parser.add_argument("--version", action="version", version=f"shbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        module = importlib.import_module(f".commands.{name.replace('-', '_')}", __package__)
        module.add_parser(sub)
    return parser


def _one_line_warning(message, category, filename, lineno, line=None):
    return f"shbench: warning: {message}\n"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    warnings.formatwarning = _one_line_warning
    try:
        if getattr(args, "output", None) == "":
            raise UserError("-o/--output is an empty path; name a file or folder")
        return int(args.func(args) or 0)
    except UserError as error:
        print(f"shbench {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"shbench {args.command}: {INTERRUPTED}", file=sys.stderr)
        return 130
    except RuntimeError as error:
        if not _caused_by_interrupt(error):
            raise
        print(f"shbench {args.command}: {INTERRUPTED}", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `shbench ... | head`: the reader has gone; so does the output, quietly
        _stdout_to_devnull()
        return 141
    except OSError as error:
        if error.errno != errno.ENOSPC or error.filename is not None:
            raise
        _stdout_to_devnull()
        print(f"shbench {args.command}: error: writing the output failed ({error.strerror})", file=sys.stderr)
        return 2


def _caused_by_interrupt(error: BaseException) -> bool:
    """Whether a Ctrl-C is behind ``error``: Dr.Jit wraps one that lands while it records a frozen function
    in a RuntimeError ("error encountered while recording a frozen function")."""
    seen = set()
    while error is not None and id(error) not in seen:
        if isinstance(error, KeyboardInterrupt):
            return True
        seen.add(id(error))
        error = error.__cause__ or error.__context__
    return False


def _stdout_to_devnull() -> None:
    """Point stdout at /dev/null so that the interpreter's last flush does not fail again."""
    import os

    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


def run() -> int:
    """The ``shbench`` console script and ``python -m harness``: :func:`main`, then Ctrl-C ignored.

    A Ctrl-C that lands after :func:`main`'s own handler (the command has just
    finished) still exits 130 with the one-line message, and one during the
    interpreter's shutdown (Dr.Jit, threads) is ignored: never a death by
    SIGINT (exit -2) or a traceback.
    """
    try:
        code = main()
    except KeyboardInterrupt:
        print(f"shbench: {INTERRUPTED}", file=sys.stderr)
        code = 130
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(run())
