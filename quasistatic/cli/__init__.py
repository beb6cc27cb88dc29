"""The ``quasistatic`` command: one entry point, one module per subcommand.

Each subcommand module defines ``add_parser(subparsers)``, which registers its parser and
sets ``func`` (a callable taking the parsed args and returning an exit code).  No physics
lives here: commands call the library and format what it returns.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .. import __version__
from ..errors import QuasistaticError

#: Subcommand modules, in the order ``--help`` lists them.
COMMANDS = (
    "demo", "lattice", "prepare", "compress", "triaxial", "triaxial_report", "check_tangent", "moduli", "stability", "network",
    "texture", "classify", "study", "report", "convert", "info",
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
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (QuasistaticError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        if args.traceback:
            raise
        print(f"quasistatic {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"quasistatic {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
