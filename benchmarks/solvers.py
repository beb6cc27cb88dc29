"""Solvers for the moduli: direct (CHOLMOD orderings, SuperLU) against preconditioned CG.

For each packing, the reduced stiffness matrix (symmetric part) is solved for the six
strain right-hand sides by

* CHOLMOD with the orderings default / amd / metis / nesdis (the reference: "default"),
* SciPy SuperLU (the fallback),
* conjugate gradients preconditioned by block Jacobi (6×6 grain blocks), by an incomplete
  LU factorization (spilu), and by smoothed-aggregation algebraic multigrid (pyamg, a
  benchmark-only dependency: `pip install pyamg`), at relative tolerances 1e-4 … 1e-12,

and the error of B and G against the reference, the time and the peak memory of each are
recorded.  Packings: benchmarks/make_packings.py (frictionless-relaxed random packings made
frictional, glass).  Usage:

    python benchmarks/solvers.py --sizes 1000,4000 --out benchmarks/results
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import scipy
import scipy.sparse as sp
import scipy.sparse.linalg as spla

sys.path.insert(0, str(Path(__file__).parent))
import quasistatic as q  # noqa: E402
from quasistatic.assembly import assemble  # noqa: E402
from quasistatic.elasticity import isotropic_projection  # noqa: E402
from quasistatic.laws import is_frictionless  # noqa: E402
from quasistatic.linalg import backend_versions, factorize  # noqa: E402
from quasistatic.reduction import reduce_dofs  # noqa: E402

TOLERANCES = (1e-2, 1e-4, 1e-6, 1e-8, 1e-10)


def moduli_from(y, q_, system):
    c = system.affine + system.stress_coupling @ (q_ @ y) / system.volume
    return isotropic_projection(c)


def timed(fn):
    """(result, CPU seconds of this process, peak traced memory in bytes).

    CPU time, not wall time: this machine is shared, and CPU time is what a stage costs.
    (BLAS threads count in process_time, so a 2-thread factorization shows its total work.)"""
    tracemalloc.start()
    t0 = time.process_time()
    out = fn()
    dt = time.process_time() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return out, dt, peak


def block_jacobi(a: sp.csr_matrix, grain_of_column: np.ndarray):
    """Inverse of the diagonal blocks of ``a`` that belong to one grain (3 to 6 unknowns each)."""
    a = a.tocsr()
    order = np.argsort(grain_of_column, kind="stable")
    bounds = np.flatnonzero(np.diff(np.r_[-1, grain_of_column[order], -2]))
    rows, cols, vals = [], [], []
    for k in range(len(bounds) - 1):
        idx = order[bounds[k]:bounds[k + 1]]
        blk = np.linalg.inv(a[idx][:, idx].toarray())
        rows.append(np.repeat(idx, len(idx)))
        cols.append(np.tile(idx, len(idx)))
        vals.append(blk.ravel())
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=a.shape)


def cg_solve(a, b, m, tol):
    out = np.zeros_like(b)
    its = []
    for k in range(b.shape[1]):
        count = [0]

        def cb(_):
            count[0] += 1

        x, info = spla.cg(a, b[:, k], rtol=tol, atol=0.0, M=m, maxiter=3000, callback=cb)
        out[:, k] = x
        its.append(count[0] if info == 0 else -count[0])
    return out, its


def run_one(packing, label):
    law = packing.material.law
    contacts = q.find_contacts(packing)
    system = assemble(packing, contacts)
    red = reduce_dofs(packing, contacts, system, is_frictionless(law))
    kr = (red.Q.T @ system.K @ red.Q).tocsr()
    ks = (0.5 * (kr + kr.T)).tocsr()
    b = red.Q.T @ system.xi
    rows = []
    ref = None
    for method, ordering in [("cholmod", "default"), ("cholmod", "amd"), ("cholmod", "metis"),
                             ("cholmod", "nesdis"), ("splu", "default")]:
        try:
            (f, t_fact, mem) = timed(lambda: factorize(ks, method=method, ordering=ordering))
            y, t_solve, _ = timed(lambda: f.solve(b))
        except Exception as exc:  # noqa: BLE001 - record what failed
            rows.append({"solver": f"{method}/{ordering}", "error": str(exc)})
            continue
        bg = moduli_from(y, red.Q, system)
        if ref is None:
            ref = bg
        rows.append({"solver": f"{method}/{ordering}", "time_factor_s": t_fact, "time_solve_s": t_solve,
                     "peak_mb": mem / 1e6, "nnz_factor": f.nnz_factor,
                     "err_B": abs(bg[0] / ref[0] - 1), "err_G": abs(bg[1] / ref[1] - 1)})
    precs = {}
    (precs["jacobi"], t_j, _) = timed(lambda: block_jacobi(ks, red.particle_of_column()))
    try:
        (ilu, t_i, _) = timed(lambda: spla.spilu(ks.tocsc(), drop_tol=1e-4, fill_factor=10))
        precs["ilu"] = spla.LinearOperator(ks.shape, ilu.solve)
    except RuntimeError as exc:
        rows.append({"solver": "cg/ilu", "error": str(exc)})
        t_i = 0
    try:
        import pyamg

        (ml, t_a, _) = timed(lambda: pyamg.smoothed_aggregation_solver(ks, B=None, max_coarse=500))
        precs["amg"] = ml.aspreconditioner()
    except ImportError:
        t_a = 0
    setup = {"jacobi": t_j, "ilu": t_i, "amg": t_a}
    for name, m in precs.items():
        for tol in TOLERANCES:
            (res, t, mem) = timed(lambda: cg_solve(ks, b, m, tol))
            y, its = res
            bg = moduli_from(y, red.Q, system)
            rows.append({"solver": f"cg/{name}", "tolerance": tol, "time_setup_s": setup[name], "time_solve_s": t,
                         "peak_mb": mem / 1e6, "iterations": its,
                         "err_B": abs(bg[0] / ref[0] - 1), "err_G": abs(bg[1] / ref[1] - 1)})
    return {"label": label, "n": packing.n, "n_contacts": len(contacts), "n_unknowns": int(ks.shape[0]),
            "pressure": float(np.trace(system.stress) / 3), "rows": rows}


def machine():
    cpu = "unknown"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import os

    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, **backend_versions(), "load_average": os.getloadavg()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="1000")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    from make_packings import load_or_make

    results = {"machine": machine(), "runs": []}
    for n in map(int, args.sizes.split(",")):
        packing = load_or_make(n)
        results["runs"].append(run_one(packing, f"random N={n}"))
        print(json.dumps(results["runs"][-1], indent=1)[:4000])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "solvers.json").write_text(json.dumps(results, indent=1))
    lines = ["# Solvers for the moduli", "", f"machine: {results['machine']}", ""]
    for run in results["runs"]:
        lines += [f"## {run['label']}: {run['n_unknowns']} unknowns, P = {run['pressure']:.4g} Pa", "",
                  "| solver | tol | setup+factor (CPU s) | solve 6 rhs (CPU s) | peak MB | iterations | err B | err G |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in run["rows"]:
            if "error" in r:
                lines.append(f"| {r['solver']} | | failed: {r['error'][:60]} | | | | | |")
                continue
            setup = r.get("time_factor_s", r.get("time_setup_s", 0))
            its = r.get("iterations")
            lines.append(f"| {r['solver']} | {r.get('tolerance', '')} | {setup:.3f} | {r['time_solve_s']:.3f} | "
                         f"{r['peak_mb']:.1f} | {max(its) if its else ''} | {r['err_B']:.1e} | {r['err_G']:.1e} |")
        lines.append("")
    (out / "solvers.md").write_text("\n".join(lines))
    print(f"wrote {out / 'solvers.md'}")


if __name__ == "__main__":
    main()
