"""The same dense Hertz–Mindlin system in LAMMPS (Debian package `lammps`, /usr/bin/lmp).

Usage (standalone; `benchmarks/md_step.py` calls :func:`run_lammps` itself, alternating
with our engine in one run):

    python benchmarks/md_lammps.py --packing PACK.h5 --pressure 3e7 [--style hertz-history] [--steps 5000]

Writes the packing as a LAMMPS data file (``loaders.write``, atom_style sphere) with a
Velocities section, then runs one process (OMP_NUM_THREADS=1) with the time step, skin
and velocities that md_step.py gives our engine (:func:`system`), the cell fixed
(``fix nve/sphere``), ``timer full``, and reports

* ``loop_cpu_us``: LAMMPS's loop time × its "% CPU use" (its own getrusage), per
  particle-step: the CPU cost of the timed run, setup excluded;
* ``process_cpu_us``: the whole process's CPU (setup and the 200 warm-up steps included)
  over all steps: an upper bound;
* ``sections``: LAMMPS's breakdown (Pair, Neigh, Comm, Modify, Output, Other) in CPU µs per
  particle-step (section wall time × its %CPU).

Styles: ``hertz-history`` = ``pair_style gran/hertz/history`` (Hertz normal force,
incremental tangential spring with projection, Coulomb; kn = 4/3 E*, kt = 8 G*, normal
damping tuned to our ζ at the mean overlap); ``granular`` = ``pair_style granular
hertz/material … tangential mindlin … damping viscoelastic`` (the full Hertz–Mindlin model).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import loaders
from quasistatic import io
from quasistatic.errors import InputError
from quasistatic.laws import HertzMindlin

STYLES = ("hertz-history", "granular")
SECTIONS = ("Pair", "Neigh", "Comm", "Modify", "Output", "Other")


def system(engine, pressure: float, zeta: float = 0.98, seed: int = 0) -> dict:
    """The benchmark's dynamics for a packing loaded in ``engine``: time step 0.04 τ_c at
    ``pressure`` (the protocols' step), skin 0.15 ⟨d⟩, random velocities of r.m.s. 1 % of
    ⟨d⟩/τ_i per component (generator ``seed``, in the packing's grain order), damping ζ."""
    ti = engine.inertial_time(pressure)
    rng = np.random.default_rng(seed)
    return {"dt": 0.04 * engine.collision_time(pressure), "skin": 0.15 * engine.mean_diameter,
            "inertial_time": ti, "zeta": zeta, "pressure": pressure,
            "velocities": rng.normal(size=(engine.n, 3)) * 0.01 * engine.mean_diameter / ti}


def write_data(path, packing, velocities) -> None:
    """LAMMPS data file of ``packing`` (orthorhombic cell) with a Velocities section."""
    if not packing.box.is_orthorhombic:
        raise InputError("md_lammps: the benchmark writes orthorhombic cells only")
    path = Path(path)
    loaders.write(path, packing, format="lammps_data")
    rows = [f"{k + 1} {float(a)!r} {float(b)!r} {float(c)!r} 0 0 0" for k, (a, b, c) in enumerate(velocities)]
    with open(path, "a") as f:
        f.write("\nVelocities\n\n" + "\n".join(rows) + "\n")


def pair_commands(style: str, packing, zeta: float) -> str:
    law = packing.material.law
    if not isinstance(law, HertzMindlin):
        raise InputError("md_lammps: Hertz–Mindlin packings only")
    if style == "granular":
        # hertz/material E η_n ν; mindlin k_t = NULL (from E, ν); x_γ,t = 0; μ; viscoelastic
        return (f"pair_style granular\npair_coeff * * hertz/material {law.E!r} 0.5 {law.nu!r} "
                f"tangential mindlin NULL 0.0 {law.mu!r} damping viscoelastic")
    if style != "hertz-history":
        raise InputError(f"md_lammps: style must be one of {STYLES}, got {style!r}")
    # F_N = √(δ R*) (k_n δ − m* γ_n v_n): k_n = 4/3 E*, k_t = 8 G* reproduce our law; γ_n
    # such that the damping force equals ours, 2ζ √(m* K_N) v_n, at the mean overlap
    rs = 0.5 * float(packing.radii.mean())
    cf = packing.contact_forces
    fn = float(np.mean(cf.normal_force)) if cf is not None and len(cf) else 1.0
    h = float(law.overlap_for_force(fn, rs))
    a = math.sqrt(rs * h)
    ms = 0.5 * packing.material.density * 4.0 / 3.0 * math.pi * float(np.mean(packing.radii ** 3))
    gamma_n = 2.0 * zeta * math.sqrt(ms * 2.0 * law.e_star * a) / (ms * a)
    return (f"pair_style gran/hertz/history {4.0 / 3.0 * law.e_star!r} {8.0 * law.g_star!r} {gamma_n!r} 0.0 "
            f"{law.mu!r} 1\npair_coeff * *")


def input_script(data: Path, style: str, packing, sysd: dict, steps: int, warmup: int = 200) -> str:
    return f"""units si
atom_style sphere
boundary p p p
newton on
read_data {data}
{pair_commands(style, packing, sysd['zeta'])}
comm_modify vel yes
neighbor {sysd['skin']!r} bin
neigh_modify delay 0 every 1 check yes
fix 1 all nve/sphere
timestep {sysd['dt']!r}
timer full
thermo 0
run {warmup}
run {steps}
"""


def parse_log(text: str) -> dict:
    """Loop time, % CPU, section breakdown and neighbour builds of the *last* run in a log."""
    runs = text.split("Loop time of ")
    if len(runs) < 2:
        raise RuntimeError("md_lammps: no 'Loop time' in the LAMMPS output")
    last = runs[-1]
    m = re.match(r"([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", last)
    loop, procs, steps, atoms = float(m.group(1)), int(m.group(2)), int(m.group(3)), int(m.group(4))
    cpu = re.search(r"([0-9.]+)% CPU use", last)
    cpu_frac = float(cpu.group(1)) / 100.0 if cpu else float("nan")
    sections = {}
    for name in SECTIONS:
        row = re.search(rf"^{name}\s*\|(.*)$", last, re.M)
        if row:
            cols = [c.strip() for c in row.group(1).split("|")]
            avg = float(cols[1]) if cols[1] else float(cols[0] or "nan")
            pct = float(cols[4]) / 100.0 if len(cols) > 4 and cols[4] else cpu_frac
            sections[name] = {"wall_s": avg, "cpu_fraction": pct}
    builds = re.search(r"Neighbor list builds = (\d+)", last)
    neighs = re.search(r"Ave neighs/atom = ([0-9.]+)", last)
    ver = re.search(r"LAMMPS \((.*?)\)", text)
    return {"loop_wall_s": loop, "cpu_fraction": cpu_frac, "procs": procs, "steps": steps, "atoms": atoms,
            "sections": sections, "neighbor_builds": int(builds.group(1)) if builds else None,
            "neighbours_per_atom": float(neighs.group(1)) if neighs else None,
            "version": ver.group(1) if ver else "unknown"}


def run_lammps(packing, sysd: dict, style: str, steps: int, lmp: str = "lmp", warmup: int = 200) -> dict:
    """Run LAMMPS once on ``packing`` with the dynamics ``sysd`` (:func:`system`); returns
    per-particle-step CPU figures (µs) and LAMMPS's own breakdown (see the module doc)."""
    exe = shutil.which(lmp)
    if exe is None:
        raise FileNotFoundError(f"md_lammps: LAMMPS executable {lmp!r} not found (Debian package 'lammps')")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_data(tmp / "pack.data", packing, sysd["velocities"])
        (tmp / "in.bench").write_text(input_script(tmp / "pack.data", style, packing, sysd, steps, warmup))
        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        res = subprocess.run([exe, "-in", str(tmp / "in.bench"), "-log", "none", "-nocite"], capture_output=True,
                             text=True, env={"OMP_NUM_THREADS": "1", "PATH": os.environ.get("PATH", "/usr/bin:/bin")})
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode:
        raise RuntimeError(f"md_lammps: LAMMPS failed:\n{res.stdout[-2000:]}\n{res.stderr[-2000:]}")
    log = parse_log(res.stdout)
    ps = log["steps"] * log["atoms"]
    proc_cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    return {"style": style, "lammps": log["version"], "n": log["atoms"], "steps": log["steps"],
            "procs": log["procs"], "loop_cpu_us": log["loop_wall_s"] * log["cpu_fraction"] / ps * 1e6,
            "loop_wall_us": log["loop_wall_s"] / ps * 1e6, "cpu_fraction": log["cpu_fraction"],
            "process_cpu_us": proc_cpu / ((log["steps"] + warmup) * log["atoms"]) * 1e6,
            "sections_cpu_us": {k: v["wall_s"] * v["cpu_fraction"] / ps * 1e6 for k, v in log["sections"].items()},
            "neighbor_builds": log["neighbor_builds"], "neighbours_per_atom": log["neighbours_per_atom"]}


def main(argv=None) -> int:
    from quasistatic.md import Engine

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--packing", required=True, help="HDF5 packing (e.g. benchmarks/.cache/md_dense_*.h5)")
    ap.add_argument("--pressure", type=float, required=True, help="its pressure (sets the time step), Pa")
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--lmp", default="lmp")
    ap.add_argument("--style", choices=STYLES, default="hertz-history")
    ap.add_argument("--out", default=None, help="default benchmarks/results/md_lammps_STYLE.json")
    args = ap.parse_args(argv)
    out = Path(args.out or Path(__file__).parent / "results" / f"md_lammps_{args.style}.json")
    pack = io.load(args.packing).wrapped()
    sysd = system(Engine.from_packing(pack), args.pressure)
    load0 = os.getloadavg()[0]
    rec = run_lammps(pack, sysd, args.style, args.steps, args.lmp)
    rec.update(benchmark="md_lammps", dt=sysd["dt"], skin=sysd["skin"], load_average_1min=[load0, os.getloadavg()[0]],
               date=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    print(f"LAMMPS {args.style} ({rec['lammps']}): {rec['loop_cpu_us']:.3f} us CPU per particle-step in the loop "
          f"({rec['process_cpu_us']:.3f} whole process), N = {rec['n']}, {rec['steps']} steps, 1 process; "
          + ", ".join(f"{k} {v:.3f}" for k, v in rec["sections_cpu_us"].items()))
    out.parent.mkdir(parents=True, exist_ok=True)
    with io.atomic_path(out) as tmp:
        Path(tmp).write_text(json.dumps(rec, indent=2) + "\n")
    print(f"-> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
