"""``quasistatic tile FILE --times M1,M2,M3 -o OUT.h5``: a periodic packing repeated along its cell vectors."""

from __future__ import annotations

from ..errors import InputError
from ._common import add_packing_arguments, input_files, read_packing


def _times(text: str) -> tuple[int, int, int]:
    parts = [x.strip() for x in text.split(",")]
    try:
        values = tuple(int(x) for x in parts)
    except ValueError:
        raise InputError(f"--times {text!r}: expected three positive integers, e.g. 4,4,4") from None
    if len(values) == 1:
        values = values * 3
    if len(values) != 3 or min(values) < 1:
        raise InputError(f"--times {text!r}: expected one or three positive integers, e.g. 4 or 4,4,2")
    return values


def add_parser(sub) -> None:
    p = sub.add_parser("tile", help="repeat a periodic packing along its cell vectors (size studies, big systems)",
                       description="Write FILE repeated M1 x M2 x M3 times along its cell vectors, contact forces "
                                   "included: still an exact equilibrium, with the same stress and the same tangent "
                                   "moduli (Packing.tiled).")
    add_packing_arguments(p)
    p.add_argument("--times", required=True, metavar="M1,M2,M3",
                   help="repetitions along the three cell vectors (one number for all three)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.h5", help="HDF5 file to write")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..io import guard_output, save

    times = _times(args.times)
    guard_output(args.output, inputs=input_files(args), kind="hdf5")
    packing = read_packing(args)
    tiled = packing.tiled(times)
    save(args.output, tiled)
    print(f"wrote {args.output}: {packing.n} grains x {times[0]}x{times[1]}x{times[2]} = {tiled.n} grains, "
          f"Phi = {tiled.packing_fraction:.4f}")
    return 0
