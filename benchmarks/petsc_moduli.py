"""The distributed PETSc solve against the single-process one: `quasistatic moduli` of a tiled state.

Usage: python benchmarks/petsc_moduli.py FILE.h5 [--index K] [--times 5,5,1] [--ranks 1,2]
       [--out benchmarks/results/petsc_moduli]

Tiles the packing (an exact equilibrium with the same moduli), then runs in fresh processes
``quasistatic moduli T.h5 --json`` (auto: multigrid CG in one process) and, for each K of
``--ranks``, ``mpirun -n K quasistatic moduli T.h5 --solver petsc --json``.  Records per run
the wall time of the command, the CPU seconds of all its processes (getrusage of the
children), the stage timings the solver reports (the slowest process's), the iterations,
B and G and their difference to the single-process solve, the machine, versions and load.
Needs ``make petsc``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from quasistatic import __version__, io

RESULTS = Path(__file__).parent / "results"


def _run(cmd: list[str]) -> dict:
    """Wall and children-CPU seconds of ``cmd`` and its parsed JSON output."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr[-3000:]}")
    return {"wall_s": wall, "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
            "peak_rss_gb_largest_process": after.ru_maxrss / 1024**2, "result": json.loads(r.stdout)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file")
    ap.add_argument("--index", type=int, default=0)
    ap.add_argument("--times", default="5,5,1")
    ap.add_argument("--ranks", default="1,2")
    ap.add_argument("--out", default=str(RESULTS / "petsc_moduli"))
    args = ap.parse_args(argv)
    times = tuple(int(x) for x in args.times.split(","))
    ranks = [int(x) for x in args.ranks.split(",")]
    big = io.load(args.file, args.index).tiled(times)
    root = ["--allow-run-as-root"] if os.geteuid() == 0 else []
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "tiled.h5"
        io.save(f, big)
        qs = [sys.executable, "-m", "quasistatic", "moduli", str(f), "--json"]
        runs = [{"solver": "auto (one process)", "ranks": 1, **_run(qs)}]
        for k in ranks:
            mpirun = ["mpirun", "-n", str(k), *root, "--oversubscribe"]
            runs.append({"solver": "petsc", "ranks": k, **_run([*mpirun, *qs, "--solver", "petsc"])})
    ref = runs[0]["result"]
    rows = []
    for r in runs:
        res = r.pop("result")
        r.update({"method": res["solver"]["method"], "timings_s": res["solver"]["timings_s"],
                  "iterations": res["solver"].get("iterations"), "bulk_modulus": res["bulk_modulus"],
                  "shear_modulus": res["shear_modulus"],
                  "dB": res["bulk_modulus"] / ref["bulk_modulus"] - 1, "dG": res["shear_modulus"] / ref["shear_modulus"] - 1,
                  "cpu_s_all_ranks_reported": res["solver"].get("cpu_s_all_ranks")})
        rows.append(r)
    rec = {"file": str(args.file), "index": args.index, "times": times, "n": big.n,
           "unknowns": ref["solver"]["n_reduced"], "runs": rows, "machine": platform.node(),
           "cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
           "python": sys.version.split()[0], "quasistatic": __version__,
           "load_average_1min": [load0, os.getloadavg()[0]],
           "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    out = Path(args.out)
    with io.atomic_path(out.with_suffix(".json")) as tmp:
        tmp.write_text(json.dumps(rec, indent=1))
    md = ["# Distributed moduli: PETSc over MPI against one process (benchmarks/petsc_moduli.py)", "",
          f"{args.file} [{args.index}] tiled {'x'.join(map(str, times))} = {big.n} grains, {ref['solver']['n_reduced']} "
          f"unknowns; {rec['cores']} cores, load average {load0:.1f} → {rec['load_average_1min'][1]:.1f}; "
          f"quasistatic {__version__}, {rec['date']}.", "",
          "| solver | processes | wall s | CPU s (all processes) | assembly s | set-up s | solve s | iterations | "
          "B − B_ref | G − G_ref |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        t = r["timings_s"]
        md.append(f"| {r['method']} | {r['ranks']} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | {t.get('assembly', 0):.1f} | "
                  f"{t.get('factorization', 0):.1f} | {t.get('solve', 0):.1f} | {r['iterations'] or '-'} | "
                  f"{r['dB']:+.1e} | {r['dG']:+.1e} |")
    with io.atomic_path(out.with_suffix(".md")) as tmp:
        tmp.write_text("\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
