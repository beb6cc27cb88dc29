"""Helpers shared by the subcommands: reading packings, printing tables and JSON."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ..errors import InputError
from ..io import is_quasistatic_file, load, strict_dumps
from ..laws import parse_law
from ..packing import Packing


def read_any(path, *, fmt: str | None = None, index: int | None = None, **options) -> Packing:
    """A packing from a quasistatic HDF5 file, or from any format the loaders read."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if fmt in (None, "quasistatic", "h5") and is_quasistatic_file(path):
        return load(path, index)
    try:
        import loaders
    except ImportError:  # pragma: no cover - loaders ship with the package
        return load(path, index)
    return loaders.read(path, format=fmt, **options)


def add_packing_arguments(parser, *, law: bool = True) -> None:
    """FILE, --index (and --law): how every analysis command names its packing."""
    parser.add_argument("file", metavar="FILE", help="packing file (quasistatic HDF5 or any format the loaders read)")
    parser.add_argument("--index", type=int, default=None,
                        help="state INDEX of the file's series, e.g. a compression path (default: /packing)")
    if law:
        add_law_option(parser)


def packing_from_args(args) -> Packing:
    """The packing named by :func:`add_packing_arguments`, with the --law override applied."""
    packing = read_any(args.file, index=args.index)
    if getattr(args, "law", None) is not None:
        packing = packing.with_material(packing.material.with_law(args.law))
    return packing


def add_stiffness_options(parser) -> None:
    """--no-prestress and --sliding: which stiffness matrix K the static analysis assembles."""
    parser.add_argument("--no-prestress", dest="prestress", action="store_false",
                        help="drop the geometric terms of the carried forces")
    parser.add_argument("--sliding", choices=("elastic", "free"), default="elastic",
                        help="contacts at the Coulomb limit: elastic (default) or free to slide (K_T = 0)")


def law_argument(text: str):
    """``--law`` TEXT as a law; argparse shows the library's own message on error (e.g.
    "HertzMindlin.nu must lie in (-1, 0.5)"), not its generic "invalid value"."""
    import argparse

    try:
        return parse_law(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_law_option(parser, help_default: str = "the law stored in the file") -> None:
    parser.add_argument(
        "--law", type=law_argument, default=None, metavar="LAW",
        help=f"contact law, e.g. hertz-mindlin:E=70e9,nu=0.3,mu=0.3 or linear:kn=1e3,kt=0,mu=0 (default: {help_default})",
    )


def print_json(obj) -> None:
    """One strict-JSON object on stdout (NaN and infinities as null)."""
    sys.stdout.write(strict_dumps(obj, indent=2) + "\n")


def table(rows, headers) -> str:
    """Plain-text table with right-aligned columns."""
    rows = [[str(c) for c in r] for r in rows]
    widths = [max(len(h), *(len(r[k]) for r in rows)) if rows else len(h) for k, h in enumerate(headers)]
    line = "  ".join(h.rjust(w) for h, w in zip(headers, widths))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join(out)


def positive_list(text: str, option: str, unit: str = "", *, increasing: bool = False) -> list[float]:
    """Comma-separated positive finite numbers of ``option`` (named in the error, with
    ``unit``); an empty item ("1e5,,1e6") is an error, and so is, with ``increasing``, a
    value not above the one before it."""
    items = [x.strip() for x in text.split(",")]
    if not text.strip() or "" in items:
        raise InputError(f"{option} {text!r}: empty item; expected comma-separated numbers{unit and ' ' + unit}")
    try:
        values = [float(x) for x in items]
    except ValueError:
        raise InputError(f"{option} {text!r}: expected comma-separated numbers{unit and ' ' + unit}") from None
    if any(not (v > 0 and math.isfinite(v)) for v in values):
        raise InputError(f"{option} {text!r}: values must be positive and finite")
    if increasing:
        bad = [k for k in range(1, len(values)) if not values[k] > values[k - 1]]
        if bad:
            k = bad[0]
            raise InputError(f"{option} {text!r}: values must increase, but {items[k]} follows {items[k - 1]}")
    return values
