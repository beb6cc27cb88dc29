"""``quasistatic demo``: the main job on a built-in default.

Builds test packings with known answers (FCC, BCC, SC lattices) and a disordered
frictionless packing relaxed to equilibrium, and prints their moduli and wave speeds
against the closed forms where they exist.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from ..elasticity import elastic_tensor
from ..laws import HertzMindlin
from ..lattices import lattice, random_packing
from ..packing import Material
from ..testing import relax_frictionless
from ._common import table


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="run the main job on built-in packings and print a table")
    p.add_argument("--n", type=int, default=500, help="grains of the disordered packing (default 500)")
    p.add_argument("--seed", type=int, default=1, help="random seed of the disordered packing")
    p.set_defaults(func=run)


def run(args) -> int:
    rows = []
    t0 = time.perf_counter()
    for kind in ("fcc", "bcc", "sc"):
        p = lattice(kind, 4, 1e-3, 1e-4)
        r = elastic_tensor(p)
        rows.append(_row(f"{kind.upper()} lattice, h/d = 1e-4", r))
    print(f"relaxing a disordered frictionless packing of {args.n} grains ...", file=sys.stderr)
    mat = Material(HertzMindlin(70e9, 0.3, 0.0), 2500.0, "frictionless glass")
    p = relax_frictionless(random_packing(args.n, 0.655, args.seed, polydispersity=0.2, material=mat))
    r = elastic_tensor(p)
    rows.append(_row(f"random frictionless, N = {args.n}", r))
    print(table(rows, ["packing", "phi", "P (kPa)", "z*", "x0 (%)", "B (MPa)", "G (MPa)", "V_P (m/s)",
                       "V_S (m/s)", "non-affine G (%)"]))
    print(f"\n{time.perf_counter() - t0:.1f} s in all; `quasistatic moduli FILE.h5` gives the full tensor.")
    return 0


def _row(name, r):
    return [name, f"{r.packing_fraction:.4f}", f"{r.pressure / 1e3:.4g}", f"{r.coordination_backbone:.3f}",
            f"{100 * r.rattler_fraction:.1f}", f"{r.bulk_modulus / 1e6:.2f}", f"{r.shear_modulus / 1e6:.2f}",
            f"{r.wave_speed_p:.1f}", f"{r.wave_speed_s:.1f}", f"{100 * (1 - r.shear_modulus / r.shear_affine):.1f}"]
