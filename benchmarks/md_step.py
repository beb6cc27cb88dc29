"""µs per particle-step of the MD engine on a dense Hertz–Mindlin packing, one core.

Usage: NUMBA_NUM_THREADS=1 python benchmarks/md_step.py [--n 4000] [--steps 20000]

Prepares (or reads from --packing) a dense state (recipe D at 1 MPa: quick to make, same
density of pairs as at 10 kPa up to the overlaps), then times plain damped MD steps with
isotropic pressure control at the 10 kPa time step — the hot loop of every protocol — and
separately the equilibrium checks the protocols make every 200 steps.  Prints a table and
writes benchmarks/results/md_step.json with machine and versions.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numba  # noqa: E402
import numpy as np  # noqa: E402

import quasistatic  # noqa: E402
from quasistatic import io  # noqa: E402
from quasistatic.md import Engine, prepare_state  # noqa: E402
from quasistatic.md import _kernels as K  # noqa: E402


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--packing", default=None, help="HDF5 file of a dense packing (else prepared here)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "md_step.json"))
    args = ap.parse_args(argv)

    t0 = time.process_time()
    if args.packing and Path(args.packing).exists():
        pack = io.load(args.packing)
        prep_cpu = None
    else:
        pack = prepare_state("D", n=args.n, pressure=1e6, seed=0, progress=False)
        prep_cpu = time.process_time() - t0
        if args.packing:
            io.save(args.packing, pack)
    eng = Engine.from_packing(pack, zeta=0.98, skin=0.15 * 2 * float(pack.radii.mean()))
    ti = eng.inertial_time(1e6)
    eng.set_dt(0.04 * eng.collision_time(1e4))  # the step of a 10 kPa run
    eng.set_pressure_control(1e6, ti, 1e-3 / ti)
    # perturb: grains get random velocities (rms 1 % of d/τ_i) so that the springs and the
    # neighbour list work as in a compaction
    rng = np.random.default_rng(0)
    eng.v[:] = rng.normal(size=eng.v.shape) * 0.01 * eng.mean_diameter / ti
    eng.run(200)  # compile + warm up
    nb0 = eng.n_rebuilds
    t = time.perf_counter()
    c = time.process_time()
    eng.run(args.steps)
    wall = time.perf_counter() - t
    cpu = time.process_time() - c
    rebuilds = eng.n_rebuilds - nb0
    per = cpu / (eng.n * args.steps) * 1e6
    # kernel-only: one force evaluation (the step minus the O(N) passes)
    F = np.zeros_like(eng.F)
    T = np.zeros_like(eng.T)
    cnt = np.zeros_like(eng.cnt)
    out = eng.out.copy()
    reps = 2000
    t = time.process_time()
    for _ in range(reps):
        K.compute_forces(eng.s, eng.v, eng.w, eng.radii, eng.mass, eng.H, eng.L, eng.pi, eng.pj, eng.pk, eng.ft,
                         eng.nold, eng.hold, eng.npair, eng.ipar[K.I_LAW], eng.par[K.P_C1], eng.par[K.P_C2],
                         eng.par[K.P_C3], eng.par[K.P_MU], 0.98, eng.dt, 0, F, T, cnt, out)
    force_us = (time.process_time() - t) / (reps * eng.n) * 1e6
    t = time.process_time()
    for _ in range(50):
        eng.check(False)
    check_ms = (time.process_time() - t) / 50 * 1e3
    nc = int(eng.contact_mask().sum())
    rec = {
        "benchmark": "md_step", "n": eng.n, "steps": args.steps, "phi": eng.phi,
        "pairs_per_grain": eng.npair / eng.n, "contacts_per_grain": nc / eng.n, "skin_over_d": 0.15,
        "rebuilds": rebuilds, "us_per_particle_step": per, "wall_us_per_particle_step": wall / (eng.n * args.steps) * 1e6,
        "force_evaluation_us_per_particle": force_us, "check_ms": check_ms,
        "check_us_per_particle_step_at_every_200": check_ms * 1e3 / 200 / eng.n,
        "prepare_cpu_s_D_1MPa": prep_cpu,
        "machine": {"cpu": cpu_name(), "platform": platform.platform(), "python": sys.version.split()[0],
                    "numpy": np.__version__, "numba": numba.__version__, "quasistatic": quasistatic.__version__,
                    "NUMBA_NUM_THREADS": os.environ.get("NUMBA_NUM_THREADS")},
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "load_average_1min": os.getloadavg()[0],
    }
    print(f"MD step, N = {eng.n}, phi = {eng.phi:.4f}, {rec['pairs_per_grain']:.2f} pairs and "
          f"{rec['contacts_per_grain']:.2f} contacts per grain, skin 0.15 d, {rebuilds} rebuilds in {args.steps} steps")
    print(f"  full step (kick, cell control, drift, forces, rebuilds): {per:.3f} us per particle-step (CPU)")
    print(f"  force evaluation alone:                                  {force_us:.3f} us per particle")
    print(f"  equilibrium check: {check_ms:.2f} ms = {rec['check_us_per_particle_step_at_every_200']:.4f} "
          "us per particle-step at one check every 200 steps")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    with io.atomic_path(args.out) as tmp:
        Path(tmp).write_text(json.dumps(rec, indent=2) + "\n")
    print(f"-> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
