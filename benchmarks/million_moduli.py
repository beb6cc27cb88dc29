"""Moduli of a million grains on one machine: an equilibrated N = 4000 state tiled to 1e6 grains.

Usage: python benchmarks/million_moduli.py FILE.h5 [--index K] [--times 5,5,10] [--out results/million_moduli]
       [--cli TILED.h5]

``--cli TILED.h5``: write the tiled packing there (kept if it exists and is that tiling) and
time the command ``quasistatic moduli TILED.h5 --json`` in a child process (user, system
and wall seconds, peak resident memory of the child), as a user runs it; without it the
library path (static_system + elastic_tensor) in this process, stage by stage.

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
    ap.add_argument("--cli", default=None, metavar="TILED.h5")
    args = ap.parse_args(argv)
    if args.cli:
        return run_cli(args)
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


def run_cli(args) -> int:
    """The tiled file, then ``quasistatic moduli`` on it in a child process, timed."""
    import subprocess

    times = tuple(int(x) for x in args.times.split(","))
    base = io.load(args.file, args.index)
    ref = elastic_tensor(base)
    tiled = Path(args.cli)
    if not tiled.exists():
        t0 = time.process_time()
        io.save(tiled, base.tiled(times))
        print(f"wrote {tiled} in {time.process_time() - t0:.1f} CPU s", flush=True)
    else:  # kept only if it is this tiling: the same grains, cell and forces repeated
        kept, want = io.load(tiled), base.tiled(times)
        same = kept.n == want.n and np.array_equal(kept.positions, want.positions) and np.array_equal(
            kept.box.matrix, want.box.matrix)
        if not same:
            sys.exit(f"{tiled}: exists and is not {args.file} [{args.index}] tiled {args.times}; remove it or give "
                     "another path")
    load0 = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "quasistatic.cli", "moduli", str(tiled), "--json"],
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        print(r.stderr, file=sys.stderr)
        return r.returncode
    out_json = json.loads(r.stdout)
    user, system = after.ru_utime - before.ru_utime, after.ru_stime - before.ru_stime
    rec = {
        "path": "cli", "command": f"quasistatic moduli {tiled.name} --json", "file": str(args.file),
        "index": args.index, "times": times, "n_base": base.n, "n": out_json["n_particles"],
        "contacts": out_json["n_contacts"], "unknowns": out_json["solver"]["n_reduced"],
        "method": out_json["solver"]["method"], "timings_s": out_json["solver"]["timings_s"],
        "user_s": user, "system_s": system, "cpu_s": user + system, "wall_s": wall,
        "peak_rss_gb": after.ru_maxrss / 1024**2, "numba_threads": os.environ.get("NUMBA_NUM_THREADS", "cores"),
        "bulk_base": ref.bulk_modulus, "shear_base": ref.shear_modulus,
        "bulk": out_json["bulk_modulus"], "shear": out_json["shear_modulus"],
        "dB": out_json["bulk_modulus"] / ref.bulk_modulus - 1, "dG": out_json["shear_modulus"] / ref.shear_modulus - 1,
        "equilibrium_verdict": (out_json.get("equilibrium_verdict") or {}).get("verdict"),
        "machine": platform.node(), "cores": os.cpu_count(), "python": sys.version.split()[0],
        "quasistatic": __version__, "numpy": np.__version__,
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "load_average_1min": [load0, os.getloadavg()[0]],
    }
    out = Path(args.out)
    with io.atomic_path(out.with_suffix(".json")) as tmp:
        tmp.write_text(json.dumps(rec, indent=1))
    t = rec["timings_s"]
    md = [
        "# Moduli of a million grains (benchmarks/million_moduli.py --cli)", "",
        f"{args.file} [{args.index}] ({base.n} grains) tiled {times[0]}x{times[1]}x{times[2]} = {rec['n']} grains, "
        f"{rec['contacts']} contacts, {rec['unknowns']} unknowns; `{rec['command']}` in a child process "
        f"(solver {rec['method']}, numba threads: {rec['numba_threads']}).", "",
        "| quantity | value |", "|---|---|",
        f"| B, G of the base state (MPa) | {ref.bulk_modulus / 1e6:.6f}, {ref.shear_modulus / 1e6:.6f} |",
        f"| B, G of the tiled state (MPa) | {rec['bulk'] / 1e6:.6f}, {rec['shear'] / 1e6:.6f} |",
        f"| relative difference B, G | {rec['dB']:+.2e}, {rec['dG']:+.2e} |",
        f"| equilibrium verdict | {rec['equilibrium_verdict']} |",
        f"| CPU s of the command: user, system, total | {user:.1f}, {system:.1f}, {user + system:.1f} |",
        f"| wall s of the command | {wall:.1f} |",
        "| wall s inside: contacts, assembly, preconditioner, solve | "
        f"{t['contacts']:.1f}, {t['assembly']:.1f}, {t['factorization']:.1f}, {t['solve']:.1f} |",
        f"| peak resident memory (GB) | {rec['peak_rss_gb']:.2f} |",
        f"| machine, cores, load (1 min) at start and end | {rec['machine']}, {rec['cores']}, "
        f"{load0:.1f}, {rec['load_average_1min'][1]:.1f} |", "",
    ]
    with io.atomic_path(out.with_suffix(".md")) as tmp:
        tmp.write_text("\n".join(md))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
