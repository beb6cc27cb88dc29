"""Helpers shared by the subcommands: options, reading packings, printing tables and JSON."""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

from ..errors import InputError
from ..laws import describe_law, law_record, parse_law_given
from ..packing import Packing

#: The release that removes the deprecated spellings of options.
DEPRECATED_UNTIL = "the next release"


class StoreAction(argparse.Action):
    """argparse's ``store``, reached also by the former spellings of its option
    (``deprecated``, registered by :func:`add_option`): given one, the command says once on
    stderr which spelling replaces it."""

    def __init__(self, option_strings, dest, deprecated=(), **kwargs):
        super().__init__(option_strings, dest, **kwargs)
        self.deprecated = tuple(deprecated)

    def __call__(self, parser, namespace, values, option_string=None):
        if option_string in self.deprecated:
            told = parser.__dict__.setdefault("_deprecations_told", set())
            if option_string not in told:
                told.add(option_string)
                print(f"{parser.prog}: warning: {option_string} is deprecated and will be removed in "
                      f"{DEPRECATED_UNTIL}; use {'/'.join(self.option_strings)}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_option(parser, *option_strings, former=(), **kwargs) -> argparse.Action:
    """``parser.add_argument(*option_strings, **kwargs)`` that the ``former`` spellings reach
    too, for one release (:class:`StoreAction`).  They are registered with the parser only,
    not as option strings of the action, so that no help, usage line, error message or
    docs/cli.md shows them."""
    action = parser.add_argument(*option_strings, action=StoreAction, deprecated=former, **kwargs)
    for old in former:
        if old in parser._option_string_actions:  # pragma: no cover - a mistake in a parser definition
            raise ValueError(f"{parser.prog}: {old} is an option already")
        parser._option_string_actions[old] = action
    return action


def add_output_option(parser, *, former=(), **kwargs) -> None:
    """``-o/--output`` (with ``kwargs`` of add_argument), ``former`` its former spellings."""
    add_option(parser, "-o", "--output", former=former, **kwargs)


def add_cluster_options(parser, what: str) -> None:
    """``--workers K`` and ``--scheduler ADDRESS``: where the tasks of ``what`` run (Dask,
    quasistatic.cluster); neither: one after the other in this process."""
    parser.add_argument("--workers", type=int, default=None, metavar="K",
                        help=f"{what} on a Dask LocalCluster of K worker processes (one thread each) on this "
                             "machine (extra distributed)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help=f"{what} on the running Dask scheduler at ADDRESS (e.g. tcp://host:8786; started "
                             "with `dask scheduler`, its workers with `dask worker ADDRESS`)")


def add_packing_arguments(parser, *, metavar: str = "FILE",
                          help: str = "packing file (quasistatic HDF5 or any format of docs/loaders.md)",
                          former_index: tuple = ()) -> None:
    """FILE and the reader options: how every command that reads a packing names it
    (``former_index``: former spellings of its --index, e.g. ("--frame",))."""
    parser.add_argument("file", metavar=metavar, help=help)
    add_reader_options(parser, former_index)


def add_reader_options(p, former_index: tuple = ()) -> None:
    """How to read a packing FILE: the same options for every command that reads one."""
    p.add_argument("--format", default=None, help="input format (default: detected); see docs/loaders.md")
    p.add_argument("--units", default=None,
                   help="unit system of the file: si (default), cgs, micro, nano; or m, mm, cm, um")
    p.add_argument("--box", nargs="+", default=None, metavar="L",
                   help="cell for files without one: L, or Lx Ly Lz, or ax ay az bx by bz cx cy cz (file units); "
                        "for a LAMMPS/LIGGGHTS dump, a file whose cell replaces the dump's low-precision one")
    add_law_option(p, "the law stored in a quasistatic file, else glass hertz-mindlin:E=70e9,nu=0.3,mu=0.3")
    p.add_argument("--density", type=float, default=None, metavar="RHO",
                   help="solid density, kg/m3 (default: from the file, else 2500)")
    add_option(p, "--index", former=former_index, dest="index", type=int, default=None, metavar="K",
                   help="state K of the file: of a quasistatic file's series (default: its /packing), or frame K of "
                        "a multi-frame file (default: the last); negative from the end")
    p.add_argument("--timestep", type=int, default=None, help="LAMMPS dump: the frame of this timestep")
    p.add_argument("--radius", type=float, default=None,
                   help="LAMMPS dump without radius/diameter column: grain radius (file units)")
    p.add_argument("--forces", default=None, metavar="FILE",
                   help="contact forces: LAMMPS dump local of pair forces, or YADE interactions export (without "
                        "them a frictional packing carries no tangential forces)")
    p.add_argument("--forces-format", default=None, help="format of --forces (default: detected)")
    p.add_argument("--columns", default=None, metavar="ROLES",
                   help="LAMMPS local dump: a preset (granular: pair_style granular, patom1 patom2 [dist] force "
                        "p1 p2 p3 p10 p11 p12; gran-history: pair_style gran/*, patom1 patom2 [dist] force p1 p2 p3; "
                        "liggghts: pair/gran/local id force force_normal force_tangential), or the meaning of each "
                        "column, e.g. id1,id2,fn,ftx,fty,ftz,dx,dy,dz (skip for unused); see docs/loaders.md")
    p.add_argument("--force-on", type=int, choices=(1, 2), default=None,
                   help="LAMMPS local dump: the force columns act on atom 1 (due to 2, LAMMPS and LIGGGHTS; "
                        "default) or on atom 2")


def read_packing(args) -> Packing:
    """The packing named by :func:`add_packing_arguments`: ``args.file`` read with the
    options of :func:`add_reader_options`."""
    import loaders

    path = args.file
    if not Path(path).exists():
        raise InputError(f"{path}: no such file")
    box = args.box
    if box is not None:
        if len(box) == 1 and Path(box[0]).is_file():
            box = box[0]
        else:
            try:
                box = [float(v) for v in box]
            except ValueError:
                raise InputError(f"--box {' '.join(box)}: expected 1, 3 or 9 numbers, or a file") from None
    law, given = args.law or (None, ())
    opts = {"units": args.units, "box": box, "law": law, "density": args.density, "frame": args.index,
            "timestep": args.timestep, "radius": args.radius}
    fopts = {"columns": args.columns, "force_on": args.force_on}
    fopts = {k: v for k, v in fopts.items() if v is not None}
    if args.forces is None and (fopts or args.forces_format is not None):
        given = [f"--{k.replace('_', '-')}" for k in fopts] + (["--forces-format"] if args.forces_format else [])
        raise InputError(f"{', '.join(given)}: options of a --forces file, but no --forces was given")
    fmt = args.format
    if fmt in (None, "quasistatic", "h5"):
        name = loaders.detect(path) if fmt is None else "quasistatic"
        if name == "quasistatic":
            opts["index"] = opts.pop("frame")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", loaders.LoaderWarning)
        packing = loaders.read(path, fmt, forces=args.forces, forces_format=args.forces_format,
                               forces_options=fopts, **opts)
    for w in caught:  # the loaders' warnings as one line each; others as Python shows them
        if issubclass(w.category, loaders.LoaderWarning):
            print(f"quasistatic {getattr(args, 'command', 'info')}: warning: {w.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    record = law_used(args, packing)
    if given and len(given) < len(record["parameters"]):  # a partial --law: name the values it took
        print(f"quasistatic {getattr(args, 'command', 'info')}: law: {describe_law(record)}", file=sys.stderr)
    return packing


def law_used(args, packing: Packing) -> dict:
    """The law of ``packing`` read by :func:`read_packing` with its parameters' sources
    (:func:`quasistatic.laws.law_record`): given by --law, stored in a quasistatic file, or
    the defaults (glass)."""
    import loaders

    law, given = args.law or (None, ())
    stored = law is None and (args.format in ("quasistatic", "h5")
                              or args.format is None and loaders.detect(args.file) == "quasistatic")
    return law_record(packing.material.law, given, "file" if stored else None)


def input_files(args) -> list:
    """The files a packing command reads (FILE, --forces, --box naming a file): no output may be one."""
    box = args.box[0] if getattr(args, "box", None) and len(args.box) == 1 else None
    return [f for f in (args.file, getattr(args, "forces", None), box) if f is not None]


def missing_forces_hint(packing: Packing) -> str:
    """Why a frictional packing read without its contact forces is out of balance, and what
    to do: a sentence ending in a space, or "" for a packing that has them or needs none."""
    from ..laws import is_frictionless

    if packing.contact_forces is not None or is_frictionless(packing.material.law):
        return ""
    source = packing.metadata.get("source")
    if not isinstance(source, dict) or source.get("format") in (None, "quasistatic"):
        return ""  # not read from another code's files: there is no force file to give
    return ("Its tangential contact forces were not given (without them they are taken as zero, and a frictional "
            "packing is out of balance): give its contact-force file with --forces. ")


def add_stiffness_options(parser) -> None:
    """--no-prestress and --sliding: which stiffness matrix K the static analysis assembles."""
    parser.add_argument("--no-prestress", dest="prestress", action="store_false",
                        help="drop the geometric terms of the carried forces")
    parser.add_argument("--sliding", choices=("elastic", "free"), default="elastic",
                        help="contacts at the Coulomb limit: elastic (default) or free to slide (K_T = 0)")


def law_argument(text: str):
    """``--law`` TEXT as (law, names of the parameters given); argparse shows the library's
    own message on error (e.g. "HertzMindlin.nu must lie in (-1, 0.5)"), not its generic
    "invalid value"."""
    try:
        return parse_law_given(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_law_option(parser, help_default: str = "the law stored in the file") -> None:
    parser.add_argument(
        "--law", type=law_argument, default=None, metavar="LAW",
        help=f"contact law, e.g. hertz-mindlin:E=70e9,nu=0.3,mu=0.3 or linear:kn=1e3,kt=0,mu=0 (default: {help_default})",
    )


def print_json(obj) -> None:
    """One strict-JSON object on stdout (NaN and infinities as null), with the ``units`` map
    of its quantities (quasistatic.units) last."""
    from ..io import strict_dumps  # h5py: only when a command prints JSON
    from ..units import with_units

    sys.stdout.write(strict_dumps(with_units(obj), indent=2) + "\n")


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
