"""The triaxial test of a packing in LAMMPS: an independent code path for the q/P curve.

Usage:
    python benchmarks/md_lammps_triaxial.py run --packing STUDY/D_seed1.h5 --index 1 --label D1 \\
        [--to 0.3] [--lmp lmp] [--out DIR]
    python benchmarks/md_lammps_triaxial.py report LABEL=LAMMPS_LOG:OURS.h5 ...

Same system and test as `quasistatic triaxial --pressure 1e5 --inertia-number 1e-3`:
the packing's positions and radii (glass, Hertz–Mindlin, μ = 0.3; LAMMPS starts without
the tangential springs, which the first strain increments rebuild), P = the packing's
pressure, axial true strain rate ε̇ = I/τ_i along z, lateral stresses held at P.  LAMMPS
side (`pair_style granular hertz/material … tangential mindlin_rescale/force … damping
tsuji`, the normal damping of ζ = 0.98 as in md_lammps_compaction.py, `fix nve/sphere`, time
step 0.04 τ_c at P): the lateral axes follow our controller written as a loop of 50-step
chunks with `fix deform x/y variable`: L_aa = (σ_aa − σ*_a)/(M τ), σ*_a ← σ*_a −
(Δt/T_I)(σ_aa − P), M = 1.8 B_aff (the affine uniaxial stiffness of an isotropic contact
fabric, 9/5 of the affine bulk modulus), τ half the sound-crossing time at M, T_I = τ_i;
the stress with its kinetic part.  `report` compares the LAMMPS curve with ours (the
output of `quasistatic triaxial` on the same packing): q/P smoothed over 0.01 of ε_a in
windows of 0.05, the maximum, the mean over ε_a ≥ 0.2.

Writes benchmarks/results/md_lammps_triaxial.{md,json} (QS_RESULTS: elsewhere).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from md_lammps import write_data  # noqa: E402
from md_lammps_compaction import granular_setup, tsuji_restitution  # noqa: E402

from quasistatic import io  # noqa: E402
from quasistatic.errors import InputError  # noqa: E402

RESULTS = Path(os.environ.get("QS_RESULTS", HERE / "results"))
STEM = "md_lammps_triaxial"
CHUNK = 50
SMOOTH = 0.01
THERMO = ("step", "cpu", "lx", "ly", "lz", "pxx", "pyy", "pzz", "rx", "ry")


def parameters(packing, inertia: float = 1e-3, to: float = 0.3) -> dict:
    """Every number of the LAMMPS input, from the packing and our Settings."""
    from quasistatic.md import Engine, Settings

    s = Settings()
    eng = Engine.from_packing(packing, skin=s.skin * float(2 * packing.radii.mean()))
    law = packing.material.law
    p = float(np.trace(eng.check(False).stress) / 3.0)
    ti = eng.inertial_time(p)
    rate = inertia / ti
    dt = s.dt_fraction * eng.collision_time(p)
    return {"E": law.E, "nu": law.nu, "mu": law.mu, "estar": law.e_star, "d": float(2 * packing.radii.mean()),
            "pressure": p, "inertial_time": ti, "rate": rate, "dt": dt, "skin": s.skin * float(2 * packing.radii.mean()),
            "tsuji_e": tsuji_restitution(2.0 * s.zeta * math.sqrt(1.5)), "zeta": s.zeta, "to": to,
            "steps": int(math.ceil(-math.log(1.0 - to) / rate / dt / CHUNK)) * CHUNK, "integral_time": ti,
            "sound_floor": 0.5, "n": packing.n}


def lammps_input(p: dict, data: str) -> str:
    n_chunks = p["steps"] // CHUNK
    return f"""# triaxial compression at lateral stress P = {p['pressure']:.6g} Pa, axial true strain rate {p['rate']:.6g} /s
# written by benchmarks/md_lammps_triaxial.py
{granular_setup(p, data, f"tangential mindlin_rescale/force NULL 0.0 {p['mu']!r}")}

variable Pt equal {p['pressure']!r}
compute ptot all pressure thermo_temp
compute cnt all contact/atom
compute nc all reduce sum c_cnt
compute dl all pair/local dist cutoff radius
compute dave all reduce ave c_dl
variable hm equal ({p['d']!r}-c_dave)*(c_dave>0)
variable Baff equal (c_nc/2)*2*{p['estar']!r}*sqrt({0.25 * p['d']!r}*v_hm)*{p['d']!r}^2/(9*vol)
variable M equal 1.8*v_Baff
variable tau equal {p['sound_floor']!r}*vol^(1.0/3.0)*sqrt(mass(all)/vol/(v_M+1e-30))
variable sx equal c_ptot[1]
variable sy equal c_ptot[2]
variable sz equal c_ptot[3]
variable gx equal {p['pressure']!r}
variable gy equal {p['pressure']!r}
variable rx equal (v_sx-v_gx)/(v_M*v_tau+1e-30)
variable ry equal (v_sy-v_gy)/(v_M*v_tau+1e-30)

thermo_style custom step cpu lx ly lz v_sx v_sy v_sz v_rx v_ry
thermo {CHUNK}
thermo_modify norm no flush yes
run 0
variable rxn equal ${{rx}}
variable ryn equal ${{ry}}
variable X0 equal $(lx)
variable Y0 equal $(ly)
variable dX equal (lx-v_X0)+lx*v_rxn*dt
variable dY equal (ly-v_Y0)+ly*v_ryn*dt
variable vX equal lx*v_rxn
variable vY equal ly*v_ryn
# axial: L <- L (1 - rate dt) every step, as ours (a trate style restarts with every run command)
variable Z0 equal $(lz)
variable dZ equal (lz-v_Z0)-lz*{p['rate']!r}*dt
variable vZ equal -lz*{p['rate']!r}
fix def all deform 1 x variable v_dX v_vX y variable v_dY v_vY z variable v_dZ v_vZ remap x
run 0
variable k loop {n_chunks}
label loop
run {CHUNK} pre no post no
# integral action on the lateral targets (Delta t = one chunk), then the new rates
variable gx equal $(v_gx-({CHUNK}*dt/{p['integral_time']!r})*(v_sx-v_Pt))
variable gy equal $(v_gy-({CHUNK}*dt/{p['integral_time']!r})*(v_sy-v_Pt))
variable rxn equal ${{rx}}
variable ryn equal ${{ry}}
next k
jump SELF loop
"""


def thermo_rows(text: str) -> np.ndarray:
    """The thermo lines (THERMO columns) of a LAMMPS log."""
    rows = []
    for line in text.splitlines():
        f = line.split()
        if len(f) == len(THERMO):
            try:
                rows.append([float(x) for x in f])
            except ValueError:
                continue
    if not rows:
        raise InputError("md_lammps_triaxial: no thermo rows in the log")
    a = np.array(rows)
    _, first = np.unique(a[:, 0], return_index=True)  # chunk boundaries repeat a row
    return a[np.sort(first)]


def curve(text: str, pressure: float) -> dict:
    a = thermo_rows(text)
    col = {k: a[:, i] for i, k in enumerate(THERMO)}
    ea = 1.0 - col["lz"] / col["lz"][0]
    ev = 1.0 - col["lx"] * col["ly"] * col["lz"] / (col["lx"][0] * col["ly"][0] * col["lz"][0])
    q = (col["pzz"] - 0.5 * (col["pxx"] + col["pyy"])) / pressure
    return {"eps_a": ea, "q_p": q, "eps_v": ev, "s1_p": col["pxx"] / pressure, "s2_p": col["pyy"] / pressure,
            "step": col["step"]}  # (thermo's cpu column restarts with every run command: not kept)


def cmd_run(args) -> int:
    pack = io.load(args.packing, args.index)
    p = parameters(pack, args.inertia, args.to)
    out = Path(args.out) / args.label
    out.mkdir(parents=True, exist_ok=True)
    write_data(out / "start.data", pack, np.zeros((pack.n, 3)))
    (out / "in.triaxial").write_text(lammps_input(p, "start.data"))
    (out / "parameters.json").write_text(json.dumps(p, indent=1))
    t0 = time.time()
    env = dict(os.environ, OMP_NUM_THREADS="1")
    with open(out / "log.lammps.txt", "w") as log:
        rc = subprocess.run([args.lmp, "-in", "in.triaxial", "-log", "none"], cwd=out, stdout=log,
                            stderr=subprocess.STDOUT, env=env).returncode
    cpu = resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime
    wall = time.time() - t0
    (out / "run.json").write_text(json.dumps({"rc": rc, "wall_s": wall, "cpu_s": cpu, "steps": p["steps"],
                                              "lammps": args.lmp, "machine": platform.platform()}))
    print(f"{args.label}: LAMMPS rc {rc}, {wall:.0f} s wall, {cpu:.0f} CPU s, {p['steps']} steps -> {out}")
    return rc


def _windows(c: dict) -> list:
    from quasistatic.md.statistics import moving_average

    qs = moving_average(c["q_p"], c["eps_a"], SMOOTH)
    k = int(np.argmax(qs))
    bins = [float(np.mean(c["q_p"][(c["eps_a"] >= a) & (c["eps_a"] < a + 0.05)]))
            for a in np.arange(0.0, float(c["eps_a"][-1]) - 0.025, 0.05)]  # windows at least half covered
    late = c["eps_a"] >= 0.2
    lat = np.concatenate([c["s1_p"] - 1.0, c["s2_p"] - 1.0])
    return [float(qs[k]), float(c["eps_a"][k]), float(np.mean(c["q_p"][late])), bins,
            float(np.mean(lat)), float(np.sqrt(np.mean(lat ** 2)))]


def cmd_report(args) -> int:
    from quasistatic.md.statistics import loading_rows

    rows = []
    for item in args.runs:
        label, _, rest = item.partition("=")
        logf, _, ours = rest.partition(":")
        if not label or not logf or not ours:
            raise SystemExit(f"run {item!r}: expected LABEL=LAMMPS_LOG:OURS.h5")
        par = json.loads((Path(logf).parent / "parameters.json").read_text())
        lam = curve(Path(logf).read_text(), par["pressure"])
        mine = loading_rows(io.load_log(ours))
        mine = {k: mine[k] for k in ("eps_a", "q_p", "eps_v", "s1_p", "s2_p")}
        mine["eps_a"] = np.asarray(mine["eps_a"])
        end = min(float(lam["eps_a"][-1]), float(mine["eps_a"][-1]))
        # both curves over the common range
        mine = {k: np.asarray(v)[mine["eps_a"] <= end + 1e-9] for k, v in mine.items()}
        lam = {k: np.asarray(v)[lam["eps_a"] <= end + 1e-9] for k, v in lam.items()}
        run = Path(logf).parent / "run.json"
        # thermo's cpu restarts with every run command: the process CPU of `run`, else the summed loop times
        text = Path(logf).read_text()
        loops = sum(float(m) for m in re.findall(r"Loop time of ([0-9.eE+-]+) on", text))
        cpu = json.loads(run.read_text())["cpu_s"] if run.exists() else loops
        thin = max(1, lam["eps_a"].size // 400)  # the LAMMPS curve kept in the record, ~400 points
        rows.append({"label": label, "lammps": _windows(lam), "ours": _windows(mine), "end": end,
                     "lammps_cpu_s": cpu, "lammps_steps": int(lam["step"][-1]),
                     "lammps_curve": {k: lam[k][::thin] for k in ("eps_a", "q_p", "eps_v", "s1_p", "s2_p")}})
    lines = [f"# Triaxial test: LAMMPS against quasistatic (benchmarks/{STEM}.py)", "",
             f"{platform.platform()}, Python {platform.python_version()}.", "",
             "q/P: maximum of the curve smoothed over 0.01 of ε_a (at ε_a), mean over ε_a ≥ 0.2, means over "
             "windows of 0.05; lateral σ_aa/P − 1: mean / r.m.s.", ""]
    for r in rows:
        nb = len(r["lammps"][3])
        lines += [f"## {r['label']} (to ε_a = {r['end']:.3f}; LAMMPS {r['lammps_steps']} steps, {r['lammps_cpu_s']:.0f} s "
                  "CPU or loop time)", "",
                  "| code | max q/P (ε_a) | mean q/P, ε_a ≥ 0.2 | lateral mean / rms | " +
                  " | ".join(f"{0.05 * k:.2f}–{0.05 * (k + 1):.2f}" for k in range(nb)) + " |",
                  "|" + "---|" * (4 + nb)]
        for name in ("lammps", "ours"):
            mx, emx, late, bins, lm, lr = r[name]
            lines.append(f"| {name} | {mx:.3f} ({emx:.3f}) | {late:.3f} | {lm:+.1e} / {lr:.1e} | " +
                         " | ".join(f"{b:.3f}" for b in bins[:nb]) + " |")
        lines.append("")
    RESULTS.mkdir(parents=True, exist_ok=True)
    for name, text in ((f"{STEM}.md", "\n".join(lines) + "\n"), (f"{STEM}.json", io.strict_dumps(rows, indent=1))):
        with io.atomic_path(RESULTS / name) as tmp:
            tmp.write_text(text)
    print("\n".join(lines))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--packing", required=True)
    r.add_argument("--index", type=int, default=None)
    r.add_argument("--label", required=True)
    r.add_argument("--inertia", type=float, default=1e-3)
    r.add_argument("--to", type=float, default=0.3)
    r.add_argument("--lmp", default="lmp")
    r.add_argument("--out", default=str(Path(os.environ.get("QS_BENCH_CACHE", HERE / ".cache")) / "lammps_triaxial"))
    r.set_defaults(func=cmd_run)
    p = sub.add_parser("report")
    p.add_argument("runs", nargs="+", help="LABEL=LAMMPS_LOG:OURS.h5")
    p.set_defaults(func=cmd_report)
    args = ap.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
