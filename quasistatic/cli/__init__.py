"""The ``quasistatic`` command: one entry point, one module per subcommand.

Each subcommand module defines ``add_parser(subparsers)``, which registers its parser and
sets ``func`` (a callable taking the parsed args and returning an exit code).  No physics
lives here: commands call the library and format what it returns.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import warnings

from .. import __version__
from ..errors import QuasistaticError

#: Subcommand modules, in the order ``--help`` lists them.
COMMANDS = (
    "demo", "lattice", "prepare", "compress", "triaxial", "triaxial_report", "check_tangent", "moduli", "stability", "network",
    "texture", "classify", "study", "report", "convert", "info", "tile",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quasistatic",
        description="Quasi-static analysis of granular packings: moduli, wave speeds, stability, texture.",
    )
    parser.add_argument("--version", action="version", version=f"quasistatic {__version__}")
    parser.add_argument("--traceback", action="store_true", help="show the full traceback on error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f".{name}", __name__)
        module.add_parser(sub)
    for p in sub.choices.values():  # also after the command (default SUPPRESS: one given before it stays)
        p.add_argument("--traceback", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    return parser


def main(argv=None) -> int:
    """Run ``quasistatic ARGV``; the exit status (0, 2 on bad input, 130 interrupted, 141 when
    the reader of stdout went away)."""
    try:
        try:
            return _main(argv)
        finally:
            sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
    except BrokenPipeError:
        return _broken_pipe()


def _broken_pipe() -> int:
    """The reader of our output went away (``quasistatic ... | head``): stop quietly, with the
    status of a process killed by SIGPIPE (128 + 13), and point stdout and stderr to
    /dev/null so that the interpreter's final flush does not print "Exception ignored"."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        for stream in (sys.stdout, sys.stderr):
            os.dup2(devnull, stream.fileno())
    except (OSError, ValueError, AttributeError):  # not a real file (captured): nothing to flush
        pass
    return 128 + getattr(signal, "SIGPIPE", 13)


def _main(argv) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(_run(args) or 0)
    except (QuasistaticError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        if args.traceback:
            raise
        print(f"quasistatic {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError as exc:  # one that no estimate foresaw (a ResourceError is caught above)
        if args.traceback:
            raise
        detail = f" ({exc})" if str(exc) else ""
        print(f"quasistatic {args.command}: error: out of memory{detail}; try a smaller input", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"quasistatic {args.command}: interrupted", file=sys.stderr)
        return 130


_OURS = ("quasistatic", "loaders")


def _ours(filename) -> bool:
    """Whether a warning was raised from the code of quasistatic or of the loaders."""
    parts = os.path.normpath(str(filename)).split(os.sep)
    return any(p in _OURS for p in parts[-3:-1])


def _run(args):
    """``args.func(args)``, with the library's warnings shown as one line each: notes about
    files (errors.FileWarning) as ``quasistatic COMMAND: note: ...``, the other warnings of
    quasistatic and the loaders (a partial force file, an extrapolated classification, ...) as
    ``quasistatic COMMAND: warning: ...``; third-party warnings as Python shows them."""
    from ..errors import FileWarning

    with warnings.catch_warnings():
        default = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if issubclass(category, FileWarning):
                print(f"quasistatic {args.command}: note: {message}", file=sys.stderr)
            elif category.__module__.split(".")[0] in _OURS or _ours(filename):
                print(f"quasistatic {args.command}: warning: {message}", file=sys.stderr)
            else:
                default(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
