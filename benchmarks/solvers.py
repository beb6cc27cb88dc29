"""Solvers for the moduli: CHOLMOD orderings and the SuperLU fallback against preconditioned CG.

For each packing the moduli are computed as quasistatic.elasticity.elastic_tensor does
(the packing's quasistatic.static_system: StaticSystem.solver, then ReducedSolver.solve on
the six strain right-hand sides, refinement for the non-symmetric prestress part included) by

* CHOLMOD with the orderings nesdis (the toolkit's "default"), metis, amd;
* SciPy SuperLU (the fallback without scikit-sparse);
* conjugate gradients (all six right-hand sides at once) preconditioned by smoothed-
  aggregation algebraic multigrid ("cg-amg": quasistatic.linalg.multigrid, pyamg setup) and
  by block Jacobi ("cg-jacobi"), at relative residuals 1e-4 … 1e-12 (one setup, then one
  solve per tolerance); incomplete LU (SciPy spilu) as a CG preconditioner at N = 1000 only;

and records the CPU time of the setup (Qᵀ K Q + factorization or preconditioner) and of the
solve, the peak resident memory above the state before the setup (VmHWM, reset through
/proc/self/clear_refs, so CHOLMOD's own allocations count), and the errors of B, G and of the
whole tensor against the direct solution (CHOLMOD nesdis; above --direct-max grains, CG-AMG at
the tightest tolerance, marked).  Packings (benchmarks/make_packings.py): the dense frictional
benchmark packings (P ≈ 40 MPa) and near-jamming MD states at 10 kPa (the hard case).

    python benchmarks/solvers.py --sizes 1000,4000 --jammed D:1000,A:1000
    python benchmarks/solvers.py --path D:1000,dense:4000   # reuse along compression paths
    python benchmarks/solvers.py --report           # rewrite solvers.md / .png from solvers*.json

Results are merged into OUT/solvers.json (one entry per packing label, replaced when run
again); OUT/solvers.md and OUT/solvers.png are regenerated from all entries.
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
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402
from _common import cpu_model, reset_peak, status_bytes  # noqa: E402

import quasistatic as q  # noqa: E402
from quasistatic import linalg  # noqa: E402
from quasistatic import reduction as R  # noqa: E402
from quasistatic.elasticity import isotropic_projection  # noqa: E402
from quasistatic.io import atomic_path  # noqa: E402
from quasistatic.linalg import backend_versions, pcg  # noqa: E402

TOLERANCES = (1e-4, 1e-6, 1e-8, 1e-10, 1e-12)
ORDERINGS = ("nesdis", "metis", "amd")
#: error below which a configuration meets the accuracy asked of the default (B and G, relative)
TARGET = 1e-6


# -- measurement helpers (memory probes: _common) ------------------------------------------
class Meter:
    """CPU time (process_time: all threads) and peak RSS above ``base`` (bytes) of a block."""

    def __init__(self, base: int | None = None):
        self.base = base

    def __enter__(self):
        reset_peak()
        if self.base is None:
            self.base = status_bytes("VmRSS")
        self.t0 = time.process_time()
        self.w0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.cpu = time.process_time() - self.t0
        self.wall = time.perf_counter() - self.w0
        self.peak = max(status_bytes("VmHWM") - self.base, 0)
        return False


def machine() -> dict:
    return {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            **backend_versions(), "quasistatic": q.__version__,
            "env_threads": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}}


def moduli(system, x) -> tuple[np.ndarray, float, float]:
    c = system.affine + system.stress_coupling @ x / system.volume
    b, g = isotropic_projection(c)
    return c, b, g


# -- one packing -----------------------------------------------------------------------
def prepare(packing, contacts=None):
    """The packing's static system with its stiffness system and reduction built (not K_r)."""
    st = q.static_system(packing, contacts=contacts)
    _ = st.reduction  # built now, with the stiffness system it needs
    return st


def fresh(st):
    """A new static system of the same packing and contacts, K and Q built: a StaticSystem
    keeps K_r and its solvers, so each timed setup starts from one that has neither."""
    return prepare(st.packing, st.contacts)


def run_direct(st, method, ordering):
    st = fresh(st)
    system = st.stiffness
    with Meter() as m1:  # the setup: Qᵀ K Q (StaticSystem.reduced_matrix) and the factorization
        solver = st.solver(method=method, ordering=ordering)
    with Meter(m1.base) as m2:
        x = solver.solve(system.xi, system.xi_scale)
    c, b, g = moduli(system, x)
    return {"solver": f"{method}/{ordering}", "setup_s": m1.cpu, "solve_s": m2.cpu, "wall_s": m1.wall + m2.wall,
            "peak_mb": max(m1.peak, m2.peak) / 1e6, "nnz_factor": int(solver.factor.nnz_factor),
            "refinement": int(solver.iterations), "C": c, "B": b, "G": g, "loadavg": os.getloadavg()[0]}


def run_iterative(st, method, tolerances):
    rows = []
    st = fresh(st)
    system, red = st.stiffness, st.reduction
    with Meter() as m1:  # the setup: Qᵀ K Q (StaticSystem.reduced_matrix) and the preconditioner
        solver = st.solver(method=method, tolerance=tolerances[0])
    f = solver.factor
    for k, tol in enumerate(tolerances):
        f.tolerance = tol
        s = R.iterative_solver(red, solver.matrix, f, solver.symmetric, tol)
        f.stats["iterations"] = []
        with Meter(m1.base) as m2:
            try:
                x = s.solve(system.xi, system.xi_scale)
            except q.StiffnessError as exc:
                rows.append({"solver": f"{method}", "tolerance": tol, "error": str(exc)[:120]})
                continue
        c, b, g = moduli(system, x)
        rows.append({"solver": method, "preconditioner": f.ordering, "tolerance": tol,
                     "setup_s": m1.cpu, "solve_s": m2.cpu, "wall_s": (m1.wall if k == 0 else 0.0) + m2.wall,
                     "peak_mb": max(m1.peak, m2.peak) / 1e6, "nnz_factor": int(f.nnz_factor),
                     "iterations": list(f.stats["iterations"]), "levels": f.stats.get("levels"),
                     "refinement": int(s.iterations), "C": c, "B": b, "G": g, "loadavg": os.getloadavg()[0]})
    return rows


def run_ilu(st, tol=1e-6, max_iterations=500):
    """CG preconditioned by SciPy's incomplete LU of the symmetric part (not SPD: may fail)."""
    system, red = st.stiffness, st.reduction
    ks = st.symmetric_part.tocsc()  # not timed: the setup here is the ILU alone
    b = red.Q.T @ system.xi
    with Meter() as m1:
        try:
            ilu = spla.spilu(ks, drop_tol=1e-4, fill_factor=10)
        except RuntimeError as exc:
            return {"solver": "cg-ilu", "tolerance": tol, "error": str(exc)[:120]}

    class M:
        def __matmul__(self, r):
            return np.column_stack([ilu.solve(r[:, j]) for j in range(r.shape[1])])

    with Meter(m1.base) as m2:
        try:
            y, its = pcg(ks.tocsr(), b, M(), tol, max_iterations)
        except q.StiffnessError as exc:
            return {"solver": "cg-ilu", "tolerance": tol, "setup_s": m1.cpu, "error": str(exc)[:120]}
    c, bb, g = moduli(system, red.Q @ y)
    return {"solver": "cg-ilu", "tolerance": tol, "setup_s": m1.cpu, "solve_s": m2.cpu, "wall_s": m1.wall + m2.wall,
            "peak_mb": max(m1.peak, m2.peak) / 1e6, "iterations": [its], "C": c, "B": bb, "G": g,
            "note": "symmetric part only, no refinement", "loadavg": os.getloadavg()[0]}


def _min_of(runs: list[list[dict]]) -> list[dict]:
    """Per configuration, the repeat with the least CPU time (the first call of a library pays
    for page faults and lazy initialisation; the machine is shared)."""
    out = []
    for rows in zip(*runs):
        ok = [r for r in rows if "error" not in r]
        best = min(ok, key=_total) if ok else rows[0]
        best = dict(best)
        best["repeats_cpu_s"] = [_total(r) for r in ok]
        out.append(best)
    return out


def run_packing(packing, label, args):
    t0 = time.process_time()
    st = prepare(packing)  # contacts, rattlers, K (backbone contacts), reduction
    prep = time.process_time() - t0
    contacts, system, red = st.contacts, st.stiffness, st.reduction
    n = packing.n
    rows = []
    reps = args.repeats if n <= args.repeat_max else 1
    if n <= args.direct_max:
        for o in ORDERINGS:
            if o == "amd" and n > args.amd_max:
                continue
            rows += _min_of([[run_direct(st, "cholmod", o)] for _ in range(reps)])
            print(f"  {label}: cholmod/{o} {rows[-1]['repeats_cpu_s']} CPU s", flush=True)
        if n <= args.splu_max:
            rows += _min_of([[run_direct(st, "splu", "default")] for _ in range(reps)])
            print(f"  {label}: splu {rows[-1]['repeats_cpu_s']} CPU s", flush=True)
    for method in ("cg-amg", "cg-jacobi"):
        if method == "cg-jacobi" and n > args.jacobi_max:
            continue
        rows += _min_of([run_iterative(st, method, TOLERANCES) for _ in range(reps)])
        done = [r for r in rows if r["solver"] == method and "error" not in r]
        print(f"  {label}: {method} " + ", ".join(f"{r['tolerance']:g}: {r['setup_s'] + r['solve_s']:.2f} s "
                                               f"({max(r['iterations'])} it)" for r in done), flush=True)
    if n <= args.ilu_max:
        rows.append(run_ilu(st))
    ref = next((r for r in rows if r["solver"] == "cholmod/nesdis"), None)
    ref_kind = "cholmod/nesdis"
    if ref is None:
        cands = [r for r in rows if r["solver"] == "cg-amg" and "error" not in r]
        ref = min(cands, key=lambda r: r["tolerance"])
        ref_kind = f"cg-amg at {ref['tolerance']:g}"
    for r in rows:
        if "error" in r:
            continue
        r["err_B"] = abs(r["B"] / ref["B"] - 1)
        r["err_G"] = abs(r["G"] / ref["G"] - 1)
        r["err_C"] = float(np.abs(r["C"] - ref["C"]).max() / np.abs(ref["C"]).max())
        r["is_reference"] = r is ref
    for r in rows:
        if "C" in r:
            r["C"] = np.asarray(r["C"]).tolist()
    meta = packing.metadata or {}
    pa, ga = isotropic_projection(system.affine)
    return {"label": label, "n": n, "n_contacts": len(contacts), "n_unknowns": int(red.size),
            "pressure": float(np.trace(system.stress) / 3), "phi": packing.packing_fraction,
            "z": 2 * len(contacts) / n, "rattlers": float(red.rattlers.mean()),
            "recipe": meta.get("recipe"), "state": meta.get("state"), "reference": ref_kind,
            "B": ref["B"], "G": ref["G"], "B_affine_over_B": pa / ref["B"], "G_affine_over_G": ga / ref["G"],
            "asymmetry": float(system.asymmetry()), "prepare_s": prep, "auto_would_use": _auto(red.size),
            "rows": rows, "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "loadavg_start": os.getloadavg()}


def _auto(n_unknowns: int) -> str:
    if n_unknowns > R.iterative_above():
        return "cg-amg" if linalg.amg_available() else "cg-jacobi"
    return "cholmod/nesdis"


# -- report ------------------------------------------------------------------------------
def _total(r):
    return r.get("setup_s", 0.0) + r.get("solve_s", 0.0)


def _err(r):
    return max(r.get("err_B", np.inf), r.get("err_G", np.inf))


def best_per_packing(run) -> dict:
    ok = [r for r in run["rows"] if "error" not in r and not r.get("is_reference_only")]
    good = [r for r in ok if _err(r) <= TARGET or r["solver"].startswith(("cholmod", "splu"))]
    return min(good, key=_total) if good else None


def _name(r):
    return r["solver"] + (f" @ {r['tolerance']:g}" if "tolerance" in r else "")


def write_report(out: Path, data: dict, path_data: dict | None) -> None:
    runs = sorted(data["runs"].values(), key=lambda r: (r["pressure"] < 1e6, r["n"], r["label"]))
    lines = ["# Solvers for the moduli", "",
             "Generated by `benchmarks/solvers.py` (see its docstring for what is measured) on "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.  CPU times are process CPU seconds (all "
             "threads: CHOLMOD's BLAS uses two), setup = Qᵀ K Q + factorization or preconditioner, solve = the "
             "six strain right-hand sides with the refinement for the non-symmetric prestress part; the "
             "errors are relative to the reference of each packing; peak = resident memory above the state "
             "before the setup (it counts new pages only: a configuration that reuses memory freed by the previous "
             "one shows less).  The machine is shared: the 1-minute load average is given with each packing; "
             "between quiet and busy times the CPU time of one configuration varies by tens of per cent, and "
             "that of multithreaded BLAS (CHOLMOD) also by the time the second thread spins.", "",
             f"machine: {data['machine']}", ""]
    lines += ["## Packings", "",
              "| packing | N | unknowns | P (Pa) | Φ | z | rattlers | G_aff/G | asymmetry | reference | load |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for run in runs:
        lines.append(f"| {run['label']} | {run['n']} | {run['n_unknowns']} | {run['pressure']:.3g} | {run['phi']:.4f} | "
                     f"{run['z']:.3f} | {run['rattlers']:.3f} | {run['G_affine_over_G']:.3g} | {run['asymmetry']:.1e} | "
                     f"{run['reference']} | {run['loadavg_start'][0]:.1f} |")
    lines += ["", "## Default per size", "",
              f"Fastest configuration whose B and G are within {TARGET:g} of the reference (direct solutions count "
              "as exact), against what `method=\"auto\"` uses now (thresholds in quasistatic/reduction.py: CHOLMOD "
              f"up to {R.AMG_ABOVE} reduced unknowns, CG-AMG above; {R.JACOBI_ABOVE} for block-Jacobi CG "
              f"without pyamg; iterative tolerance {R.ITERATIVE_TOLERANCE:g}).", "",
              "| packing | unknowns | fastest within target | CPU s | auto uses | its CPU s | auto / fastest | "
              "its err B | its err G |",
              "|---|---|---|---|---|---|---|---|---|"]
    worst = []
    for run in runs:
        best = best_per_packing(run)
        auto = _auto(run["n_unknowns"])
        ar = next((r for r in run["rows"] if "error" not in r and (r["solver"] == auto if auto.startswith("cholmod")
                   else (r["solver"] == auto and r.get("tolerance") == R.ITERATIVE_TOLERANCE))), None)
        ratio = _total(ar) / _total(best) if ar and best else None
        if ratio:
            worst.append((ratio, run["label"]))
        lines.append(f"| {run['label']} | {run['n_unknowns']} | {_name(best) if best else '–'} | "
                     f"{_total(best):.3g} | {auto}{f' @ {R.ITERATIVE_TOLERANCE:g}' if not auto.startswith('cholmod') else ''} | "
                     + (f"{_total(ar):.3g} | {ratio:.2f} | {ar['err_B']:.1e} | {ar['err_G']:.1e} |" if ar
                        else "not measured | | | |"))
    if worst:
        r, lab = max(worst)
        errs = [max(x["err_B"], x["err_G"]) for run in runs for x in run["rows"] if "error" not in x
                and x["solver"] == "cg-amg" and x.get("tolerance") == R.ITERATIVE_TOLERANCE]
        lines += ["", f"`auto` is within {r:.2f}× of the fastest configuration on every packing (worst: {lab}); "
                  f"CG-AMG at the default tolerance {R.ITERATIVE_TOLERANCE:g} has B and G errors ≤ {max(errs):.1e} "
                  f"over all packings (the target is {TARGET:g})."]
    for run in runs:
        lines += ["", f"## {run['label']}: N = {run['n']}, {run['n_unknowns']} unknowns, P = {run['pressure']:.3g} Pa "
                  f"(load {run['loadavg_start'][0]:.1f})", "",
                  "| solver | tol | setup CPU s | solve CPU s | total CPU s | wall s | peak MB | CG iterations | levels | "
                  "err B | err G | err C |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in run["rows"]:
            if "error" in r:
                lines.append(f"| {r['solver']} | {r.get('tolerance', '')} | failed: {r['error'][:90]} |||||||||||")
                continue
            its = r.get("iterations")
            ref = " (reference)" if r.get("is_reference") else ""
            lines.append(
                f"| {r['solver']}{ref} | {r.get('tolerance', '')} | {r['setup_s']:.3f} | {r['solve_s']:.3f} | "
                f"**{_total(r):.3f}** | {r['wall_s']:.2f} | {r['peak_mb']:.0f} | {'+'.join(map(str, its)) if its else ''} | "
                f"{r.get('levels') or ''} | {r['err_B']:.1e} | {r['err_G']:.1e} | {r['err_C']:.1e} |")
    if path_data:
        lines += path_report(path_data)
    (out / "solvers.md").write_text("\n".join(lines) + "\n")


def plot(out: Path, data: dict, path_data: dict | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker  # noqa: F401

    runs = sorted(data["runs"].values(), key=lambda r: (r["pressure"] < 1e6, r["n"], r["label"]))
    ncol = min(len(runs), 4)
    nrow = (len(runs) + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.6 * nrow), squeeze=False)
    style = {"cg-amg": ("C0", "o"), "cg-jacobi": ("C1", "s"), "cg-ilu": ("C4", "v")}
    for ax, run in zip(axes.flat, runs):
        for name, (col, mk) in style.items():
            rs = sorted((r for r in run["rows"] if r["solver"] == name and "error" not in r), key=lambda r: -r["tolerance"])
            if rs:
                ax.loglog([_total(r) for r in rs], [max(_err(r), 1e-16) for r in rs], marker=mk, color=col, label=name)
                for r in rs:
                    ax.annotate(f"{r['tolerance']:.0e}", (_total(r), max(_err(r), 1e-16)), fontsize=6,
                                xytext=(3, 2), textcoords="offset points")
        for r in run["rows"]:
            if "error" not in r and r["solver"].startswith(("cholmod", "splu")):
                ax.loglog([_total(r)], [max(_err(r), 1e-16)], marker="*" if "cholmod" in r["solver"] else "x",
                          ls="", ms=9, label=r["solver"])
        ax.axhline(TARGET, color="crimson", lw=0.8, ls="--")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # no overlapping minor labels
        ax.set_title(f"{run['label']} ({run['n_unknowns']} unknowns)", fontsize=9)
        ax.set_xlabel("CPU s (setup + 6 solves)")
        ax.set_ylabel("max(err B, err G)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(runs):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(out / "solvers.png", dpi=110)
    plt.close(fig)


# -- factorization reuse along a compression path ------------------------------------------
def run_path(state: str, n: int, args) -> dict:
    """Each state of a compression path: independent elastic_tensor calls against
    quasistatic.pathsolve.PathSolver, state by state and strategy by strategy interleaved (so
    that the varying load of the shared machine falls on all alike); CPU time and agreement."""
    import make_packings as mk

    from quasistatic.elasticity import elastic_tensor
    from quasistatic.pathsolve import PathSolver

    states, labels = mk.load_or_make_dense_path(n) if state == "DENSE" else mk.load_or_make_path(state, n)
    names = args.path_strategies.split(",")
    solvers = {}
    for name in names:
        method, _, reuse = name.partition("+")
        solvers[name] = (method, PathSolver(method=method, reuse=reuse) if reuse else None)
    out = {"label": f"path {state} N={n}", "n": n, "labels": labels, "loadavg_start": os.getloadavg(),
           "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "strategies": {name: {"states": []} for name in names}, "reference": names[0]}
    for k, p in enumerate(states):
        order = names[k % len(names):] + names[:k % len(names)]  # rotate who goes first
        for name in order:
            method, ps = solvers[name]
            t0 = time.process_time()
            r = elastic_tensor(p, solver=ps) if ps else elastic_tensor(p, method=method)
            dt = time.process_time() - t0
            rec = ps.history[-1] if ps else {}
            out["strategies"][name]["states"].append({
                "state": k, "label": labels[k], "cpu_s": dt, "B": r.bulk_modulus, "G": r.shear_modulus,
                "method": r.solver["method"], "preconditioner": r.solver["ordering"],
                "timings_s": r.solver["timings_s"], "n_unknowns": r.solver["n_reduced"], "n_contacts": r.n_contacts,
                "zstar": r.coordination_backbone, "mechanism_shift": r.solver["mechanism_shift"],
                "reuse": {key: rec.get(key) for key in ("kind", "iterations", "setup_cpu_s", "solve_cpu_s", "failed")}
                if ps else None, "loadavg": os.getloadavg()[0]})
        print(f"  path {state} N={n} state {k}: " + ", ".join(
            f"{name} {out['strategies'][name]['states'][-1]['cpu_s']:.2f}" for name in names) + " CPU s", flush=True)
    ref = out["strategies"][names[0]]["states"]
    for name in names:
        st = out["strategies"][name]
        st["total_cpu_s"] = sum(x["cpu_s"] for x in st["states"])
        for x, x0 in zip(st["states"], ref):
            x["err_B"] = abs(x["B"] / x0["B"] - 1)
            x["err_G"] = abs(x["G"] / x0["G"] - 1)
    return out


def path_report(path_data: dict) -> list[str]:
    lines = ["", "## Reusing a factorization along a compression path", "",
             "quasistatic.pathsolve.PathSolver against independent `elastic_tensor` calls on every state of an "
             "isotropic compression (quasistatic.md.compress_isotropic; contacts and rattlers change between "
             "states), state by state and strategy by strategy interleaved.  CPU s of the whole `elastic_tensor` "
             "calls (contacts, assembly, solve).  METHOD alone: independent calls; METHOD+REUSE: a PathSolver, "
             "its saving against the independent calls of the same method.  Errors of B and G against the "
             "independent CHOLMOD results."]
    for _key, d in sorted(path_data.items()):
        strategies = d["strategies"]
        ref = strategies.get("cholmod", strategies[d["reference"]])["states"]
        fastest = min((v["total_cpu_s"], k) for k, v in strategies.items() if "+" not in k)
        lines += ["", f"### {d['label']} (load {d['loadavg_start'][0]:.1f})", "",
                  "| strategy | total CPU s | saving vs same method alone | vs fastest alone | per state: CPU s | "
                  "max err B | max err G | states |", "|---|---|---|---|---|---|---|---|"]
        for name, s in strategies.items():
            st = s["states"]
            base = strategies.get(name.split("+")[0])
            saving = f"{1 - s['total_cpu_s'] / base['total_cpu_s']:+.0%}" if "+" in name and base else ""
            kinds = ", ".join(sorted({(x.get("reuse") or {}).get("kind") or x["method"] + "/" + x["preconditioner"]
                                      for x in st}))
            per = " ".join(f"{x['cpu_s']:.2f}" for x in st)
            eb = max(abs(x["B"] / x0["B"] - 1) for x, x0 in zip(st, ref))
            eg = max(abs(x["G"] / x0["G"] - 1) for x, x0 in zip(st, ref))
            lines.append(f"| {name} | {s['total_cpu_s']:.2f} | {saving} | {1 - s['total_cpu_s'] / fastest[0]:+.0%} "
                         f"| {per} | {eb:.1e} | {eg:.1e} | {kinds} |")
        first = next(iter(strategies.values()))["states"]
        lines += ["", "states: P (Pa) " + ", ".join(x["label"] for x in first)
                  + "; unknowns " + ", ".join(str(x["n_unknowns"]) for x in first)
                  + "; contacts " + ", ".join(str(x["n_contacts"]) for x in first)
                  + "; mechanism shift at states " + (", ".join(str(x["state"]) for x in first
                                                           if x.get("mechanism_shift")) or "none") + "."]
        for name, s in strategies.items():
            if any(x.get("reuse") for x in s["states"]):
                lines.append(f"- {name}: " + "; ".join(
                    f"{x['label']}: {x['reuse']['kind']}" + (" (gave up, factorized)" if x["reuse"].get("failed") else "")
                    + (f", CG {'+'.join(map(str, x['reuse']['iterations']))}" if x["reuse"].get("iterations") else "")
                    for x in s["states"]))
    return lines


# -- driver --------------------------------------------------------------------------------
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="", help="dense benchmark packings, e.g. 1000,4000,16000")
    ap.add_argument("--jammed", default="", help="near-jamming MD states at 10 kPa, STATE:N list, e.g. D:1000,A:1000")
    ap.add_argument("--path", default="", help="compression paths STATE:N for the reuse measurement, e.g. D:1000")
    ap.add_argument("--path-strategies", default="cholmod,cholmod+symbolic,cholmod+factor,cg,cg+hierarchy",
                    help="METHOD[+REUSE] list; the first is the reference")
    ap.add_argument("--direct-max", type=int, default=16000, help="largest N factorized")
    ap.add_argument("--amd-max", type=int, default=4000, help="largest N factorized with the AMD ordering")
    ap.add_argument("--splu-max", type=int, default=4000, help="largest N for SuperLU")
    ap.add_argument("--jacobi-max", type=int, default=16000, help="largest N for block-Jacobi CG")
    ap.add_argument("--ilu-max", type=int, default=1000, help="largest N for ILU-preconditioned CG")
    ap.add_argument("--repeats", type=int, default=2, help="runs of each configuration (minimum CPU time kept)")
    ap.add_argument("--repeat-max", type=int, default=4000, help="largest N run more than once")
    ap.add_argument("--out", default=str(HERE / "results"))
    ap.add_argument("--report", action="store_true", help="only rewrite the report from the recorded runs")
    args = ap.parse_args(argv)
    import make_packings as mk

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jpath, ppath = out / "solvers.json", out / "solvers_path.json"
    data = json.loads(jpath.read_text()) if jpath.exists() else {}
    if "runs" not in data or not isinstance(data["runs"], dict):
        data = {"machine": machine(), "runs": {}}
    path_data = json.loads(ppath.read_text()) if ppath.exists() else {}
    todo = [(f"dense N={n}", lambda n=n: mk.load_or_make(n)) for n in map(int, filter(None, args.sizes.split(",")))]
    for item in filter(None, args.jammed.split(",")):
        st, n = item.split(":")
        todo.append((f"{st.upper()} 10 kPa N={n}", lambda st=st, n=n: mk.load_or_make_md(st.upper(), int(n))))
    if not args.report:
        data["machine"] = machine()
        for label, load in todo:
            print(f"{label} (load {os.getloadavg()[0]:.1f})", flush=True)
            data["runs"][label] = run_packing(load(), label, args)
            with atomic_path(jpath) as tmp:
                Path(tmp).write_text(json.dumps(data, indent=1, default=float))
        for item in filter(None, args.path.split(",")):
            st, n = item.split(":")
            d = run_path(st.upper(), int(n), args)
            path_data[d["label"]] = d
            with atomic_path(ppath) as tmp:
                Path(tmp).write_text(json.dumps(path_data, indent=1, default=float))
    if data["runs"]:
        write_report(out, data, path_data)
        plot(out, data)
    elif path_data:
        (out / "solvers.md").write_text("\n".join(["# Solvers for the moduli"] + path_report(path_data)) + "\n")
    print(f"wrote {out / 'solvers.md'}")


if __name__ == "__main__":
    main()
