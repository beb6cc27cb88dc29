"""``quasistatic convert IN -o OUT``: bring a packing from another code into quasistatic.

Reads IN (LAMMPS dump / data / local dump forces, YADE, extended XYZ, plain text), detects
the contacts with the law, takes the contact forces from the file where it has them (else
from the law), prints the equilibrium residual, and writes OUT: a quasistatic HDF5 file
(.h5, with the equilibrium report stored under /results/equilibrium) or, by its suffix,
another format (.data, .dump, .xyz, .csv, .txt).
"""

from __future__ import annotations

from pathlib import Path

from ._common import print_json
from .info import add_reader_options, format_summary, read_packing, summary


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("convert", help="read a LAMMPS/YADE/XYZ/text packing, check equilibrium, save it",
                              description=__doc__)
    p.add_argument("input", metavar="IN", help="input file")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output file (.h5, or .data .dump .xyz .csv .txt)")
    add_reader_options(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    import loaders
    from ..io import guard_output, save

    box_file = args.box[0] if args.box and len(args.box) == 1 else None  # --box may name a file
    guard_output(args.output, inputs=[args.input, args.forces, box_file])
    packing = read_packing(args)
    s = summary(packing, args.tolerance)
    out = Path(args.output)
    if out.suffix.lower() in (".h5", ".hdf5"):
        save(out, packing, results={"equilibrium": {**s["equilibrium"], "in_equilibrium": s["in_equilibrium"],
                                                    "tolerance": s["equilibrium_tolerance"]}})
    else:
        loaders.write(out, packing)
    if args.json:
        print_json({"file": str(args.input), "output": str(out), **s})
    else:
        print(format_summary(args.input, s))
        print(f"wrote {out}")
        if not s["in_equilibrium"]:
            print(f"warning: not in equilibrium (residual above {s['equilibrium_tolerance']:g}); "
                  "moduli of this packing would be meaningless until it is relaxed")
    return 0
