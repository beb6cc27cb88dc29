"""``quasistatic check-tangent``: triaxial slopes at small strains by MD against the static prediction."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ._common import add_output_option, add_packing_arguments, input_files, positive_list
from ._md import add_inertia_number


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
    add_packing_arguments(p, help="equilibrated packing (quasistatic HDF5 or any format of docs/loaders.md)")
    p.add_argument("--amplitudes", default="1e-6,1e-5,1e-4", metavar="LIST",
                   help="comma-separated axial strain amplitudes (default 1e-6,1e-5,1e-4)")
    p.add_argument("--precision", type=float, default=1e-3,
                   help="target measurement error of the slope at the smallest amplitude (default 1e-3)")
    add_inertia_number(p, "rate of the strain ramps as an inertia number I = rate * sqrt(m/(P d)) (default 1e-4)",
                       default=1e-4)
    p.add_argument("--sliding", choices=("elastic", "free"), default="elastic",
                   help="contacts at the Coulomb limit in the static prediction (default elastic)")
    p.add_argument("--json", action="store_true", help="print the full result as JSON")
    p.add_argument("--plot", metavar="OUT.png", help="draw the measured slopes against the prediction")
    add_output_option(p, default=None, metavar="OUT.h5",
                      help="save the relaxed reference state and the result (/results/tangent_check)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..md.tangent import tangent_check
    from ._common import print_json, read_packing, table

    amps = positive_list(args.amplitudes, "--amplitudes")
    if any(a >= 0.1 for a in amps):
        raise InputError(f"--amplitudes {args.amplitudes!r}: small strains only (< 0.1)")
    for name, v in (("--precision", args.precision), ("--inertia-number", args.inertia_number)):
        if not v > 0:
            raise InputError(f"{name} must be positive, got {v}")
    from ..io import guard_outputs

    guard_outputs({"-o/--output": (args.output, "hdf5"), "--plot": args.plot}, inputs=input_files(args))
    pack = read_packing(args)
    res = tangent_check(pack, amps, precision=args.precision, inertia=args.inertia_number, sliding=args.sliding,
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
          f"Phi = {res.reference['packing_fraction']:.5f}, z* = {res.reference['coordination_backbone']:.3f}")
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
