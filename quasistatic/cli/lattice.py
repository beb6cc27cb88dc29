"""``quasistatic lattice``: write an FCC, BCC or simple-cubic test packing."""

from __future__ import annotations

from ..lattices import LATTICES, lattice
from ..packing import Material

MATERIALS = {"glass": Material.glass}


def add_parser(sub) -> None:
    p = sub.add_parser("lattice", help="write a lattice packing (FCC, BCC, SC) with known moduli",
                       description="Write an FCC, BCC or simple-cubic packing whose nearest neighbours overlap by H_OVER_D.")
    p.add_argument("kind", choices=sorted(LATTICES), help="lattice type")
    p.add_argument("--cells", type=int, default=3, help="conventional cells per side (default 3)")
    p.add_argument("--diameter", type=float, default=1e-3, metavar="D", help="grain diameter in m (default 1e-3)")
    p.add_argument("--overlap", type=float, default=1e-4, metavar="H_OVER_D",
                   help="relative overlap h/d of nearest neighbours (default 1e-4)")
    p.add_argument("--material", choices=sorted(MATERIALS), default="glass",
                   help="grain material (glass: E = 70 GPa, nu = 0.3, mu = 0.3, 2500 kg/m^3)")
    p.add_argument("--primitive", action="store_true", help="tile primitive (triclinic) cells instead of cubic ones")
    p.add_argument("-o", "--output", required=True, metavar="FILE.h5", help="HDF5 file to write")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..io import guard_output, save

    guard_output(args.output, kind="hdf5")
    pk = lattice(args.kind, args.cells, args.diameter, args.overlap, MATERIALS[args.material](),
                 primitive=args.primitive)
    save(args.output, pk)
    print(f"wrote {args.output}: {args.kind} lattice, {pk.n} grains, Phi = {pk.packing_fraction:.4f}")
    return 0
