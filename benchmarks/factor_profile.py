"""Where the factorization stage spends its time: ordering, numeric factorization, nnz(L) copy.

Runs the steps of StaticSystem.solver (quasistatic.reduction.reduced_solver /
quasistatic.linalg._cholmod_factor) one by one on a cached packing, timing each (wall and
CPU, minimum of --repeats): Qᵀ K Q and its symmetry test (StaticSystem.symmetric_part of a
fresh static system per repeat: it keeps what it computed), CHOLMOD analysis (ordering) for
each ordering, the numeric supernodal factorization, ``f.L()`` (what linalg does to report
nnz(L)), and the 6 solves before and after it.  Usage: python benchmarks/factor_profile.py --n 4000
Appends to benchmarks/results/core_factor_profile.json.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

import scipy.sparse as sp

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))


def cpu():
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


def step(rec, name, fn, repeats=1):
    best = None
    for _ in range(repeats):
        c0, t0 = cpu(), time.perf_counter()
        out = fn()
        w, c = time.perf_counter() - t0, cpu() - c0
        if best is None or c < best[1]:
            best = (w, c)
    rec[name] = {"wall_s": best[0], "cpu_s": best[1], "loadavg": os.getloadavg()[0]}
    print(f"{name}: wall {best[0]:.3f} s, cpu {best[1]:.3f} s", flush=True)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--tiled", action="store_true")
    args = ap.parse_args()
    import make_packings as mk
    import sksparse.cholmod as ch

    from quasistatic.static import static_system

    p = mk.load_or_make(args.n, tiled=args.tiled or None)
    st = static_system(p)
    s, r = st.stiffness, st.reduction
    rec = {"n": args.n, "tiled": bool(args.tiled), "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}

    def fresh():
        """A static system of the same contacts with K and Q built, K_r not yet (built outside the timer)."""
        x = static_system(p, contacts=st.contacts)
        _ = x.reduction
        return x

    systems = iter([fresh() for _ in range(args.repeats)])
    ks = sp.csc_matrix(step(rec, "qtkq_and_symmetry", lambda: next(systems).symmetric_part, args.repeats))
    for o in ("amd", "metis", "nesdis", "default"):
        f = step(rec, f"analyze_{o}", lambda o=o: ch.analyze(ks, ordering_method=o, mode="supernodal"), args.repeats)
    f = ch.analyze(ks, ordering_method="default", mode="supernodal")

    def numeric():
        g = f.copy()
        g.cholesky_inplace(ks)
        return g

    g = step(rec, "numeric_default", numeric, args.repeats)
    b = s.xi[:, :6]
    bq = r.Q.T @ b
    step(rec, "solve6_supernodal", lambda: g.solve_A(bq), args.repeats)
    nnz = step(rec, "L_copy_for_nnz", lambda: g.L().nnz, 1)
    step(rec, "solve6_after_L", lambda: g.solve_A(bq), args.repeats)
    step(rec, "full_cholesky_call_default", lambda: ch.cholesky(ks, ordering_method="default", mode="supernodal"),
         args.repeats)
    rec["nnz_factor"] = int(nnz)
    out = HERE / "results" / "core_factor_profile.json"
    old = json.loads(out.read_text()) if out.exists() else {}
    old[f"{args.n}{'_tiled' if args.tiled else ''}"] = rec
    out.write_text(json.dumps(old, indent=1))


if __name__ == "__main__":
    main()
