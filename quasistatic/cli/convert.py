"""``quasistatic convert IN -o OUT``: bring a packing from another code into quasistatic.

Reads IN (LAMMPS dump / data / local dump forces, YADE, extended XYZ, plain text), detects
the contacts with the law, takes the contact forces from the file where it has them (else
from the law), prints the equilibrium residual, and writes OUT: a quasistatic HDF5 file
(.h5, with the equilibrium report stored under /results/equilibrium) or, by its suffix or
--to, another format: for LAMMPS (.data, .dump), text (.csv, .txt), or for pictures
(docs/loaders.md): extended XYZ with per-grain radius, coordination, rattler flag and net
force for ASE and OVITO (.xyz), VTK grains and force-chain lines for ParaView (.vtu), the
contacts as a LAMMPS dump local for OVITO's bonds (.local).
"""

from __future__ import annotations

from pathlib import Path

from ..verdict import FAR
from ._common import add_packing_arguments, input_files, law_used, missing_forces_hint, print_json, read_packing
from .info import add_equilibrium_tolerance, format_summary, summary


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("convert", help="read a LAMMPS/YADE/XYZ/text packing, check equilibrium, save it",
                              description=__doc__)
    add_packing_arguments(p, metavar="IN", help="input file", former_index=("--frame",))
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="output file (.h5, or .data .dump .xyz .vtu .local .csv .txt)")
    p.add_argument("--to", default=None, metavar="FORMAT",
                   help="output format, instead of OUT's suffix: h5, extxyz, vtu, contacts, lammps_data, lammps_dump, plain")
    add_equilibrium_tolerance(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from loaders import export

    from ..io import guard_output, save

    to = export.format_of(args.output, args.to)  # a bad --to before the reading
    # what an existing OUT may be is the kind of file written, which --to may set
    guard_output(args.output, inputs=input_files(args), kind={"vtu": "vtu", "quasistatic": "hdf5"}.get(to))
    packing = read_packing(args)
    s = summary(packing, args.equilibrium_tolerance, law_used(args, packing))
    out = Path(args.output)
    if to == "quasistatic":
        save(out, packing, results={"equilibrium": {**s["equilibrium"], "in_equilibrium": s["in_equilibrium"],
                                                    "tolerance": s["equilibrium_tolerance"]}})
    else:
        export.write(out, packing, to)
    if args.json:
        print_json({"file": str(args.file), "output": str(out), **s})
    else:
        print(format_summary(args.file, s))
        print(f"wrote {out}")
        if not s["in_equilibrium"]:
            v = s["equilibrium_verdict"]
            hint = missing_forces_hint(packing) if v["level"] == FAR else ""
            print(f"warning: not in equilibrium (residual above {s['equilibrium_tolerance']:g}): {v['verdict']}. "
                  f"{hint}".rstrip())
    return 0
