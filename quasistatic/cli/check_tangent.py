"""``quasistatic check-tangent``: triaxial slopes at small strains by MD against the static prediction."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ._common import positive_list


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "check-tangent", help="MD triaxial slopes dq/de_a, de_v/de_a at small amplitudes vs the static tangent",
        description="From the equilibrated packing of FILE, apply small axial strain increments by MD under the "
                    "triaxial boundary conditions (lateral stresses held, rectangular cell), loading to +delta "
                    "and back, each relaxed to equilibrium with tolerances chosen for the smallest amplitude; "
                    "compare the slopes dq/de_a and de_v/de_a with triaxial_response(C) of the stiffness-matrix "
                    "tensor (isotropic case: E and 1 - 2 nu).  The table shows where the response stops being "
                    "elastic.",
    )
    p.add_argument("file", metavar="FILE", help="equilibrated packing (quasistatic HDF5 or any loader format)")
    p.add_argument("--index", type=int, default=None, help="state INDEX of the file's series (default: /packing)")
    p.add_argument("--amplitudes", default="1e-6,1e-5,1e-4", metavar="LIST",
                   help="comma-separated axial strain amplitudes (default 1e-6,1e-5,1e-4)")
    p.add_argument("--precision", type=float, default=1e-3,
                   help="target measurement error of the slope at the smallest amplitude (default 1e-3)")
    p.add_argument("--inertia", type=float, default=1e-4,
                   help="inertia number of the strain ramps (default 1e-4)")
    p.add_argument("--sliding", choices=("elastic", "free"), default="elastic",
                   help="contacts at the Coulomb limit in the static prediction (default elastic)")
    p.add_argument("--json", action="store_true", help="print the full result as JSON")
    p.add_argument("--plot", metavar="OUT.png", help="draw the measured slopes against the prediction")
    p.add_argument("-o", "--output", default=None, metavar="OUT.h5",
                   help="save the relaxed reference state and the result (/results/tangent_check)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..md.tangent import tangent_check
    from ._common import print_json, read_any, table

    amps = positive_list(args.amplitudes, "--amplitudes")
    if any(a >= 0.1 for a in amps):
        raise InputError(f"--amplitudes {args.amplitudes!r}: small strains only (< 0.1)")
    for name, v in (("--precision", args.precision), ("--inertia", args.inertia)):
        if not v > 0:
            raise InputError(f"{name} must be positive, got {v}")
    from ..io import guard_outputs

    guard_outputs({"-o/--output": (args.output, "hdf5"), "--plot": args.plot}, inputs=[args.file])
    pack = read_any(args.file, index=args.index)
    res = tangent_check(pack, amps, precision=args.precision, inertia=args.inertia, sliding=args.sliding,
                        progress=not args.quiet)
    d = res.to_dict()
    d["info"] = {k: v for k, v in d["info"].items() if k != "log"}
    if args.output:
        from .. import io

        io.save(Path(args.output), pack, log=res.info["log"], results={"tangent_check": d})
    if args.plot:
        from ..plots import plot_tangent_check

        plot_tangent_check(res, args.plot)
    if args.json:
        print_json(d)
        return 0
    dq, dev = res.predicted
    e, inu = res.isotropic
    print(f"{args.file}: n = {pack.n}, lateral stress {sum(res.reference['lateral_targets']) / 2:.6g} Pa, "
          f"phi = {res.reference['phi']:.5f}, z* = {res.reference['zstar']:.3f}")
    print(f"static prediction (triaxial_response of C, sliding {args.sliding}): dq/de_a = {dq / 1e6:.3f} MPa, "
          f"de_v/de_a = {dev:.4f}; isotropic projection: E = {e / 1e6:.3f} MPa, 1 - 2 nu = {inu:.4f}")
    rows = []
    for k, a in enumerate(res.amplitudes):
        rows.append([f"{a:.0e}", f"{res.dq_load[k] / 1e6:.3f}", f"{res.err_dq_load[k]:+.2%}",
                     f"{res.dq_unload[k] / 1e6:.3f}", f"{res.err_dq_unload[k]:+.2%}", f"{res.dev_load[k]:.4f}",
                     f"{res.err_dev_load[k]:+.2%}", f"{res.dev_unload[k]:.4f}", f"{res.err_dev_unload[k]:+.2%}",
                     f"{int(res.contacts_changed[k])}", f"{int(res.sliding[k])}"])
    print(table(rows, ["amplitude", "dq/de load MPa", "err", "unload MPa", "err", "dev/de load", "err",
                       "unload", "err", "contacts +-", "sliding"]))
    c = res.criteria
    print(f"equilibrium tolerances: force/torque/stress {c['force']:.1e}, Ek/Eel {c['kinetic']:.1e} "
          f"({res.info['steps']} steps, {res.info['cpu_seconds']:.1f} CPU s)")
    if args.plot:
        print(f"wrote {args.plot}")
    if args.output:
        print(f"-> {args.output}")
    return 0
