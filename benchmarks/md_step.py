"""µs per particle-step of the MD step, side by side with LAMMPS, one core; where the time goes.

Usage: NUMBA_NUM_THREADS=1 python benchmarks/md_step.py [--n 4000] [--pressure 3e7] [--steps 5000]
           [--repeats 5] [--styles hertz-history,granular] [--before DIR] [--no-lammps]

1. The system: a dense frictional Hertz–Mindlin packing (:func:`dense_packing`: recipe D at
   1 MPa, then isotropic compression to 1e7 Pa and ``--pressure``, default 3e7 Pa: Φ ≈ 0.61,
   z ≈ 5.6, μ = 0.3, springs loaded), cached in benchmarks/.cache (``QS_BENCH_CACHE``).
   Dynamics (``md_lammps.system``): step 0.04 τ_c at that pressure, skin 0.15 ⟨d⟩, random
   velocities of 1 % of ⟨d⟩/τ_i, damping ζ = 0.98, one thread.
2. Repeats, alternating, each in a fresh process: our engine with a fixed cell (what LAMMPS
   ``fix nve/sphere`` does) and with isotropic pressure control (the protocols' hot loop),
   optionally an older source tree of quasistatic (``--before DIR``, same script), and
   LAMMPS (``md_lammps.run_lammps``, ``--styles``).  CPU time of the timed steps only
   (setup and 200 warm-up steps excluded); minimum and median over the repeats.
3. Profile of our step (this process): each stage timed alone on the live state, minimum
   over many calls: kick, drift + list check, the pair loop split into its contact-law
   stage (SIMD) and its gather/scatter stages, rebuilds and checks per step.
4. The hardware bound: STREAM-like triad bandwidth (one thread) of the cache levels and
   DRAM, the bytes a step must move, and the factor between the measured step and that bound.
Writes benchmarks/results/md_step.json and md_step.md (machine, versions, load averages).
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

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
CACHE = Path(os.environ.get("QS_BENCH_CACHE", HERE / ".cache"))
WARMUP = 200


# ------------------------------------------------------------------------ the system
def dense_packing(n: int, pressure: float = 3e7, seed: int = 0, cache: Path = CACHE, log=print):
    """Recipe D (μ = 0.3) at 1 MPa, compressed to 1e7 Pa and ``pressure``; cached."""
    from quasistatic import io
    from quasistatic.md import compress_isotropic, prepare_state

    path = Path(cache) / f"md_dense_N{n}_P{pressure:.0e}_seed{seed}.h5"
    if path.exists():
        return io.load(path)
    t = time.process_time()
    log(f"preparing the dense packing N = {n} (recipe D at 1 MPa, compression to 1e7 and {pressure:.3g} Pa) ...")
    pack = prepare_state("D", n=n, pressure=1e6, seed=seed, progress=False)
    pack = compress_isotropic(pack, sorted({1e7, pressure}), progress=False)[-1]
    path.parent.mkdir(parents=True, exist_ok=True)
    io.save(path, pack)
    log(f"  done in {time.process_time() - t:.0f} CPU s -> {path}")
    return pack


def engine_for(pack, pressure: float, control: bool):
    """Our engine on ``pack`` with the benchmark dynamics (md_lammps.system), warmed up."""
    import md_lammps

    from quasistatic.md import Engine

    probe = Engine.from_packing(pack)
    sysd = md_lammps.system(probe, pressure)
    eng = Engine.from_packing(pack, zeta=sysd["zeta"], skin=sysd["skin"])
    eng.set_dt(sysd["dt"])
    if control:
        eng.set_pressure_control(pressure, sysd["inertial_time"], 1e-3 / sysd["inertial_time"])
    eng.v[:] = sysd["velocities"][eng.order]  # engine slots hold grains order[slot]
    eng.run(WARMUP)
    return eng, sysd


def time_engine(pack, pressure: float, control: bool, steps: int) -> dict:
    """CPU µs per particle-step of ``steps`` steps after the warm-up, and what they did."""
    eng, _ = engine_for(pack, pressure, control)
    nb = eng.n_rebuilds
    c = time.process_time()
    eng.run(steps)
    cpu = time.process_time() - c
    return {"us": cpu / (eng.n * steps) * 1e6, "rebuilds": eng.n_rebuilds - nb, "n": eng.n,
            "pairs_per_grain": eng.npair / eng.n, "contacts_per_grain": float(eng.contact_mask().sum()) / eng.n}


def worker(argv) -> int:
    """``md_step.py --worker PACK PRESSURE STEPS MODE``: one timing, JSON on stdout."""
    from quasistatic import io

    path, pressure, steps, mode = argv[0], float(argv[1]), int(argv[2]), argv[3]
    rec = time_engine(io.load(path), pressure, mode == "pressure", steps)
    import quasistatic

    rec["source"] = str(Path(quasistatic.__file__).resolve().parent)
    print(json.dumps(rec))
    return 0


def run_worker(path, pressure, steps, mode, source=None) -> dict:
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    if source:
        env["PYTHONPATH"] = str(source) + os.pathsep + env.get("PYTHONPATH", "")
    res = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", str(path), repr(pressure),
                          str(steps), mode], capture_output=True, text=True, env=env, cwd=str(HERE))
    if res.returncode:
        raise RuntimeError(f"md_step worker failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------------ profile
def _min_cpu(fn, reps: int, restore=None) -> float:
    best = float("inf")
    for _ in range(reps):
        if restore is not None:
            restore()
        c = time.process_time()
        fn()
        best = min(best, time.process_time() - c)
    return best


def profile(pack, pressure: float, reps: int = 200) -> dict:
    """Each stage of our step timed alone on the live state (minimum CPU over ``reps``
    timings of 20 calls each), µs per particle-step; ``step`` the whole step the same way."""
    from numba import njit

    from quasistatic.md import forces, integrate, layout

    eng, _ = engine_for(pack, pressure, True)
    e = eng
    n = e.n
    saved = {k: getattr(e, k).copy() for k in ("s", "v", "w", "F", "T", "ft", "nold", "hold", "H", "Hinv", "L", "out")}

    def restore():
        for k, a in saved.items():
            np.copyto(getattr(e, k), a)

    blk, idx, acc = forces.scratch()
    F, T = np.zeros_like(e.F), np.zeros_like(e.T)
    law = int(e.ipar[layout.I_LAW])
    c1, c2, c3, mu, zeta = (float(e.par[k]) for k in (layout.P_C1, layout.P_C2, layout.P_C3, layout.P_MU,
                                                      layout.P_ZETA))
    dt = float(e.dt)

    inner = 20  # calls per timing inside one jitted loop: no dispatch overhead in the figure

    @njit
    def pairs(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair, F, T, cnt, out, blk, idx, acc):
        for _ in range(inner):
            forces.pair_forces(s, v, w, rad, mass, H, L, pi, pj, pk, ft, nold, hold, npair, law, c1, c2, c3, mu,
                               zeta, dt, 1, 0, F, T, cnt, out, blk, idx, acc)

    @njit
    def kicks(v, w, F, T, mass, inertia, invm, invi, out):
        for _ in range(inner):
            integrate.kick(v, w, F, T, mass, inertia, invm, invi, dt, out)

    @njit
    def drifts(s, v, H, Hinv, sref):
        for _ in range(inner):
            integrate.drift(s, v, H, Hinv, sref, dt)

    @njit
    def law_only(blk, m, acc, reps):
        for _ in range(reps):
            forces.contact_block(blk, m, law, c1, c2, c3, mu, 2.0 * zeta, dt, 1, acc)

    def pair_call():
        pairs(e.s, e.v, e.w, e.radii, e.mass, e.H, e.L, e.pi, e.pj, e.pk, e.ft, e.nold, e.hold, e.npair, F, T, e.cnt,
              e.out, blk, idx, acc)

    # the state drifts a little over the repeated calls (springs grow, grains move by
    # 20 v dt): no branch of these loops depends on it (the contact law is branch-free)
    invm, invi = 1.0 / e.mass, 1.0 / e.inertia
    per = 1e6 / (inner * n)
    r = {}
    r["pair_loop"] = _min_cpu(pair_call, reps, restore) * per
    r["kick"] = _min_cpu(lambda: kicks(e.v, e.w, F, T, e.mass, e.inertia, invm, invi, e.out), reps, restore) * per
    r["drift_and_list_check"] = _min_cpu(lambda: drifts(e.s, e.v, e.H, e.Hinv, e.sref), reps, restore) * per
    # the contact law alone: a block filled with the first BLOCK contacts, evaluated repeatedly
    contact = e.contact_mask()
    nc = int(contact.sum())
    ci = np.flatnonzero(contact)[:layout.BLOCK]
    m = len(ci)
    i, j, k = e.pi[ci], e.pj[ci], e.pk[ci]
    l = (e.s[j] - e.s[i] + k) @ e.H.T
    rows = {layout.B_LX: l[:, 0], layout.B_LY: l[:, 1], layout.B_LZ: l[:, 2], layout.B_D2: np.sum(l * l, 1),
            layout.B_RI: e.radii[i], layout.B_RJ: e.radii[j], layout.B_MI: e.mass[i], layout.B_MJ: e.mass[j],
            layout.B_WIX: e.w[i, 0], layout.B_WIY: e.w[i, 1], layout.B_WIZ: e.w[i, 2], layout.B_WJX: e.w[j, 0],
            layout.B_WJY: e.w[j, 1], layout.B_WJZ: e.w[j, 2], layout.B_TX: e.ft[ci, 0], layout.B_TY: e.ft[ci, 1],
            layout.B_TZ: e.ft[ci, 2], layout.B_QX: e.nold[ci, 0], layout.B_QY: e.nold[ci, 1],
            layout.B_QZ: e.nold[ci, 2], layout.B_HP: e.hold[ci]}
    dv = e.v[j] - e.v[i] + l @ e.L.T
    rows.update({layout.B_DVX: dv[:, 0], layout.B_DVY: dv[:, 1], layout.B_DVZ: dv[:, 2]})
    blk0 = np.zeros_like(blk)
    for row, vals in rows.items():
        blk0[row * layout.BLOCK:row * layout.BLOCK + m] = vals
    law_only(blk0.copy(), m, acc, 1)
    t_law = _min_cpu(lambda: law_only(blk0.copy(), m, acc, 100 * inner), max(10, reps // 10)) / (100 * inner * m)
    r["pair_loop_contact_law"] = t_law * nc / n * 1e6
    r["pair_loop_gather_scatter"] = r["pair_loop"] - r["pair_loop_contact_law"]
    restore()
    # rebuilds and checks, amortised: a rebuild every `every` steps (measured), a check every 200
    nb, st = e.n_rebuilds, e.step
    steps = 2000
    c = time.process_time()
    e.run(steps)
    r["step_long_run"] = (time.process_time() - c) / (steps * n) * 1e6
    every = (e.step - st) / max(1, e.n_rebuilds - nb)
    r["rebuild_ms"] = _min_cpu(e.rebuild, 10) * 1e3
    r["rebuild_every_steps"] = every
    r["rebuild"] = r["rebuild_ms"] * 1e-3 / every / n * 1e6
    r["check_ms"] = _min_cpu(lambda: e.check(False), 20) * 1e3
    r["check_every_200"] = r["check_ms"] * 1e-3 / 200 / n * 1e6
    r["step"] = _min_cpu(lambda: e.run(inner), reps) * per
    r["step_minus_stages"] = r["step"] - r["pair_loop"] - r["kick"] - r["drift_and_list_check"]
    r.update(n=n, pairs_per_grain=e.npair / n, contacts_per_grain=nc / n)
    return r


# ------------------------------------------------------------------------ hardware bound
def bandwidth(sizes_bytes=(1 << 20, 24 << 20, 768 << 20), reps: int = 5) -> list[dict]:
    """STREAM triad a = b + q c (one thread, numba), GB/s counted as 24 bytes per element,
    for three arrays of ``size/3`` bytes each (L2-, L3- and DRAM-sized by default)."""
    from numba import njit

    @njit(fastmath=True)
    def triad(a, b, c, q, times):
        for _ in range(times):
            for i in range(a.shape[0]):
                a[i] = b[i] + q * c[i]

    out = []
    for size in sizes_bytes:
        m = int(size // 24)
        a, b, c = np.zeros(m), np.ones(m), np.full(m, 2.0)
        times = max(1, int(2e8 // size))
        triad(a, b, c, 3.0, 1)
        t = _min_cpu(lambda a=a, b=b, c=c, times=times: triad(a, b, c, 3.0, times), reps)
        out.append({"working_set_bytes": 24 * m, "GB_per_s": 24 * m * times / t / 1e9})
    return out


def bytes_per_particle_step(n, npair, ncontact) -> dict:
    """Compulsory traffic of one step if every array is streamed once per pass (bytes per
    grain-step): what the memory system must deliver at the least."""
    g = {"pair loop: grains read (s, R, m, v, ω)": 24 + 8 + 8 + 24 + 24,
         "pair loop: F, T read and written": 2 * 48,
         "kick: v, ω, F, T, 1/m, 1/I, m, I read; v, ω, F, T written": 96 + 32 + 96,
         "drift: s, v, s_ref read; s written": 72 + 24}
    p = {"pairs: i, j, image read": 8 + 8 + 24, "pairs: F_T, n_old, h_old read": 56}
    c = {"contacts: F_T, n_old, h_old written": 56}
    nn = {"open pairs: F_T, h_old zeroed": 32}
    total = sum(g.values()) + npair / n * sum(p.values()) + ncontact / n * sum(c.values()) + \
        (npair - ncontact) / n * sum(nn.values())
    return {"per_grain": g, "per_pair": p, "per_contact": c, "per_open_pair": nn, "total_bytes_per_particle_step": total}


# ------------------------------------------------------------------------ machine
def machine() -> dict:
    import llvmlite
    import numba

    import quasistatic

    cpu = platform.processor() or "unknown"
    caches = {}
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in lscpu.splitlines():
            if "cache" in line and ":" in line:
                k, v = line.split(":", 1)
                caches[k.strip()] = v.strip()
    except (OSError, FileNotFoundError):
        pass
    return {"cpu": cpu, "caches": caches, "cores": os.cpu_count(), "platform": platform.platform(),
            "python": sys.version.split()[0], "numpy": np.__version__, "numba": numba.__version__,
            "llvmlite": llvmlite.__version__, "quasistatic": quasistatic.__version__,
            "NUMBA_NUM_THREADS": os.environ.get("NUMBA_NUM_THREADS")}


def stats(xs) -> dict:
    xs = [x for x in xs if x == x]
    return {"min": float(np.min(xs)), "median": float(np.median(xs)), "all": [float(x) for x in xs]} if xs else {}


def write_markdown(rec, path) -> None:
    t = rec["timings"]
    lines = [f"# MD step: µs per particle-step (CPU), N = {rec['system']['n']}, one core", "",
             f"System: Φ = {rec['system']['packing_fraction']:.4f}, z = {rec['system']['coordination']:.2f}, "
             f"{rec['system']['pairs_per_grain']:.2f} list pairs and {rec['system']['contacts_per_grain']:.2f} "
             f"contacts per grain, P = {rec['system']['pressure']:.3g} Pa, μ = 0.3, dt = 0.04 τ_c, skin 0.15 d; "
             f"{rec['repeats']} alternating repeats of {rec['steps']} steps; load average "
             f"{min(rec['load_average_1min']):.1f}–{max(rec['load_average_1min']):.1f} on {rec['machine']['cores']} cores.",
             "", "| code | min | median | rebuilds / LAMMPS neighbour builds |", "|---|---|---|---|"]
    for name, v in t.items():
        extra = v.get("rebuilds", v.get("neighbor_builds", ""))
        lines.append(f"| {name} | {v['us']['min']:.3f} | {v['us']['median']:.3f} | {extra} |")
    if rec.get("lammps_sections"):
        lines += ["", "LAMMPS's own breakdown (CPU µs per particle-step, run with the minimum loop time):", "",
                  "| style | " + " | ".join(rec["lammps_sections"][next(iter(rec["lammps_sections"]))]) + " |",
                  "|---|" + "---|" * len(rec["lammps_sections"][next(iter(rec["lammps_sections"]))])]
        for style, sec in rec["lammps_sections"].items():
            lines.append(f"| {style} | " + " | ".join(f"{x:.4f}" for x in sec.values()) + " |")
    if rec.get("profile"):
        p = rec["profile"]
        lines += ["", "Our step, stage by stage (each timed alone, minimum CPU, µs per particle-step):", "",
                  "| stage | µs | share |", "|---|---|---|"]
        keys = ("pair_loop_contact_law", "pair_loop_gather_scatter", "kick", "drift_and_list_check", "rebuild",
                "check_every_200")
        total = sum(p[k] for k in keys)
        for k in keys:
            lines.append(f"| {k.replace('_', ' ')} | {p[k]:.4f} | {100 * p[k] / total:.0f} % |")
        lines.append(f"| sum of the stages | {total:.4f} | 100 % |")
        lines.append(f"| whole step timed the same way (blocks of 20 steps) | {p['step']:.4f} | |")
        lines.append("\nThe cell update and controller (a few 3 × 3 operations per step) are not timed apart: "
                     "below the noise of these minima.")
    if rec.get("hardware"):
        h = rec["hardware"]
        lines += ["", f"Bytes a step must move: {h['traffic']['total_bytes_per_particle_step']:.0f} per particle-step; "
                  "triad bandwidth (one thread) and the time that traffic takes:", "",
                  "| working set | GB/s | bound µs | measured / bound |", "|---|---|---|---|"]
        for b in h["bandwidth"]:
            lines.append(f"| {b['working_set_bytes'] / 2**20:.0f} MiB | {b['GB_per_s']:.1f} | {b['bound_us']:.4f} | "
                         f"{b['factor']:.1f} |")
        lines.append(f"\nThe step's working set: {h['working_set_bytes'] / 2**20:.1f} MiB.")
    Path(path).write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--worker":
        return worker(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--pressure", type=float, default=3e7)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--styles", default="hertz-history,granular")
    ap.add_argument("--no-lammps", action="store_true")
    ap.add_argument("--before", default=None, help="a source tree of an older quasistatic (folder holding quasistatic/)")
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument("--out", default=str(HERE / "results" / "md_step.json"))
    args = ap.parse_args(argv)

    sys.path.insert(0, str(HERE))
    import md_lammps

    from quasistatic import io
    from quasistatic.md import Engine

    pack = dense_packing(args.n, args.pressure, args.seed)
    path = CACHE / f"md_dense_N{args.n}_P{args.pressure:.0e}_seed{args.seed}.h5"
    probe = Engine.from_packing(pack)
    sysd = md_lammps.system(probe, args.pressure)
    cf = pack.contact_forces
    system = {"n": pack.n, "packing_fraction": pack.packing_fraction, "coordination": 2.0 * len(cf) / pack.n,
              "pressure": args.pressure,
              "pairs_per_grain": probe.npair / pack.n, "contacts_per_grain": len(cf) / pack.n, "dt": sysd["dt"],
              "skin": sysd["skin"], "zeta": sysd["zeta"], "velocity_rms_over_d_per_tau_i": 0.01,
              "packing": path.name}
    print(f"N = {pack.n}, Phi = {system['packing_fraction']:.4f}, z = {system['coordination']:.2f}, "
          f"{system['pairs_per_grain']:.2f} pairs "
          f"per grain, dt = {sysd['dt']:.3e} s, skin = {sysd['skin']:.3e} m")
    codes = [("quasistatic, fixed cell", "fixed", None), ("quasistatic, pressure control", "pressure", None)]
    if args.before:
        codes += [("before, fixed cell", "fixed", args.before), ("before, pressure control", "pressure", args.before)]
    styles = [] if args.no_lammps else [s for s in args.styles.split(",") if s]
    timings = {name: {"us": []} for name, _, _ in codes}
    timings.update({f"LAMMPS {s}": {"us": [], "process_us": []} for s in styles})
    lmp_runs = {s: [] for s in styles}
    loads = [os.getloadavg()[0]]
    for rep in range(args.repeats):
        for name, mode, src in codes:
            r = run_worker(path, args.pressure, args.steps, mode, src)
            timings[name]["us"].append(r["us"])
            timings[name]["rebuilds"] = r["rebuilds"]
            loads.append(os.getloadavg()[0])
            print(f"  [{rep + 1}/{args.repeats}] {name}: {r['us']:.4f} us (load {loads[-1]:.1f})", flush=True)
        for s in styles:
            r = md_lammps.run_lammps(pack, sysd, s, args.steps)
            lmp_runs[s].append(r)
            timings[f"LAMMPS {s}"]["us"].append(r["loop_cpu_us"])
            timings[f"LAMMPS {s}"]["process_us"].append(r["process_cpu_us"])
            timings[f"LAMMPS {s}"]["neighbor_builds"] = r["neighbor_builds"]
            timings[f"LAMMPS {s}"]["lammps"] = r["lammps"]
            loads.append(os.getloadavg()[0])
            print(f"  [{rep + 1}/{args.repeats}] LAMMPS {s}: {r['loop_cpu_us']:.4f} us (load {loads[-1]:.1f})",
                  flush=True)
    for v in timings.values():
        v["us"] = stats(v["us"])
        if "process_us" in v:
            v["process_us"] = stats(v["process_us"])
    best = {s: min(runs, key=lambda r: r["loop_cpu_us"]) for s, runs in lmp_runs.items() if runs}
    rec = {"benchmark": "md_step", "system": system, "steps": args.steps, "repeats": args.repeats,
           "warmup_steps": WARMUP, "timings": timings, "lammps_sections": {s: b["sections_cpu_us"] for s, b in best.items()},
           "lammps_neighbours_per_atom": {s: b["neighbours_per_atom"] for s, b in best.items()},
           "note": "CPU time per particle-step of the timed steps only; ours: process_time around Engine.run in a fresh "
                   "process; LAMMPS: its loop time x its '% CPU use' (timer full); minimum and median over repeats"}
    if not args.no_profile:
        print("profile ...", flush=True)
        rec["profile"] = profile(pack, args.pressure)
        loads.append(os.getloadavg()[0])
        print("bandwidth ...", flush=True)
        bw = bandwidth()
        prof = rec["profile"]
        traffic = bytes_per_particle_step(pack.n, prof["pairs_per_grain"] * pack.n, prof["contacts_per_grain"] * pack.n)
        step = timings["quasistatic, pressure control"]["us"]["min"]
        for b in bw:
            b["bound_us"] = traffic["total_bytes_per_particle_step"] / (b["GB_per_s"] * 1e9) * 1e6
            b["factor"] = step / b["bound_us"]
        eng = probe
        ws = sum(getattr(eng, k)[:eng.npair].nbytes for k in ("pi", "pj", "pk", "ft", "nold", "hold")) + \
            sum(getattr(eng, k).nbytes for k in ("s", "v", "w", "F", "T", "radii", "mass", "inertia", "sref"))
        rec["hardware"] = {"bandwidth": bw, "traffic": traffic, "working_set_bytes": ws}
    loads.append(os.getloadavg()[0])
    rec.update(machine=machine(), load_average_1min=loads, date=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with io.atomic_path(out) as tmp:
        Path(tmp).write_text(json.dumps(rec, indent=2) + "\n")
    with io.atomic_path(out.with_suffix(".md")) as tmp:
        write_markdown(rec, tmp)
    print(Path(out.with_suffix(".md")).read_text())
    print(f"-> {out}, {out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
