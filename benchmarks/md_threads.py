"""Wall time of the MD step on one and two threads (Engine(threads=K)), N = 4000 … 64 000.

Usage: python benchmarks/md_threads.py [--sizes 4000,16000,64000] [--repeats 5] [--threads 1,2]
           [--reference DIR] [--lammps] [--report]

The system of benchmarks/md_step.py (dense frictional Hertz–Mindlin packing at 3e7 Pa,
step 0.04 τ_c, skin 0.15 ⟨d⟩, velocities 1 % of ⟨d⟩/τ_i, ζ = 0.98, isotropic pressure
control: the protocols' hot loop).  4000 is made directly (md_step.dense_packing), 16 000 =
2000·2³ and 64 000 = 1000·4³ by tiling (md_scaling.tile: springs carried, the copies in
equilibrium; md_scaling shows tiling does not change the cost).  Each timing is a fresh
process with NUMBA_NUM_THREADS=2 (numba may use two threads; the engine uses ``threads``),
200 warm-up steps, then wall (and CPU) time of about ``--seconds`` of steps; the thread
counts alternate within each repeat; the median over the repeats is kept.  Each run also
returns a digest of its final state: the runs of one thread count must all agree (the same
bits), and with ``--reference DIR`` (a source tree of quasistatic before the threads, e.g.
the main branch) the one-thread digest is compared with that tree's serial engine.
``--lammps``: LAMMPS gran/hertz/history beside it on 1 and 2 MPI ranks (``mpirun
--bind-to none -np 2``), wall time of its loop.  The load averages at the start and end of
each size are recorded: two threads on a two-core machine are only meaningful when it is
otherwise idle.  Writes benchmarks/results/md_threads.{json,md}; runs are appended to
md_threads_runs.jsonl (``--report`` rebuilds the table from them).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "2")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import md_scaling  # noqa: E402
import md_step  # noqa: E402

RESULTS = HERE / "results"
PRESSURE = 3e7
BURSTS = 15
RECIPES = {4000: ("direct",), 16000: ("tile", 2000, (2, 2, 2)), 64000: ("tile", 1000, (4, 4, 4))}


def packing_path(n: int) -> Path:
    return md_scaling.packing_path(n, RECIPES[n])


def make(n: int):
    """The packing of size ``n`` (cached in benchmarks/.cache)."""
    from quasistatic import io

    recipe = RECIPES[n]
    if recipe[0] == "direct":
        return md_step.dense_packing(n, PRESSURE)
    path = packing_path(n)
    if not path.exists():
        base = md_step.dense_packing(recipe[1], PRESSURE)
        io.save(path, md_scaling.tile(base, recipe[2]))
    return io.load(path)


def digest(eng) -> str:
    h = hashlib.sha256()
    for name in ("s", "v", "w", "F", "T", "H", "ft", "hold", "out"):
        h.update(np.ascontiguousarray(getattr(eng, name)).tobytes())
    return h.hexdigest()[:16]


def cpu_ticks() -> tuple[int, int]:
    """(all, stolen) clock ticks of the machine so far (/proc/stat; (0, 0) elsewhere): the
    share of time the hypervisor gave to other machines."""
    try:
        with open("/proc/stat") as f:
            x = [int(v) for v in f.readline().split()[1:]]
        return sum(x[:8]), x[7]
    except (OSError, IndexError, ValueError):
        return 0, 0


def worker(argv) -> int:
    """``md_threads.py --worker PACK THREADS SECONDS``: one timing, JSON on stdout."""
    import md_lammps

    from quasistatic import io
    from quasistatic.md import Engine

    path, threads, seconds = argv[0], int(argv[1]), float(argv[2])
    pack = io.load(path)
    probe = Engine.from_packing(pack)
    sysd = md_lammps.system(probe, PRESSURE)
    opts = {"threads": threads} if threads > 1 else {}  # (an older tree has no such option)
    eng = Engine.from_packing(pack, zeta=sysd["zeta"], skin=sysd["skin"], **opts)
    eng.set_dt(sysd["dt"])
    eng.set_pressure_control(PRESSURE, sysd["inertial_time"], 1e-3 / sysd["inertial_time"])
    eng.v[:] = sysd["velocities"][eng.order]
    eng.run(md_step.WARMUP)
    # steps: about `seconds` at 0.15 µs per grain-step on one thread (the same for all K)
    steps = max(100, int(round(seconds / (0.15e-6 * eng.n), -2)))
    nb = eng.n_rebuilds
    t0 = cpu_ticks()
    w, c = time.perf_counter(), time.process_time()
    eng.run(steps)
    wall, cpu = time.perf_counter() - w, time.process_time() - c
    t1 = cpu_ticks()
    steal = (t1[1] - t0[1]) / max(1, t1[0] - t0[0])
    state = digest(eng)
    # then short bursts of 20 steps, the fastest kept: what the step costs while both cores
    # happen to be free (on a shared machine the whole timing above rarely has them)
    bursts = []
    for _ in range(BURSTS):
        b = time.perf_counter()
        eng.run(20)
        bursts.append(time.perf_counter() - b)
    import quasistatic

    print(json.dumps({"n": eng.n, "threads": threads, "steps": steps, "wall_us": wall / (eng.n * steps) * 1e6,
                      "cpu_us": cpu / (eng.n * steps) * 1e6, "rebuilds": eng.n_rebuilds - nb, "digest": state,
                      "burst_us": min(bursts) / (eng.n * 20) * 1e6, "steal": steal,
                      "source": str(Path(quasistatic.__file__).resolve().parent)}))
    return 0


def run_worker(path, threads, seconds, source=None) -> dict:
    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    if source:
        env["PYTHONPATH"] = str(source) + os.pathsep + env.get("PYTHONPATH", "")
    res = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", str(path), str(threads),
                          repr(seconds)], capture_output=True, text=True, env=env, cwd=str(HERE))
    if res.returncode:
        raise RuntimeError(f"md_threads worker failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def run_lammps(pack, ranks: int, seconds: float) -> dict:
    """LAMMPS gran/hertz/history on ``ranks`` MPI ranks (md_lammps.run_lammps through a
    wrapper that starts it under mpirun)."""
    import md_lammps

    from quasistatic.md import Engine

    sysd = md_lammps.system(Engine.from_packing(pack), PRESSURE)
    steps = max(100, int(round(seconds / (0.2e-6 * pack.n), -2)))
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "lmp"
        mpi = f"mpirun --allow-run-as-root --bind-to none -np {ranks} " if ranks > 1 else ""
        exe.write_text(f"#!/bin/sh\nexec {mpi}lmp \"$@\"\n")
        exe.chmod(0o755)
        r = md_lammps.run_lammps(pack, sysd, "hertz-history", steps, lmp=str(exe))
    return {"n": pack.n, "ranks": r["procs"], "steps": steps, "wall_us": r["loop_wall_us"],
            "cpu_us": r["loop_cpu_us"], "neighbor_builds": r["neighbor_builds"], "lammps": r["lammps"]}


def report(runs, machine=None) -> dict:
    """Table of medians per (session, N, code, threads) from the run records (a session: one
    invocation of this script, named by its start time)."""
    rows = {}
    for r in runs:
        key = (r.get("session", ""), r["n"], r["code"], r["threads"])
        rows.setdefault(key, []).append(r)
    table = []
    for (session, n, code, k), rs in sorted(rows.items()):
        wall = [r["wall_us"] for r in rs]
        one = rows.get((session, n, code, 1))
        ratio = (float(np.median(wall)) / float(np.median([r["wall_us"] for r in one]))) if one else None
        digests = sorted({r.get("digest") for r in rs if r.get("digest")})
        burst = [r["burst_us"] for r in rs if "burst_us" in r]
        burst_one = [r["burst_us"] for r in one or [] if "burst_us" in r]
        burst_ratio = min(burst) / min(burst_one) if burst and burst_one else None
        table.append({"session": session, "n": n, "code": code, "threads": k, "repeats": len(rs),
                      "wall_us_median": float(np.median(wall)),
                      "wall_us_min": float(np.min(wall)), "cpu_us_median": float(np.median([r["cpu_us"] for r in rs])),
                      "ratio_to_one": ratio, "digests": digests, "burst_us_min": min(burst) if burst else None,
                      "burst_ratio_to_one": burst_ratio,
                      "steal_max": max((r["steal"] for r in rs if "steal" in r), default=None),
                      "load_start": min(r["load_start"] for r in rs), "load_end": max(r["load_end"] for r in rs)})
    rec = {"benchmark": "md_threads", "pressure": PRESSURE, "recipes": {str(k): v for k, v in RECIPES.items()},
           "table": table, "machine": machine or md_step.machine(),
           "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "note": "wall (and CPU) µs per grain-step of the timed steps, median over alternating repeats in fresh "
                   "processes; ratio = median wall on K threads / on one; digests: sha256 of the final state per "
                   "code and thread count (one digest = every repeat gave the same bits)"}
    lines = ["# MD step on one and two threads: wall µs per grain-step", "",
             "Dense frictional Hertz–Mindlin packing at 3e7 Pa (benchmarks/md_step.py's system, isotropic "
             "pressure control), 4000 direct, 16 000 = 2000·2³, 64 000 = 1000·4³ tiled; fresh process per run, "
             "thread counts alternating, median (min) over the repeats; load average (1 min) at the start and "
             "end of each size's runs.", "",
             "Best burst: the fastest of 15 bursts of 20 steps after each timing, the least over the repeats "
             "(what the step costs while both cores happen to be free).  Steal: the largest share of the "
             "machine's CPU time the hypervisor gave elsewhere during a timing (/proc/stat).", "",
             "| session | N | code | threads | repeats | wall µs median | min | CPU µs | wall / one thread |"
             " best burst µs | burst / one thread | load start–end | steal | same bits |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for t in table:
        ratio = f"{t['ratio_to_one']:.3f}" if t["ratio_to_one"] is not None else ""
        same = "yes" if len(t["digests"]) == 1 else ("" if not t["digests"] else f"no ({len(t['digests'])})")
        burst = f"{t['burst_us_min']:.4f}" if t["burst_us_min"] is not None else ""
        bratio = f"{t['burst_ratio_to_one']:.3f}" if t["burst_ratio_to_one"] is not None else ""
        steal = f"{100 * t['steal_max']:.0f} %" if t.get("steal_max") is not None else ""
        lines.append(f"| {t['session']} | {t['n']} | {t['code']} | {t['threads']} | {t['repeats']} | "
                     f"{t['wall_us_median']:.4f} | "
                     f"{t['wall_us_min']:.4f} | {t['cpu_us_median']:.4f} | {ratio} | {burst} | {bratio} | "
                     f"{t['load_start']:.2f}–"
                     f"{t['load_end']:.2f} | {steal} | {same} |")
    ref = {(t["session"], t["n"]): t["digests"] for t in table if t["code"] == "reference"}
    for t in table:
        if t["code"] == "quasistatic" and t["threads"] == 1 and (t["session"], t["n"]) in ref:
            same = t["digests"] == ref[(t["session"], t["n"])]
            lines.append(f"\n{t['session']}, N = {t['n']}: one thread gives the same bits as the reference tree: "
                         f"{'yes' if same else 'NO'} ({', '.join(t['digests'])}).")
    m = rec["machine"]
    lines += ["", f"Machine: {m['cpu']}, {m['cores']} cores; Python {m['python']}, NumPy {m['numpy']}, numba "
              f"{m['numba']}, quasistatic {m['quasistatic']}; {rec['date']}."]
    rec["markdown"] = "\n".join(lines) + "\n"
    return rec


def write(rec) -> None:
    from quasistatic import io

    with io.atomic_path(RESULTS / "md_threads.json") as tmp:
        Path(tmp).write_text(json.dumps({k: v for k, v in rec.items() if k != "markdown"}, indent=2) + "\n")
    with io.atomic_path(RESULTS / "md_threads.md") as tmp:
        Path(tmp).write_text(rec["markdown"])
    print(rec["markdown"])


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--worker":
        return worker(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="4000,16000,64000")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=3.0, help="about this long per timing on one thread")
    ap.add_argument("--reference", default=None, help="a source tree of quasistatic (folder holding quasistatic/)")
    ap.add_argument("--lammps", action="store_true")
    ap.add_argument("--report", action="store_true", help="the table of all the runs recorded, then stop")
    ap.add_argument("--all-sessions", action="store_true", help="the table of all recorded runs after this one's")
    args = ap.parse_args(argv)
    log = RESULTS / "md_threads_runs.jsonl"
    if args.report:
        write(report([json.loads(x) for x in log.read_text().splitlines() if x.strip()]))
        return 0
    sizes = [int(x) for x in args.sizes.split(",")]
    ks = [int(x) for x in args.threads.split(",")]
    runs = []
    session = time.strftime("%Y-%m-%d %H:%M", time.gmtime())
    for n in sizes:
        pack = make(n)
        path = packing_path(n) if RECIPES[n][0] != "direct" else \
            md_step.CACHE / f"md_dense_N{n}_P{PRESSURE:.0e}_seed0.h5"
        codes = [("quasistatic", k, None) for k in ks]
        if args.reference:
            codes.append(("reference", 1, args.reference))
        load0 = os.getloadavg()[0]
        mine = []
        for rep in range(args.repeats):
            for code, k, src in codes:
                la = os.getloadavg()[0]
                r = run_worker(path, k, args.seconds, src)
                r.update(code=code, load_start=la, load_end=os.getloadavg()[0], repeat=rep, session=session)
                mine.append(r)
                print(f"  N = {n} [{rep + 1}/{args.repeats}] {code} {k} thread(s): {r['wall_us']:.4f} µs wall, "
                      f"{r['cpu_us']:.4f} CPU, {r['steps']} steps, digest {r['digest']} (load {la:.2f})", flush=True)
            if args.lammps:
                for ranks in ks:
                    la = os.getloadavg()[0]
                    try:
                        r = run_lammps(pack, ranks, args.seconds)
                    except (RuntimeError, FileNotFoundError) as exc:
                        print(f"  LAMMPS on {ranks} ranks failed: {str(exc)[:300]}")
                        continue
                    r.update(code="LAMMPS hertz-history (MPI ranks)", threads=r.pop("ranks"), load_start=la,
                             load_end=os.getloadavg()[0], repeat=rep, session=session)
                    mine.append(r)
                    print(f"  N = {n} [{rep + 1}/{args.repeats}] LAMMPS {r['threads']} rank(s): "
                          f"{r['wall_us']:.4f} µs wall (load {la:.2f})", flush=True)
        for r in mine:
            r["load_size_start"], r["load_size_end"] = load0, os.getloadavg()[0]
        with open(log, "a") as f:
            for r in mine:
                f.write(json.dumps(r) + "\n")
        runs += mine
    if args.all_sessions:
        runs = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
    write(report(runs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
