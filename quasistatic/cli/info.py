"""``quasistatic info FILE``: what a packing file holds, and how close it is to equilibrium.

Reads any format the loaders read (and quasistatic HDF5 files); prints N, the cell, Φ, the
law and density, the contacts (z, z*, rattlers), the equilibrium residuals and the file's
provenance.  ``--json`` prints the same as one JSON object.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np

from ..backbone import coordination_backbone, rattlers
from ..contacts import coordination, find_contacts
from ..errors import InputError
from ..equilibrium import equilibrium_report
from ..laws import is_frictionless
from ..packing import Packing
from ._common import add_law_option, print_json, table

#: Residual (max net force and torque, relative) below which a packing is called in equilibrium.
EQUILIBRIUM_TOLERANCE = 1e-4


def add_reader_options(p) -> None:
    """Options shared by ``info`` and ``convert``: how to read the input file, and the equilibrium tolerance."""
    p.add_argument("--format", default=None, help="input format (default: detected); see docs/loaders.md")
    p.add_argument("--units", default=None, help="unit system of the file: si (default), cgs, micro, nano; or m, mm, cm, um")
    p.add_argument("--box", nargs="+", default=None, metavar="L",
                   help="cell for files without one: L, or Lx Ly Lz, or ax ay az bx by bz cx cy cz (file units); "
                        "for a LAMMPS/LIGGGHTS dump, a file whose cell replaces the dump's low-precision one")
    add_law_option(p, "glass hertz-mindlin:E=70e9,nu=0.3,mu=0.3, or the law stored in a quasistatic file")
    p.add_argument("--density", type=float, default=None, metavar="RHO", help="solid density, kg/m3 (default: from the file, else 2500)")
    p.add_argument("--frame", "--index", dest="frame", type=int, default=None, metavar="K",
                   help="frame of a multi-frame file (default: last; negative from the end); for a quasistatic "
                        "file, the state of its series (default /packing)")
    p.add_argument("--timestep", type=int, default=None, help="LAMMPS dump: the frame of this timestep")
    p.add_argument("--radius", type=float, default=None, help="LAMMPS dump without radius/diameter column: grain radius (file units)")
    p.add_argument("--forces", default=None, metavar="FILE", help="contact forces: LAMMPS dump local of pair forces, or YADE interactions export")
    p.add_argument("--forces-format", default=None, help="format of --forces (default: detected)")
    p.add_argument("--columns", default=None, metavar="ROLES",
                   help="LAMMPS local dump: meaning of each column, e.g. id1,id2,fn,ftx,fty,ftz,dx,dy,dz (skip for unused)")
    p.add_argument("--force-on", type=int, choices=(1, 2), default=None,
                   help="LAMMPS local dump: the force columns act on atom 1 (due to 2, LAMMPS and LIGGGHTS; default) or on atom 2")
    p.add_argument("--tolerance", type=float, default=EQUILIBRIUM_TOLERANCE,
                   help=f"residual below which the packing is in equilibrium (default {EQUILIBRIUM_TOLERANCE:g})")


def read_packing(args) -> Packing:
    """The packing named by ``args.input`` with the reader options of :func:`add_reader_options`."""
    import loaders

    box = args.box
    if box is not None:
        from pathlib import Path
        if len(box) == 1 and Path(box[0]).is_file():
            box = box[0]
        else:
            try:
                box = [float(v) for v in box]
            except ValueError:
                raise InputError(f"--box {' '.join(box)}: expected 1, 3 or 9 numbers, or a file") from None
    opts = {"units": args.units, "box": box, "law": args.law, "density": args.density, "frame": args.frame,
            "timestep": args.timestep, "radius": args.radius}
    fopts = {"columns": args.columns, "force_on": args.force_on}
    fopts = {k: v for k, v in fopts.items() if v is not None}
    if args.forces is None and (fopts or args.forces_format is not None):
        given = [f"--{k.replace('_', '-')}" for k in fopts] + (["--forces-format"] if args.forces_format else [])
        raise InputError(f"{', '.join(given)}: options of a --forces file, but no --forces was given")
    fmt = args.format
    if fmt in (None, "quasistatic", "h5"):
        name = loaders.detect(args.input) if fmt is None else "quasistatic"
        if name == "quasistatic":
            opts["index"] = opts.pop("frame")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", loaders.LoaderWarning)
        packing = loaders.read(args.input, fmt, forces=args.forces, forces_format=args.forces_format,
                               forces_options=fopts, **opts)
    for w in caught:  # the loaders' warnings as one line each; others as Python shows them
        if issubclass(w.category, loaders.LoaderWarning):
            print(f"quasistatic {getattr(args, 'command', 'info')}: warning: {w.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return packing


def summary(packing: Packing, tolerance: float = EQUILIBRIUM_TOLERANCE) -> dict:
    """Everything ``info`` reports, as a JSON-ready dict (SI units)."""
    law = packing.material.law
    contacts = find_contacts(packing, law)
    frictionless = is_frictionless(law)
    ratt = rattlers(contacts, packing.n, frictionless)
    rep = equilibrium_report(packing, contacts)
    out = {
        "n": packing.n,
        "box": packing.box.matrix.tolist(),
        "box_lengths": packing.box.lengths.tolist(),
        "volume": packing.box.volume,
        "packing_fraction": packing.packing_fraction,
        "mean_diameter": float(2 * packing.radii.mean()),
        "diameter_range": [float(2 * packing.radii.min()), float(2 * packing.radii.max())],
        "law": law.to_dict(),
        "density": packing.material.density,
        "forces_from": "file" if packing.contact_forces is not None else "law",
        "n_contacts": len(contacts),
        "z": coordination(contacts, packing.n),
        "z_backbone": coordination_backbone(contacts, ratt),
        "rattler_fraction": float(ratt.mean()),
        "equilibrium": rep.to_dict(),
        # a packing whose grains are all rattlers (a gas) has no residual but is no equilibrium
        "in_equilibrium": bool(rep.is_equilibrium(tolerance) and rep.rattler_fraction < 1.0),
        "equilibrium_tolerance": tolerance,
        "metadata": packing.metadata,
    }
    if packing.contact_forces is not None and len(contacts):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from_law = find_contacts(packing, law, use_carried_forces=False)
        fn = contacts.normal_force
        out["normal_force_law_vs_file"] = float(np.abs(from_law.normal_force - fn).max() / fn.mean()) if fn.mean() > 0 else None
    return out


def format_summary(path, s: dict) -> str:
    """Human-readable table of :func:`summary`."""
    eq = s["equilibrium"]
    lengths = " x ".join(f"{v:.6g}" for v in s["box_lengths"])
    h = np.array(s["box"])
    tilted = bool(np.any(np.abs(h - np.diag(np.diag(h))) > 0))
    law = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in s["law"].items() if k != "name")
    src = s["metadata"].get("source")
    src = src if isinstance(src, dict) else {}
    rows = [
        ("file", str(path)),
        ("format", src.get("format", "quasistatic")),
        ("grains N", s["n"]),
        ("cell lengths (m)", lengths + (" (triclinic)" if tilted else "")),
        ("cell volume (m3)", f"{s['volume']:.6g}"),
        ("packing fraction", f"{s['packing_fraction']:.6f}"),
        ("mean diameter (m)", f"{s['mean_diameter']:.6g}"),
        ("law", f"{s['law']['name']} ({law})"),
        ("solid density (kg/m3)", f"{s['density']:.6g}"),
        ("contact forces from", s["forces_from"]),
        ("contacts", s["n_contacts"]),
        ("coordination", f"z = {s['z']:.4f}, z* = {s['z_backbone']:.4f} (without rattlers)"),
        ("rattler fraction", f"{s['rattler_fraction']:.4f}"),
        ("max net force / <F_N>", f"{eq['force_residual']:.3e}"),
        ("max net torque / (<F_N> d)", f"{eq['torque_residual']:.3e}"),
        ("pressure (Pa)", f"{eq['pressure']:.6g}"),
        ("equilibrium", ("yes" if s["in_equilibrium"] else "NO") + f" (tolerance {s['equilibrium_tolerance']:g})"),
    ]
    if s.get("normal_force_law_vs_file") is not None:
        rows.append(("max |F_N(law) - F_N(file)| / <F_N>", f"{s['normal_force_law_vs_file']:.3e}"))
    for k, v in s["metadata"].items():
        if k != "source" or not src:
            rows.append((f"metadata.{k}", v))
    for k, v in src.items():
        if k in ("ids", "columns", "format"):
            continue
        rows.append((f"source.{k}", v))
    return table(rows, ["quantity", "value"])


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("info", help="describe a packing file: N, cell, contacts, equilibrium residuals",
                              description=__doc__)
    p.add_argument("input", metavar="FILE", help="packing file (any format of docs/loaders.md, or quasistatic .h5)")
    add_reader_options(p)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    packing = read_packing(args)
    s = summary(packing, args.tolerance)
    if args.json:
        print_json({"file": str(args.input), **s})
    else:
        print(format_summary(args.input, s))
    return 0
