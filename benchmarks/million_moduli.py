"""Moduli of a million grains on one machine: an equilibrated N = 4000 state tiled to 1e6 grains.

Usage: python benchmarks/million_moduli.py FILE.h5 [--index K] [--times 5,5,10] [--out results/million_moduli]

The tiled packing is still an exact equilibrium with the same tangent moduli, so B and G
must equal those of the untiled state (to the iterative tolerance of the solve, 1e-6).
Records the CPU time of each stage (tiling, the static set-up, the solve), the peak
resident memory (getrusage), B and G of both, and the machine, to OUT.json and OUT.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np

from quasistatic import __version__, io
from quasistatic.elasticity import elastic_tensor
from quasistatic.static import static_system

RESULTS = Path(__file__).parent / "results"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file")
    ap.add_argument("--index", type=int, default=0)
    ap.add_argument("--times", default="5,5,10")
    ap.add_argument("--out", default=str(RESULTS / "million_moduli"))
    args = ap.parse_args(argv)
    times = tuple(int(x) for x in args.times.split(","))
    base = io.load(args.file, args.index)
    t0 = time.process_time()
    ref = elastic_tensor(base)
    cpu_base = time.process_time() - t0
    t0 = time.process_time()
    big = base.tiled(times)
    cpu_tile = time.process_time() - t0
    print(f"tiled {base.n} x {times} = {big.n} grains in {cpu_tile:.1f} CPU s", flush=True)
    t0 = time.process_time()
    st = static_system(big)
    _ = st.stiffness, st.reduction
    cpu_setup = time.process_time() - t0
    print(f"contacts {len(st.contacts)}, assembly and reduction: {cpu_setup:.1f} CPU s", flush=True)
    t0 = time.process_time()
    res = elastic_tensor(st)
    cpu_solve = time.process_time() - t0
    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    rec = {
        "file": str(args.file), "index": args.index, "times": times, "n_base": base.n, "n": big.n,
        "contacts": len(st.contacts), "unknowns": res.solver["n_reduced"], "method": res.solver["method"],
        "cpu_s": {"base_moduli": cpu_base, "tiling": cpu_tile, "contacts_assembly_reduction": cpu_setup,
                  "factor_and_solve": cpu_solve, "timings_s": res.solver["timings_s"]},
        "peak_rss_gb": peak_gb, "bulk_base": ref.bulk_modulus, "shear_base": ref.shear_modulus,
        "bulk": res.bulk_modulus, "shear": res.shear_modulus,
        "dB": res.bulk_modulus / ref.bulk_modulus - 1, "dG": res.shear_modulus / ref.shear_modulus - 1,
        "machine": platform.node(), "python": sys.version.split()[0], "quasistatic": __version__,
        "numpy": np.__version__, "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "load_average_1min": os.getloadavg()[0],
    }
    out = Path(args.out)
    with io.atomic_path(out.with_suffix(".json")) as tmp:
        tmp.write_text(json.dumps(rec, indent=1))
    md = [
        "# Moduli of a million grains (benchmarks/million_moduli.py)", "",
        f"{args.file} [{args.index}] ({base.n} grains) tiled {times[0]}x{times[1]}x{times[2]} = {big.n} grains, "
        f"{len(st.contacts)} contacts, {res.solver['n_reduced']} unknowns, solver {res.solver['method']}.", "",
        "| quantity | value |", "|---|---|",
        f"| B, G of the base state (MPa) | {ref.bulk_modulus / 1e6:.6f}, {ref.shear_modulus / 1e6:.6f} |",
        f"| B, G of the tiled state (MPa) | {res.bulk_modulus / 1e6:.6f}, {res.shear_modulus / 1e6:.6f} |",
        f"| relative difference B, G | {rec['dB']:+.2e}, {rec['dG']:+.2e} |",
        f"| CPU s: tiling | {cpu_tile:.1f} |",
        f"| CPU s: contacts, assembly, reduction | {cpu_setup:.1f} |",
        f"| CPU s: factor/preconditioner and solves | {cpu_solve:.1f} |",
        f"| peak resident memory (GB) | {peak_gb:.2f} |",
        f"| machine, load | {rec['machine']}, {rec['load_average_1min']:.1f} |", "",
    ]
    with io.atomic_path(out.with_suffix(".md")) as tmp:
        tmp.write_text("\n".join(md))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
