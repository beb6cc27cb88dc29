"""Scaling of the analysis core: contacts → assembly → reduction + factorization → 6 solves.

For each size N and each solver configuration, a fresh Python process loads the cached
packing (benchmarks/make_packings.py) and runs, timing each stage with perf_counter and
recording its peak resident memory (VmHWM, reset before each stage through
/proc/self/clear_refs, so native allocations by CHOLMOD/SuperLU/OpenBLAS are counted):

    contacts       quasistatic.static_system(packing): the contacts, then the rattlers and the
                   backbone contacts (the rattlers were part of "reduction" before)
    assembly       StaticSystem.stiffness (quasistatic.assembly.assemble, backbone contacts)
    reduction      StaticSystem.reduction (quasistatic.reduction.reduce_dofs)
    factorization  StaticSystem.solver(method, ordering), split into "qtkq"
                   (StaticSystem.reduced_matrix = Qᵀ K Q, the symmetry test) and "factor"
                   (quasistatic.linalg.factorize, or the iterative set-up)
    solve          ReducedSolver.solve(system.xi, system.xi_scale): the 6 strain right-hand sides

Each (N, configuration) runs ``--repeats`` times (fresh process each); the minimum time of
each stage and the maximum of the peaks are reported, with the load average before each run.
A run is stopped after ``--timeout`` seconds or when it exceeds ``--mem-limit`` GB of
address space, and recorded as such.

Usage::

    python benchmarks/core_scaling.py --sizes 1000,4000 --out benchmarks/results
    python benchmarks/core_scaling.py --full --out benchmarks/results   # N = 1e3 … 1e5

Writes OUT/core_scaling.json (every run, the machine, the versions), OUT/core_scaling.md (the
table) and OUT/core_scaling.png (the plot, matplotlib).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

from _common import reset_peak, status_bytes  # noqa: E402

DEFAULT_SIZES = "1000,4000"
FULL_SIZES = "1000,4000,16000,64000,100000"
CONFIGS = ("cholmod:default", "cholmod:amd", "cholmod:metis", "cholmod:nesdis", "splu:default")
STAGES = ("contacts", "assembly", "reduction", "factorization", "solve")
AIMS = {4000: 1.0, 100000: 60.0}


# -- measurement (memory probes: _common, Linux) -----------------------------------------
def _cpu() -> float:
    """CPU time (user + system, all threads) of this process, s."""
    import resource

    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


class Stage:
    """Context manager: wall time and peak RSS of one stage."""

    def __init__(self, out: dict, name: str):
        self.out, self.name = out, name

    def __enter__(self):
        self.reset = reset_peak()
        self.rss0 = status_bytes("VmRSS")
        self.c0 = _cpu()
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        dt = time.perf_counter() - self.t0
        cpu = _cpu() - self.c0
        peak = status_bytes("VmHWM")
        self.out[self.name] = {"seconds": dt, "cpu_seconds": cpu, "peak_rss_bytes": peak, "rss_before_bytes": self.rss0,
                               "peak_increment_bytes": max(peak - self.rss0, 0), "peak_reset": self.reset}
        partial = os.environ.get("QS_BENCH_PARTIAL")
        if partial:  # stages done so far, for a run that is stopped later
            Path(partial).write_text(json.dumps(self.out))
        return False


# -- one measurement, in a fresh process ---------------------------------------------
def worker(n: int, method: str, ordering: str, path: str) -> dict:
    import numpy as np

    import quasistatic.reduction as red_mod
    from quasistatic.elasticity import isotropic_projection
    from quasistatic.io import load
    from quasistatic.static import static_system

    t0 = time.perf_counter()
    packing = load(path)
    load_s = time.perf_counter() - t0
    stages: dict = {}
    captured = {}
    real_factorize = red_mod.factorize

    def timed_factorize(a, method="auto", ordering="default"):
        t = time.perf_counter()
        f = real_factorize(a, method=method, ordering=ordering)
        captured["factor_seconds"] = time.perf_counter() - t
        captured["matrix"] = a
        return f

    real_iterative = red_mod.iterative

    def timed_iterative(a, *args, **kw):
        t = time.perf_counter()
        f = real_iterative(a, *args, **kw)
        captured["factor_seconds"] = time.perf_counter() - t  # the preconditioner's setup
        captured["matrix"] = a
        return f

    red_mod.factorize = timed_factorize  # measure factorize() inside StaticSystem.solver, unchanged
    red_mod.iterative = timed_iterative  # and the iterative setup (method cg, or auto above its threshold)
    with Stage(stages, "contacts"):
        st = static_system(packing)
        contacts = st.contacts
    with Stage(stages, "assembly"):
        system = st.stiffness
    with Stage(stages, "reduction"):
        reduction = st.reduction
    if method == "none":  # stages up to the matrix to factorize: Qᵀ K Q and its symmetric part
        with Stage(stages, "factorization"):
            ks = st.symmetric_part
            symmetric = st.is_symmetric
        red_mod.factorize = real_factorize
        stages["factorization"].update(factor_seconds=0.0, qtkq_seconds=stages["factorization"]["seconds"])
        return {"n": n, "method": method, "ordering": ordering, "load_seconds": load_s, "stages": stages,
                "n_contacts": len(contacts), "n_dof": int(system.ndof), "n_reduced": int(reduction.size),
                "nnz_K": int(system.K.nnz), "nnz_reduced_matrix": int(ks.nnz), "symmetric": bool(symmetric),
                "rattlers": int(reduction.rattlers.sum()), "two_contact_spins": int(reduction.spin_modes.size),
                "total_seconds": sum(stages[s]["seconds"] for s in stages),
                "peak_rss_bytes": max(stages[s]["peak_rss_bytes"] for s in stages), "nnz_factor": 0,
                "ordering_used": "none (not factorized)"}
    with Stage(stages, "factorization"):  # Qᵀ K Q (StaticSystem.reduced_matrix), symmetry test, factorize
        solver = st.solver(method=method, ordering=ordering)
    with Stage(stages, "solve"):
        x = solver.solve(system.xi, system.xi_scale)
    red_mod.factorize = real_factorize
    red_mod.iterative = real_iterative
    stages["factorization"]["factor_seconds"] = captured["factor_seconds"]
    stages["factorization"]["qtkq_seconds"] = stages["factorization"]["seconds"] - captured["factor_seconds"]
    c = system.affine + system.stress_coupling @ x / system.volume
    b, g = isotropic_projection(c)
    a = captured["matrix"]
    out = {
        "n": n, "method": method, "ordering": ordering, "load_seconds": load_s, "stages": stages,
        "total_seconds": sum(stages[s]["seconds"] for s in STAGES),
        "peak_rss_bytes": max(stages[s]["peak_rss_bytes"] for s in STAGES),
        "n_contacts": len(contacts), "n_dof": int(system.ndof), "n_reduced": int(reduction.size),
        "nnz_K": int(system.K.nnz), "nnz_reduced_matrix": int(a.nnz),
        "nnz_factor": int(solver.factor.nnz_factor), "symmetric": bool(solver.symmetric),
        "refinement_iterations": int(solver.iterations), "mechanism_shift": float(solver.shift),
        "rattlers": int(reduction.rattlers.sum()), "two_contact_spins": int(reduction.spin_modes.size),
        "bulk_modulus": b, "shear_modulus": g, "method_used": solver.factor.method,
        "preconditioner": solver.factor.ordering if solver.factor.method == "cg" else None,
        "cg_iterations": solver.factor.stats["iterations"] if solver.factor.method == "cg" else None,
        "cg_levels": solver.factor.stats.get("levels") if solver.factor.method == "cg" else None,
    }
    if solver.factor.method == "cg":
        out["ordering_used"] = f"cg/{solver.factor.ordering}, iterations {out['cg_iterations']}"
    elif solver.factor.method == "cholmod":
        out["ordering_used"] = _ordering_used(solver.factor, a, ordering)
        try:  # Cholesky flops = Σ_j c_j² (c_j: non-zeros of column j of L, diagonal included)
            lmat = solver.factor._solve.__self__.L()
            cnt = np.diff(lmat.tocsc().indptr).astype(float)
            out["factor_flops"] = float(np.sum(cnt**2))
        except Exception:
            out["factor_flops"] = None
    else:
        out["ordering_used"] = "MMD_AT_PLUS_A (SuperLU)" if ordering != "natural" else "natural"
    return out


def symbolic_worker(n: int, orderings: list[str], path: str) -> dict:
    """Orderings and exact factor sizes / flops of the reduced matrix, without factorizing it."""
    import scipy.sparse as sp
    import sksparse.cholmod as ch
    from symbolic import factor_size

    from quasistatic.io import load
    from quasistatic.static import static_system

    ks = sp.csc_matrix(static_system(load(path)).symmetric_part)  # the matrix the solver factorizes
    out = {"n": n, "n_reduced": int(ks.shape[0]), "nnz_reduced_matrix": int(ks.nnz), "orderings": {}}
    for o in orderings:
        t = time.perf_counter()
        f = ch.analyze(ks, ordering_method=o, mode="simplicial")  # the ordering; no supernodal structure
        ta = time.perf_counter() - t
        perm = f.P()
        t = time.perf_counter()
        size = factor_size(ks, perm)
        rec = {"analyze_seconds": ta, "count_seconds": time.perf_counter() - t, **size,
               "perm_hash": hash(perm.tobytes())}
        try:  # what the numeric path (supernodal, scikit-sparse 0.4 = 32-bit CHOLMOD) would meet first
            t = time.perf_counter()
            ch.analyze(ks, ordering_method=o, mode="supernodal")
            rec["supernodal_analyze"] = f"ok ({time.perf_counter() - t:.1f} s)"
        except Exception as exc:
            rec["supernodal_analyze"] = f"{type(exc).__name__}: {exc}"
        out["orderings"][o] = rec
    return out


def _ordering_used(factor, a, asked: str) -> str:
    """The ordering CHOLMOD actually applied: "default" tries several; compare permutations."""
    if asked != "default":
        return asked
    try:
        import sksparse.cholmod as ch

        p = factor._solve.__self__.P()
        import scipy.sparse as sp

        a = sp.csc_matrix(a)
        for name in ("amd", "metis", "nesdis", "colamd"):
            try:
                q = ch.analyze(a, ordering_method=name, mode="supernodal").P()
            except Exception:
                continue
            if q.shape == p.shape and (q == p).all():
                return f"default→{name}"
    except Exception as exc:  # 0.5 API or no P(): say so
        return f"default (not identified: {type(exc).__name__})"
    return "default (other)"


# -- the driver ----------------------------------------------------------------------
def machine_info() -> dict:
    import numpy
    import scipy

    info = {"platform": platform.platform(), "python": platform.python_version(), "numpy": numpy.__version__,
            "scipy": scipy.__version__, "cores": os.cpu_count()}
    try:
        with open("/proc/cpuinfo") as f:
            info["cpu"] = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
        with open("/proc/meminfo") as f:
            info["memory_gb"] = round(int(f.readline().split()[1]) / 1024**2, 1)
        with open("/proc/cpuinfo") as f:
            flags = next(line for line in f if line.startswith("flags")).split()
        info["simd"] = [x for x in ("avx", "avx2", "avx512f", "fma") if x in flags]
    except (OSError, StopIteration):
        pass
    try:
        from importlib.metadata import version

        info["scikit-sparse"] = version("scikit-sparse")
    except Exception:
        info["scikit-sparse"] = None
    for pkg in ("libcholmod3", "libsuitesparse-dev", "libopenblas0-pthread"):
        try:
            v = subprocess.run(["dpkg-query", "-W", "-f=${Version}", pkg], capture_output=True, text=True).stdout
            info[f"dpkg:{pkg}"] = v or None
        except OSError:
            info[f"dpkg:{pkg}"] = None
    try:
        cfg = numpy.show_config(mode="dicts")
        blas = cfg.get("Build Dependencies", {}).get("blas", {})
        info["numpy_blas"] = f"{blas.get('name')} {blas.get('version')}"
    except Exception:
        pass
    try:
        from threadpoolctl import threadpool_info

        info["threadpools"] = [{k: d.get(k) for k in ("internal_api", "version", "num_threads", "filepath")}
                               for d in threadpool_info()]
    except ImportError:
        info["threadpools"] = "threadpoolctl not installed"
    info["dense_gflops"] = _dense_rate()
    info["env_threads"] = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    return info


def _dense_rate() -> dict:
    """Measured dense rates (GFlop/s, best of 3): dgemm 3000² and Cholesky 4000² via numpy's BLAS/LAPACK."""
    import numpy as np

    rng = np.random.default_rng(0)
    a = rng.random((3000, 3000))
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        a @ a
        best = min(best, time.perf_counter() - t)
    m = rng.random((4000, 4000))
    m = m @ m.T + 4000 * np.eye(4000)
    bc = np.inf
    for _ in range(3):
        t = time.perf_counter()
        np.linalg.cholesky(m)
        bc = min(bc, time.perf_counter() - t)
    return {"dgemm_3000": 2 * 3000**3 / best / 1e9, "cholesky_4000": 4000**3 / 3 / bc / 1e9,
            "loadavg": os.getloadavg()[0]}


def run_one(n, config, path, timeout, mem_limit_gb):
    method, ordering = config.split(":")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(n), method, ordering, str(path)]

    def limit():
        import resource

        lim = int(mem_limit_gb * 1024**3)
        resource.setrlimit(resource.RLIMIT_AS, (lim, lim))

    load = os.getloadavg()
    t0 = time.perf_counter()
    import tempfile

    partial = Path(tempfile.mkstemp(prefix="qs_partial_", suffix=".json")[1])
    env = {**os.environ, "QS_BENCH_PARTIAL": str(partial)}
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, preexec_fn=limit, env=env)
    except subprocess.TimeoutExpired:
        done = json.loads(partial.read_text() or "{}") if partial.exists() else {}
        partial.unlink(missing_ok=True)
        return {"n": n, "method": method, "ordering": ordering, "status": f"stopped after {timeout:.0f} s",
                "loadavg_before": load, "loadavg_after": os.getloadavg(), "stages_done": done}
    partial.unlink(missing_ok=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        tail = (r.stderr or "").strip().splitlines()[-3:]
        status = "out of memory" if any("MemoryError" in x or "out of memory" in x.lower() for x in tail) else "failed"
        return {"n": n, "method": method, "ordering": ordering, "status": f"{status} (limit {mem_limit_gb} GB)"
                if status == "out of memory" else status, "error": tail, "loadavg_before": load, "wall_seconds": wall}
    res = json.loads(r.stdout.strip().splitlines()[-1])
    res.update(status="ok", loadavg_before=load, loadavg_after=os.getloadavg(), wall_seconds=wall)
    return res


def summarise(runs: list[dict]) -> list[dict]:
    """Minimum time per stage and maximum peak over the repeats of each (N, config)."""
    out = []
    keys = sorted({(r["n"], r["method"], r["ordering"]) for r in runs}, key=lambda k: (k[0], k[1] != "cholmod", k[2]))
    for n, method, ordering in keys:
        rs = [r for r in runs if (r["n"], r["method"], r["ordering"]) == (n, method, ordering)]
        ok = [r for r in rs if r["status"] == "ok"]
        row = {"n": n, "method": method, "ordering": ordering, "repeats": len(rs), "ok": len(ok),
               "loadavg_1min": [round(r["loadavg_before"][0], 2) for r in rs]}
        if not ok:
            row["status"] = rs[0]["status"]
            out.append(row)
            continue
        row["status"] = "ok"
        for s in STAGES:
            if s not in ok[0]["stages"]:
                row[f"{s}_s"] = row[f"{s}_cpu_s"] = row[f"{s}_peak_gb"] = None
                continue
            row[f"{s}_s"] = min(r["stages"][s]["seconds"] for r in ok)
            row[f"{s}_cpu_s"] = min(r["stages"][s]["cpu_seconds"] for r in ok)
            row[f"{s}_peak_gb"] = max(r["stages"][s]["peak_rss_bytes"] for r in ok) / 1024**3
        row["factor_s"] = min(r["stages"]["factorization"]["factor_seconds"] for r in ok)
        row["qtkq_s"] = min(r["stages"]["factorization"]["qtkq_seconds"] for r in ok)
        row["total_s"] = min(r["total_seconds"] for r in ok)
        row["total_cpu_s"] = min(sum(r["stages"][s]["cpu_seconds"] for s in r["stages"]) for r in ok)
        row["factor_flops"] = ok[0].get("factor_flops")
        row["total_spread"] = max(r["total_seconds"] for r in ok) / row["total_s"] - 1.0
        row["peak_gb"] = max(r["peak_rss_bytes"] for r in ok) / 1024**3
        for k in ("n_contacts", "n_dof", "n_reduced", "nnz_K", "nnz_reduced_matrix", "nnz_factor", "ordering_used",
                  "rattlers", "two_contact_spins", "refinement_iterations", "symmetric", "bulk_modulus",
                  "shear_modulus", "method_used", "cg_iterations", "cg_levels"):
            row[k] = ok[0].get(k)
        out.append(row)
    return out


def fit_exponents(rows: list[dict], config="cholmod:default") -> dict:
    """Least-squares exponents a of t ∝ N^a, on wall and on CPU time.

    contacts, assembly, reduction and Qᵀ K Q do not depend on the solver: at each N the minimum
    over all configurations is used (this includes the sizes run without factorization);
    factorize, solve and total use ``config`` only.
    """
    import numpy as np

    method, ordering = config.split(":")
    fits = {}
    ok = [r for r in rows if r["status"] == "ok"]
    for s in (*STAGES, "factor", "qtkq", "total"):
        for kind, suffix in (("wall", "_s"), ("cpu", "_cpu_s")):
            key = f"{s}{suffix}" if not (s in ("factor", "qtkq") and kind == "cpu") else None
            if key is None:
                continue
            pts = {}
            for r in ok:
                if s in ("factorization", "factor", "solve", "total") and (r["method"], r["ordering"]) != (method, ordering):
                    continue
                v = r.get(key)
                if v is None or v <= 0:
                    continue
                pts[r["n"]] = min(v, pts.get(r["n"], np.inf))
            if len(pts) < 2:
                continue
            n = np.array(sorted(pts), float)
            t = np.array([pts[k] for k in sorted(pts)])
            slope, icept = np.polyfit(np.log(n), np.log(t), 1)
            f = fits.setdefault(s, {})
            f[kind] = {"exponent": float(slope), "prefactor_s": float(np.exp(icept)), "sizes": n.astype(int).tolist()}
            if len(n) >= 3:
                f[kind]["exponent_largest3"] = float(np.polyfit(np.log(n[-3:]), np.log(t[-3:]), 1)[0])
    for f in fits.values():  # the wall-time fit is also kept at the top level
        if "wall" in f:
            f.update({k: v for k, v in f["wall"].items()})
    sel = sorted((r for r in ok if (r["method"], r["ordering"]) == (method, ordering)), key=lambda r: r["n"])
    if len(sel) >= 2:
        n = np.array([r["n"] for r in sel], float)
        nnz = np.array([r["nnz_factor"] for r in sel], float)
        fits["nnz_factor"] = {"exponent": float(np.polyfit(np.log(n), np.log(nnz), 1)[0])}
    return fits


def _fmt(x, d=3):
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{d}g}" if abs(x) < 1e4 else f"{x:.3g}"
    return str(x)


#: the toolkit's default (method="auto": CHOLMOD or AMG-CG by size, quasistatic.reduction)
DEFAULT_CONFIG = "auto:default"


def write_markdown(path: Path, rows, fits, info, packings, args):
    lines = ["# Core scaling: contacts → assembly → reduction + factorization → 6 solves", ""]
    lines += [f"Generated by `benchmarks/core_scaling.py {' '.join(args)}` "
              f"on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.", ""]
    lines += ["## Machine and versions", ""]
    for k in ("cpu", "cores", "memory_gb", "simd", "platform", "python", "numpy", "scipy", "scikit-sparse",
              "dpkg:libcholmod3", "dpkg:libsuitesparse-dev", "dpkg:libopenblas0-pthread", "numpy_blas"):
        lines.append(f"- {k}: {info.get(k)}")
    tp = info.get("threadpools")
    if isinstance(tp, list):
        for d in tp:
            lines.append(f"- threadpool: {d.get('internal_api')} {d.get('version')}, "
                         f"{d.get('num_threads')} threads ({d.get('filepath')})")
    lines += ["", "## Packings", "",
              "| N | recipe | Φ | z | rattlers | P (Pa) | max \\|ΣF\\|/⟨F_N⟩ | made in (s) |",
              "|---|---|---|---|---|---|---|---|"]
    for n, meta in packings.items():
        rel = meta.get("relaxation", {})
        lines.append(f"| {n} | {' '.join(map(str, meta.get('recipe', ['direct'])))} | {_fmt(rel.get('packing_fraction'), 4)} | "
                     f"{_fmt(2 * rel.get('n_contacts', 0) / int(n), 4)} | {_fmt(rel.get('rattler_fraction'), 2)} | "
                     f"{_fmt(rel.get('pressure_pa'), 3)} | {_fmt(rel.get('force_residual'), 2)} | "
                     f"{_fmt(rel.get('total_seconds'), 3)} |")
    lines += ["", "## Stage times (s, minimum over repeats) and peak resident memory (GB)", "",
              "| N | solver | ordering used | contacts | assembly | reduction | Qᵀ K Q | factorize | 6 solves | total | "
              "peak RSS | nnz(L) | n_red | load (1 min) |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        name = f"{r['method']}:{r['ordering']}"
        if r["status"] != "ok":
            lines.append(f"| {r['n']} | {name} | – | {r['status']} |||||||||| {r['loadavg_1min']} |")
            continue
        f3 = lambda x: "–" if x is None else f"{x:.3f}"  # noqa: E731
        lines.append(
            f"| {r['n']} | {name} | {r['ordering_used']} | {f3(r['contacts_s'])} | {f3(r['assembly_s'])} | "
            f"{f3(r['reduction_s'])} | {f3(r['qtkq_s'])} | {f3(r['factor_s']) if r['method'] != 'none' else '–'} | "
            f"{f3(r['solve_s'])} | **{r['total_s']:.2f}** | "
            f"{r['peak_gb']:.2f} | {r['nnz_factor'] or 0:.3e} | {r['n_reduced']} | {r['loadavg_1min']} |")
    lines += ["", "CPU time of each stage (s, user + system over all threads, minimum over repeats). Under the "
              "load of this machine the wall times above are inflated by waiting for a core; on an idle machine a "
              "single-threaded stage takes about its CPU time and the factorization (2 BLAS threads) between half "
              "of it and all of it.", "",
              "| N | solver | contacts | assembly | reduction | factorization | 6 solves | total CPU | factor GFlop | "
              "GFlop per CPU s |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["status"] != "ok":
            continue
        fl = r.get("factor_flops")
        rate = fl / r["factorization_cpu_s"] / 1e9 if fl and r.get("factorization_cpu_s") else None
        lines.append(f"| {r['n']} | {r['method']}:{r['ordering']} | " + " | ".join(
            "–" if r.get(f"{s}_cpu_s") is None else f"{r[f'{s}_cpu_s']:.3f}" for s in STAGES)
            + f" | **{r['total_cpu_s']:.2f}** | {_fmt(fl / 1e9 if fl else None)} | {_fmt(rate)} |")
    sym_path = path.parent / "core_symbolic.json"
    if sym_path.exists():
        sym = json.loads(sym_path.read_text())
        rate = None
        done = [r for r in rows if r["status"] == "ok" and r.get("factor_flops") and r["method"] == "cholmod"
                and r["ordering"] == "default"]
        if done:
            big = max(done, key=lambda r: r["n"])
            rate = big["factor_flops"] / big["factorization_cpu_s"]
            rate_n = big["n"]
        lines += ["", "## Symbolic analysis: exact factor size and work for every size (no numeric factorization)", "",
                  "From the CHOLMOD ordering of the reduced matrix and the column counts of its factor "
                  "(benchmarks/symbolic.py).  The supernodal factor CHOLMOD stores holds ~5 % explicit zeros more "
                  "than nnz(L) here.  Memory of the numeric factor ≈ 12 bytes × its stored entries."
                  + (f"  Projected factorization CPU time = flops / {rate / 1e9:.2f} GFlop per CPU s (the rate "
                     f"measured for cholmod:default at N = {rate_n}): a projection, not a measurement." if rate else ""), "",
                  "| N | n_red | nnz(K_red) | ordering | analyze (s) | nnz(L) | GFlop | L memory (GB) | "
                  "projected factor CPU s | supernodal analysis (32-bit CHOLMOD) |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for n, d in sorted(sym.items(), key=lambda kv: int(kv[0])):
            for o, v in d["orderings"].items():
                name = o + (f" (= {d['default_is']})" if o == "default" else "")
                proj = _fmt(v["flops"] / rate) if rate else "–"
                sup = v.get("supernodal_analyze", "–")
                sup = sup.split(":")[0] if "Error" in v.get("supernodal_analyze", "") else sup
                lines.append(f"| {n} | {d['n_reduced']} | {d['nnz_reduced_matrix']:.3e} | {name} | "
                             f"{v['analyze_seconds']:.2f} | {v['nnz_factor_exact']:.3e} | {v['flops'] / 1e9:.4g} | "
                             f"{12 * 1.05 * v['nnz_factor_exact'] / 1e9:.3g} | {proj} | "
                             f"{sup} |")
    lines += ["", "Peak RSS per stage (GB, whole process, reset before each stage):", "",
              "| N | solver | contacts | assembly | reduction | factorization | solve |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["status"] == "ok":
            lines.append(f"| {r['n']} | {r['method']}:{r['ordering']} | " + " | ".join(
                "–" if r[f"{s}_peak_gb"] is None else f"{r[f'{s}_peak_gb']:.2f}" for s in STAGES) + " |")
    if fits:
        lines += ["", "## Fitted exponents: time ∝ N^a (least squares on log–log)", "",
                  "contacts, assembly, reduction, Qᵀ K Q: all sizes measured (minimum over configurations); "
                  "factorize, 6 solves, total: cholmod:default, the sizes it ran.", "",
                  "| stage | sizes | a (wall) | a (CPU) | a (CPU, largest 3) |", "|---|---|---|---|---|"]
        for s, f in fits.items():
            if s == "nnz_factor":
                lines.append(f"| nnz(L) | – | {f['exponent']:.2f} | | |")
                continue
            w, c = f.get("wall", {}), f.get("cpu", {})
            lines.append(f"| {s} | {w.get('sizes')} | {_fmt(w.get('exponent'))} | {_fmt(c.get('exponent'))} | "
                         f"{_fmt(c.get('exponent_largest3'))} |")
    fits_default = fit_exponents(rows, DEFAULT_CONFIG)
    if any(k in fits_default for k in ("factorization", "solve", "total")):
        lines += ["", f"Exponents of the default `method=\"auto\"` ({DEFAULT_CONFIG}: CHOLMOD up to "
                  "quasistatic.reduction.AMG_ABOVE reduced unknowns, AMG-preconditioned CG above), the sizes it ran:", "",
                  "| stage | sizes | a (wall) | a (CPU) | a (CPU, largest 3) |", "|---|---|---|---|---|"]
        for st in ("factorization", "solve", "total"):
            f = fits_default.get(st)
            if f:
                w, c = f.get("wall", {}), f.get("cpu", {})
                lines.append(f"| {st} | {w.get('sizes')} | {_fmt(w.get('exponent'))} | {_fmt(c.get('exponent'))} | "
                             f"{_fmt(c.get('exponent_largest3'))} |")
    lines += ["", "## Aims", ""]
    default_m, default_o = DEFAULT_CONFIG.split(":")
    for n, aim in AIMS.items():
        r = next((r for r in rows if r["n"] == n and r["method"] == default_m and r["ordering"] == default_o
                  and r["status"] == "ok"), None) or next(
            (r for r in rows if r["n"] == n and r["method"] == "cholmod" and r["ordering"] == "default"
             and r["status"] == "ok"), None)
        if not r:
            lines.append(f"- N = {n}: not factorized here (aim {aim} s): see the symbolic analysis above.")
        if r:
            best = min((x for x in rows if x["n"] == n and x["status"] == "ok" and x["method"] != "none"),
                       key=lambda x: x["total_s"])
            lines.append(f"- N = {n}: {r['total_s']:.2f} s wall, {r['total_cpu_s']:.2f} s CPU with {r['method']}:{r['ordering']} "
                         f"({r.get('ordering_used')}; aim {aim} s of CPU: "
                         f"{'met' if r['total_cpu_s'] < aim else 'NOT met'}); fastest {best['method']}:{best['ordering']} "
                         f"{best['total_s']:.2f} s wall, {best['total_cpu_s']:.2f} s CPU.")
    path.write_text("\n".join(lines) + "\n")


def plot(path: Path, rows, fits):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 5.2))
    ok = [r for r in rows if r["status"] == "ok"]
    for s, label, mk in (("contacts", "contacts", "o"), ("assembly", "assembly", "s"), ("reduction", "reduction", "^"),
                         ("factorization", "QᵀKQ + factorize (CHOLMOD default)", "D"), ("solve", "6 solves", "x"),
                         ("total", "total", "*")):
        pts = {}
        for r in ok:
            if s in ("factorization", "solve", "total") and (r["method"], r["ordering"]) != ("cholmod", "default"):
                continue
            v = r.get(f"{s}_cpu_s")
            if v:
                pts[r["n"]] = min(v, pts.get(r["n"], np.inf))
        if not pts:
            continue
        n = sorted(pts)
        a = fits.get(s, {}).get("cpu", {}).get("exponent")
        ax1.loglog(n, [pts[k] for k in n], marker=mk, lw=2.2 if s == "total" else 1.2,
                   label=label + (f"  (N^{a:.2f})" if a is not None else ""))
    auto = sorted((r for r in ok if f"{r['method']}:{r['ordering']}" == DEFAULT_CONFIG), key=lambda r: r["n"])
    if auto:
        a = fit_exponents(rows, DEFAULT_CONFIG).get("total", {}).get("cpu", {}).get("exponent")
        ax1.loglog([r["n"] for r in auto], [r["total_cpu_s"] for r in auto], "k-", marker="P", lw=2.4,
                   label="total, default method=auto (CHOLMOD / AMG-CG)" + (f"  (N^{a:.2f})" if a is not None else ""))
    wall = sorted((r for r in ok if (r["method"], r["ordering"]) == ("cholmod", "default")), key=lambda r: r["n"])
    if wall:
        ax1.loglog([r["n"] for r in wall], [r["total_s"] for r in wall], "k--", marker="*", mfc="none",
                   label="total, wall (loaded machine)")
    for nn, aim in AIMS.items():
        ax1.plot([nn], [aim], marker="_", ms=20, mew=2.5, color="crimson")
    ax1.plot([], [], marker="_", ls="", color="crimson", ms=12, mew=2.5, label="aims: 1 s at 4000, 60 s at 1e5")
    ax1.set_xlabel("N (grains)")
    ax1.set_ylabel("CPU time (s, all threads), minimum of repeats")
    ax1.set_title("Stages of the core (frictional random packings)")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend(fontsize=7.5, loc="upper left")
    colors = {}
    for cfg, mk in (("cholmod:default", "*"), ("cholmod:amd", "o"), ("cholmod:metis", "s"), ("cholmod:nesdis", "^"),
                    ("splu:default", "x")):
        m, o = cfg.split(":")
        rs = sorted((r for r in ok if r["method"] == m and r["ordering"] == o), key=lambda r: r["n"])
        if rs:
            line, = ax2.loglog([r["n"] for r in rs], [r["factorization_cpu_s"] for r in rs], marker=mk,
                               label=f"{cfg}: QᵀKQ + factorize, measured")
            colors[o if m == "cholmod" else None] = line.get_color()
    sym_path = path.parent / "core_symbolic.json"
    done = [r for r in ok if r.get("factor_flops") and (r["method"], r["ordering"]) == ("cholmod", "default")]
    if sym_path.exists() and done:
        big = max(done, key=lambda r: r["n"])
        rate = big["factor_flops"] / big["factorization_cpu_s"]
        sym = json.loads(sym_path.read_text())
        for o in ("amd", "nesdis", "default"):
            n = sorted(int(k) for k in sym)
            ax2.loglog(n, [sym[str(k)]["orderings"][o]["flops"] / rate for k in n], ls=":", marker="o", mfc="none",
                       color=colors.get(o), label=f"{o}: flops / ({rate / 1e9:.1f} GFlop per CPU s), projected")
    ax2.set_xlabel("N (grains)")
    ax2.set_ylabel("CPU time (s)")
    ax2.set_title("Factorization by solver and ordering")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(fontsize=7.5, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_results(out: Path, tag: str, runs: list[dict], info: dict, packings: dict, argv) -> tuple[list, dict]:
    """Summarise the runs and fit the exponents; write OUT/TAG.json (machine, packings, summary,
    fits, every run) and OUT/TAG.md.  Returns (summary rows, fits) for the plot."""
    rows = summarise(runs)
    fits = fit_exponents(rows)
    (out / f"{tag}.json").write_text(json.dumps(
        {"machine": info, "argv": argv, "packings": {str(k): v for k, v in sorted(packings.items())},
         "summary": rows, "fits": fits, "runs": runs}, indent=1, default=str))
    write_markdown(out / f"{tag}.md", rows, fits, info, packings, argv)
    return rows, fits


def symbolic_driver(args, sizes, out, cache, mk):
    path_out = out / "core_symbolic.json"
    res = json.loads(path_out.read_text()) if path_out.exists() and not args.fresh else {}
    for n in sizes:
        tiled = True if args.tiled else None
        p = mk.load_or_make(n, cache=cache, tiled=tiled)
        path = mk.cache_path(n, 1, cache, tiled)
        cmd = [sys.executable, str(Path(__file__).resolve()), "--symbolic-worker", str(n),
               "default,amd,metis,nesdis", str(path)]
        load = os.getloadavg()[0]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode:
            print(r.stderr[-2000:])
            continue
        d = json.loads(r.stdout.strip().splitlines()[-1])
        d["loadavg_before"] = load
        d["recipe"] = p.metadata.get("recipe")
        hashes = {o: v["perm_hash"] for o, v in d["orderings"].items()}
        d["default_is"] = next((o for o in ("amd", "metis", "nesdis") if hashes[o] == hashes["default"]), "other")
        res[str(n)] = d
        print(f"N={n}: " + ", ".join(f"{o}: nnz(L) {v['nnz_factor_exact']:.3e}, {v['flops']:.3e} flops, "
                                     f"analyze {v['analyze_seconds']:.1f} s" for o, v in d["orderings"].items())
              + f"; default = {d['default_is']}", flush=True)
        path_out.write_text(json.dumps(res, indent=1))
    return res


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--worker":
        n, method, ordering, path = argv[1:5]
        print(json.dumps(worker(int(n), method, ordering, path)))
        return
    if argv and argv[0] == "--symbolic-worker":
        n, orderings, path = argv[1:4]
        print(json.dumps(symbolic_worker(int(n), orderings.split(","), path)))
        return
    ap = argparse.ArgumentParser(description="Scaling of the analysis core (see module docstring).")
    ap.add_argument("--sizes", default=DEFAULT_SIZES, help=f"comma-separated N (default {DEFAULT_SIZES})")
    ap.add_argument("--full", action="store_true", help=f"all sizes of the issue: {FULL_SIZES}")
    ap.add_argument("--configs", default=",".join(CONFIGS), help="method:ordering list")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds before a run is stopped")
    ap.add_argument("--mem-limit", type=float, default=12.0, help="GB of address space per run")
    ap.add_argument("--out", default=str(HERE / "results"))
    ap.add_argument("--cache", default=None, help="packing cache (default benchmarks/.cache)")
    ap.add_argument("--tiled", action="store_true", help="use the tiled packings for every size (control)")
    ap.add_argument("--tag", default="core_scaling", help="output file stem")
    ap.add_argument("--symbolic", action="store_true",
                    help="only the symbolic analysis: ordering time, exact nnz(L) and flops for each ordering "
                         "(cheap; for sizes whose factorization does not fit the time or memory)")
    ap.add_argument("--report", action="store_true",
                    help="run nothing: rewrite OUT/TAG.json, .md, .png from the runs recorded in OUT/TAG_runs.jsonl")
    ap.add_argument("--fresh", action="store_true",
                    help="forget the runs recorded in OUT/TAG_runs.jsonl (by default new runs are added to them)")
    ap.add_argument("--skip-splu-above", type=int, default=None,
                    help="do not run splu above this N (e.g. after it was stopped at a smaller N)")
    args = ap.parse_args(argv)
    import make_packings as mk

    cache = Path(args.cache) if args.cache else mk.DEFAULT_CACHE
    sizes = [int(float(s)) for s in (FULL_SIZES if args.full else args.sizes).split(",")]
    configs = args.configs.split(",")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    info = {} if args.report else machine_info()
    log_path = out / f"{args.tag}_runs.jsonl"
    if args.fresh and log_path.exists():
        log_path.unlink()
    runs = [json.loads(x) for x in log_path.read_text().splitlines()] if log_path.exists() else []
    old = json.loads((out / f"{args.tag}.json").read_text()) if (out / f"{args.tag}.json").exists() and runs else {}
    packings = {int(k): v for k, v in old.get("packings", {}).items()}
    splu_stopped_at = None
    if args.symbolic:
        return symbolic_driver(args, sizes, out, cache, mk)
    if args.report:
        info = old.get("machine", info)
        sizes = []
        from quasistatic.io import load as _load

        for n in sorted({r["n"] for r in runs}):  # packing metadata from the cached files, where present
            path = mk.cache_path(n, 1, cache, True if args.tiled else None)
            if path.exists():
                packings[n] = _load(path).metadata
        rows, fits = write_results(out, args.tag, runs, info, packings, argv)
        plot(out / f"{args.tag}.png", rows, fits)
    for n in sizes:
        tiled = True if args.tiled else None
        p = mk.load_or_make(n, cache=cache, tiled=tiled)
        path = mk.cache_path(n, 1, cache, tiled)
        packings[n] = p.metadata
        for cfg in configs:
            if cfg.startswith("splu") and (splu_stopped_at is not None or
                                           (args.skip_splu_above is not None and n > args.skip_splu_above)):
                r = {"n": n, "method": "splu", "ordering": cfg.split(":")[1], "loadavg_before": os.getloadavg(),
                     "status": f"not run (stopped at N = {splu_stopped_at or args.skip_splu_above})"}
                runs.append(r)
                with open(log_path, "a") as f:
                    f.write(json.dumps(r, default=str) + "\n")
                continue
            for rep in range(args.repeats):
                r = run_one(n, cfg, path, args.timeout, args.mem_limit)
                r["repeat"] = rep
                r["argv"] = argv
                runs.append(r)
                with open(log_path, "a") as f:
                    f.write(json.dumps(r, default=str) + "\n")
                msg = (f"{r['total_seconds']:.3f} s, peak {r['peak_rss_bytes'] / 1e9:.2f} GB, "
                       f"nnz(L) {r['nnz_factor']:.3e}, {r['ordering_used']}"
                       if r["status"] == "ok" else r["status"])
                print(f"N={n} {cfg} #{rep}: {msg} (load {r['loadavg_before'][0]:.2f})", flush=True)
                if r["status"] != "ok":
                    if cfg.startswith("splu"):
                        splu_stopped_at = n
                    break
        rows, fits = write_results(out, args.tag, runs, info, packings, argv)
        if any(r["status"] == "ok" for r in rows):
            plot(out / f"{args.tag}.png", rows, fits)
    print(f"wrote {out / args.tag}.json, .md, .png")


if __name__ == "__main__":
    main()
