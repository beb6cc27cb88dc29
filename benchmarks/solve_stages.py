"""Where the time of `elastic_tensor` goes, stage by stage, with the solver's kernels on or off.

Usage: python benchmarks/solve_stages.py [--files A.h5,D.h5] [--tile 5,5,1] [--repeats 3]
                                         [--out results/solve_stages]

For each packing (the N = 4000 states A and D of seed 1 of the study by default, and the D
state tiled ``--tile`` times), in one process: the contact detection and assembly
(StaticSystem), the solver set-up (multigrid) and the six solves, each in CPU and wall
seconds, best of ``--repeats``, for three settings of quasistatic.sparse_kernels: NumPy/SciPy
(the kernels off), the numba kernels on one thread, on all threads (NUMBA_MIN_SIZE set to 0
or to infinity; numba.set_num_threads).  The moduli of every setting are checked equal (the
kernels give the same bits).  Records OUT.json and OUT.md with the load average at start and
end, the machine and versions.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import cpu_model  # noqa: E402

RESULTS = HERE / "results"
STUDY = Path("/work/study4000")


def _timed(fn, *args, **kwargs):
    c, w = time.process_time(), time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.process_time() - c, time.perf_counter() - w


def _built(st):
    return st.stiffness, st.reduction


def stages(packing, repeats: int) -> dict:
    """Best-of-``repeats`` CPU and wall seconds of each stage, the iterations and B, G."""
    from quasistatic.elasticity import elastic_tensor
    from quasistatic.static import static_system

    best: dict = {}
    res = None
    for _ in range(repeats):
        st, c0, w0 = _timed(static_system, packing)
        _, c1, w1 = _timed(_built, st)
        solver, c2, w2 = _timed(st.solver, method="cg")
        res, c3, w3 = _timed(elastic_tensor, st, method="cg")
        row = {"contacts": (c0, w0), "assembly and reduction": (c1, w1), "multigrid set-up": (c2, w2),
               "six solves": (c3, w3)}
        row["total"] = (sum(v[0] for v in row.values()), sum(v[1] for v in row.values()))
        if not best or row["total"][0] < best["total"][0]:
            best = row
        best_iterations = list(solver.factor.stats["iterations"])
    return {"stages": best, "iterations": best_iterations, "bulk": res.bulk_modulus, "shear": res.shear_modulus,
            "unknowns": int(res.solver["n_reduced"])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", default=f"{STUDY / 'A_seed1.h5'},{STUDY / 'D_seed1.h5'}")
    ap.add_argument("--tile", default="5,5,1", help="tiling of the last file for the large case ('' for none)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(RESULTS / "solve_stages"))
    args = ap.parse_args(argv)
    import numba
    import numpy as np

    import quasistatic
    from quasistatic import io
    from quasistatic import sparse_kernels as sk

    cases = [(Path(f).stem, io.load(f, 0)) for f in args.files.split(",") if f]
    if args.tile:
        times = tuple(int(x) for x in args.tile.split(","))
        cases.append((f"{cases[-1][0]} tiled {'x'.join(map(str, times))}", cases[-1][1].tiled(times)))
    settings = [("NumPy/SciPy", float("inf"), 1), ("kernels, 1 thread", 0, 1),
                ("kernels, all threads", 0, numba.config.NUMBA_NUM_THREADS)]
    load0 = os.getloadavg()[0]
    runs = []
    for name, pack in cases:
        for label, min_size, threads in settings:
            sk.NUMBA_MIN_SIZE = min_size
            numba.set_num_threads(threads)
            r = stages(pack, args.repeats if pack.n <= 10000 else 1)
            r.update(case=name, n=pack.n, setting=label, threads=threads)
            runs.append(r)
            print(f"{name} ({pack.n}) {label}: " + ", ".join(f"{k} {v[0]:.2f}/{v[1]:.2f}" for k, v in r["stages"].items()),
                  flush=True)
    for name, _ in cases:
        mods = {(r["bulk"], r["shear"]) for r in runs if r["case"] == name}
        assert len(mods) == 1, (name, mods)  # the kernels give the same bits
    doc = {"runs": runs, "load_average_1min": [load0, os.getloadavg()[0]], "machine": platform.node(),
           "cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
           "numba": numba.__version__, "quasistatic": quasistatic.__version__,
           "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    out = Path(args.out)
    with io.atomic_path(out.with_suffix(".json")) as tmp:
        tmp.write_text(json.dumps(doc, indent=1))
    keys = ["contacts", "assembly and reduction", "multigrid set-up", "six solves", "total"]
    md = ["# Where elastic_tensor's time goes (benchmarks/solve_stages.py)", "",
          f"{doc['cpu']}, {doc['cores']} cores, load average (1 min) {load0:.1f} at the start, "
          f"{doc['load_average_1min'][1]:.1f} at the end; numba {doc['numba']}, numpy {doc['numpy']}.  CPU / wall "
          "seconds, best of the repeats (one run for the tiled case); multigrid-preconditioned CG at the default "
          "tolerance; iterations: of the first solve and of each refinement step.  B and G are the same bits in "
          "the three settings (checked).", "",
          "| case | N | unknowns | setting | " + " | ".join(keys) + " | iterations |",
          "|---|---:|---:|---|" + "---:|" * len(keys) + "---|"]
    for r in runs:
        md.append(f"| {r['case']} | {r['n']} | {r['unknowns']} | {r['setting']} | "
                  + " | ".join(f"{r['stages'][k][0]:.2f} / {r['stages'][k][1]:.2f}" for k in keys)
                  + f" | {r['iterations']} |")
    with io.atomic_path(out.with_suffix(".md")) as tmp:
        tmp.write_text("\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
