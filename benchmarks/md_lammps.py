"""Side-by-side timing of the same dense Hertz–Mindlin system in LAMMPS (Debian `lammps`).

Usage: python benchmarks/md_lammps.py --packing dense.h5 [--steps 5000]
(the packing written by ``benchmarks/md_step.py --packing dense.h5``).

Writes a LAMMPS data file of the packing, runs ``pair_style granular`` with
``hertz/material`` (E = 70 GPa, ν = 0.3), ``tangential mindlin`` (μ = 0.3), viscoelastic
damping, ``fix nve/sphere``, the same time step (0.04 τ_c at 10 kPa), skin (0.15 d),
random velocities (1 % of d/τ_i) and one process, and reports LAMMPS's loop time as µs
per particle-step into benchmarks/results/md_lammps.json.  The cell is fixed in LAMMPS
(no stress control), so this is the pair + integration cost only, the bulk of a step.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from quasistatic import io
from quasistatic.md import Engine


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--packing", required=True)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--lmp", default="lmp")
    ap.add_argument("--style", choices=["granular", "hertz-history"], default="granular",
                    help="pair granular hertz/material + mindlin, or the older gran/hertz/history")
    ap.add_argument("--out", default=None, help="default benchmarks/results/md_lammps_STYLE.json")
    args = ap.parse_args(argv)
    args.out = args.out or str(Path(__file__).parent / "results" / f"md_lammps_{args.style}.json")
    pack = io.load(args.packing).wrapped()
    if not pack.box.is_orthorhombic:
        raise SystemExit("orthorhombic cells only")
    eng = Engine.from_packing(pack)
    dt = 0.04 * eng.collision_time(1e4)
    ti = eng.inertial_time(1e6)
    d = eng.mean_diameter
    L = [float(x) for x in np.diag(pack.box.matrix)]
    rng = np.random.default_rng(0)
    v = rng.normal(size=(pack.n, 3)) * 0.01 * d / ti
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        lines = ["quasistatic packing", "", f"{pack.n} atoms", "1 atom types", "",
                 f"0 {L[0]!r} xlo xhi", f"0 {L[1]!r} ylo yhi", f"0 {L[2]!r} zlo zhi", "", "Atoms # sphere", ""]
        for k, (r, rad) in enumerate(zip(pack.positions, pack.radii)):
            lines.append(f"{k + 1} 1 {float(2 * rad)!r} {pack.material.density!r} {float(r[0])!r} {float(r[1])!r} {float(r[2])!r}")
        lines += ["", "Velocities", ""]
        lines += [f"{k + 1} {float(a)!r} {float(b)!r} {float(c)!r} 0 0 0" for k, (a, b, c) in enumerate(v)]
        (tmp / "data.pack").write_text("\n".join(lines) + "\n")
        estar = 70e9 / (2 * (1 - 0.3**2))
        pair = ("pair_style granular\npair_coeff * * hertz/material 70e9 0.5 0.3 tangential mindlin NULL 0.0 0.3 "
                "damping viscoelastic") if args.style == "granular" else (
                f"pair_style gran/hertz/history {4 / 3 * estar!r} {0.82 * 4 / 3 * estar!r} 1e5 0.0 0.3 1\n"
                "pair_coeff * *")
        (tmp / "in.bench").write_text(f"""units si
atom_style sphere
boundary p p p
newton on
read_data {tmp / 'data.pack'}
{pair}
comm_modify vel yes
neighbor {0.15 * d!r} bin
neigh_modify delay 0 every 1 check yes
fix 1 all nve/sphere
timestep {dt!r}
thermo 1000
run 200
run {args.steps}
""")
        import resource

        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        res = subprocess.run([args.lmp, "-in", str(tmp / "in.bench"), "-log", str(tmp / "log")],
                             capture_output=True, text=True, env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})
        wall = time.perf_counter() - t
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        child_cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
        if res.returncode:
            print(res.stdout[-3000:], res.stderr[-3000:])
            return 1
        loops = re.findall(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", res.stdout)
        lt, procs, steps, atoms = loops[-1]
        per = float(lt) / (int(steps) * int(atoms)) * 1e6
        neigh = re.findall(r"Neighbor list builds = (\d+)", res.stdout)
    m = re.search(r"LAMMPS \((.*)\)", res.stdout)
    ver = m.group(1) if m else "unknown"
    rec = {"benchmark": "md_lammps", "lammps": ver, "style": args.style, "n": int(atoms), "steps": int(steps), "procs": int(procs),
           "us_per_particle_step_loop_wall": per,
           "us_per_particle_step_cpu_upper_bound": child_cpu / ((int(steps) + 200) * int(atoms)) * 1e6,
           "note": "loop time is wall clock (LAMMPS's own); the CPU figure is the whole process (setup included) "
                   "over all steps run, an upper bound of the CPU cost per particle-step", "neighbor_builds": int(neigh[-1]) if neigh else None, "dt": dt,
           "skin": 0.15 * d, "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "load_average_1min": os.getloadavg()[0]}
    print(f"LAMMPS {args.style} ({ver}): {per:.3f} us per particle-step (loop wall time), "
          f"{rec['us_per_particle_step_cpu_upper_bound']:.3f} (process CPU, upper bound), N = {atoms}, "
          f"{steps} steps, 1 process")
    with io.atomic_path(args.out) as tmpf:
        Path(tmpf).write_text(json.dumps(rec, indent=2) + "\n")
    print(f"-> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
