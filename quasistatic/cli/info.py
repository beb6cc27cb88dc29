"""``quasistatic info``: what a packing file holds."""

from __future__ import annotations

import numpy as np

from ..backbone import coordination_backbone, rattlers
from ..contacts import find_contacts
from ..equilibrium import equilibrium_report
from ..laws import is_frictionless
from ._common import add_law_option, print_json, read_any


def add_parser(sub) -> None:
    p = sub.add_parser("info", help="summary of a packing file", description="Grains, cell, law, contacts, "
                       "coordination, rattlers, equilibrium residuals and provenance of a packing.")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--json", action="store_true")
    p.add_argument("--index", type=int, default=None, help="state of a series, default /packing")
    add_law_option(p)
    p.set_defaults(func=run)


def summary(pk) -> dict:
    law = pk.material.law
    c = find_contacts(pk)
    ratt = rattlers(c, pk.n, is_frictionless(law))
    eq = equilibrium_report(pk, c)
    return {
        "n_particles": pk.n,
        "box": pk.box.matrix.tolist(),
        "volume": pk.box.volume,
        "packing_fraction": pk.packing_fraction,
        "radius_min": float(pk.radii.min()), "radius_max": float(pk.radii.max()),
        "material": pk.material.to_dict(),
        "n_contacts": len(c),
        "coordination": 2.0 * len(c) / pk.n,
        "coordination_backbone": coordination_backbone(c, ratt),
        "rattler_fraction": float(ratt.mean()),
        "carried_forces": pk.contact_forces is not None,
        "equilibrium": eq.to_dict(),
        "metadata": pk.metadata,
    }


def run(args) -> int:
    pk = read_any(args.file, index=args.index)
    if args.law is not None:
        pk = pk.with_material(pk.material.with_law(args.law))
    s = summary(pk)
    if args.json:
        print_json(s)
        return 0
    eq = s["equilibrium"]
    h = np.asarray(s["box"])
    print(f"{args.file}")
    print(f"  grains             {s['n_particles']}  (radii {s['radius_min']:.4g} .. {s['radius_max']:.4g} m)")
    print(f"  cell               volume {s['volume']:.6g} m^3, vectors (columns):")
    for row in h:
        print("                       " + "  ".join(f"{v:13.6g}" for v in row))
    print(f"  packing fraction   {s['packing_fraction']:.5f}")
    print(f"  material           {s['material']}")
    print(f"  contacts           {s['n_contacts']}  z = {s['coordination']:.4f}  z* = {s['coordination_backbone']:.4f}"
          f"  rattlers {100 * s['rattler_fraction']:.2f} %")
    print(f"  forces             {'carried by the file' if s['carried_forces'] else 'from the law'}")
    print(f"  equilibrium        max net force / <F_N> = {eq['force_residual']:.2e}, "
          f"max net torque / (<F_N> d) = {eq['torque_residual']:.2e}, P = {eq['pressure']:.6g} Pa")
    if s["metadata"]:
        print("  provenance")
        for k, v in s["metadata"].items():
            print(f"    {k}: {v}")
    return 0
