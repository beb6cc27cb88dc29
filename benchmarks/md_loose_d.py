"""Looser-than-D samples for the triaxial test: assembled with a friction μ0 > μ, then μ.

Usage:
    python benchmarks/md_loose_d.py --mu0 0.6 [--n 4000] [--seed 1] -o DIR
    quasistatic triaxial DIR/Dmu0.6_100kPa.h5 --index 1 --pressure 1e5 --inertia-number 1e-3 --to 0.3 ...

Recipe D with μ0 = μ replaced by μ0 (``prepare_state("D", mu=μ0)``, 10 kPa), then the
friction set to 0.3 with the tangential springs projected on the new Coulomb cone
(|F_T| ≤ 0.3 F_N), compression to 100 kPa and equilibration with μ = 0.3
(``compress_isotropic``).  A larger μ0 gives a looser assembly: it tests whether the mild
maximum of q/P seen on D samples depends on their density relative to the critical one
(docs/triaxial.md).  Writes DIR/Dmu<μ0>_100kPa.h5 (series: 10 kPa at μ0, 100 kPa at 0.3).
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from quasistatic import io  # noqa: E402
from quasistatic.md import compress_isotropic, prepare_state  # noqa: E402

MU = 0.3


def loose_d(mu0: float, n: int, seed: int, checkpoint=None):
    """(packing at 10 kPa with μ0, packing at 100 kPa with μ = 0.3, springs projected)."""
    p = prepare_state("D", n=n, pressure=1e4, seed=seed, mu=mu0, progress=True, checkpoint=checkpoint)
    cf = p.contact_forces
    ft = cf.tangential_force
    norm = np.linalg.norm(ft, axis=1)
    scale = np.minimum(1.0, MU * cf.normal_force / np.maximum(norm, 1e-300))
    start = replace(p, material=p.material.with_law(p.material.law.with_friction(MU)),
                    contact_forces=replace(cf, tangential_force=ft * scale[:, None]))
    return p, compress_isotropic(start, [1e5], progress=True)[0], int((scale < 1).sum())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mu0", type=float, required=True)
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("-o", "--out", required=True, help="output folder")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"Dmu{args.mu0:g}"
    p10, p100, projected = loose_d(args.mu0, args.n, args.seed, checkpoint=out / f"{stem}.ckpt")
    io.save(out / f"{stem}_100kPa.h5", p100, series=[p10, p100], labels=["10000", "100000"])
    print(f"{stem}: 10 kPa (mu {args.mu0:g}) Phi {p10.packing_fraction:.4f} "
          f"z* {p10.metadata['coordination_backbone']:.3f}; 100 kPa (mu {MU}) Phi {p100.packing_fraction:.4f} "
          f"z* {p100.metadata['coordination_backbone']:.3f}; "
          f"{projected} of {len(p10.contact_forces)} springs projected")
    return 0


if __name__ == "__main__":
    sys.exit(main())
