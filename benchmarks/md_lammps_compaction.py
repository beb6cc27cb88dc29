"""CPU time of a compaction to the equilibrium tolerance: LAMMPS against quasistatic.md.

Usage:
    .venv/bin/python benchmarks/md_lammps_compaction.py --n 1000 --states D,A [--ours] [--seed 1]
        [--max-steps 3000000] [--tangential-damping 0] [--lmp lmp] [--out benchmarks/results/md_lammps_compaction]
    .venv/bin/python benchmarks/md_lammps_compaction.py --report      # rebuild the table from the recorded runs

Same system on both sides: N glass beads (quasistatic.packing.Material.glass(): E = 70 GPa,
ν = 0.3, ρ_s = 2500 kg/m³, d = 1 mm), the same initial granular gas as prepare_state (the
random_gas of the seed's gas stream, Φ = 0.30, with the same random velocities of r.m.s.
speed 0.3 d/τ_i), target P* = 10 kPa.  State D: μ0 = μ = 0.3 throughout; state A: the
frictionless assembly (μ = 0; the final switch to μ = 0.3 leaves an equilibrated frictionless
state in equilibrium, as in prepare_state).

LAMMPS side (29 Sep 2021, GRANULAR package, one process, OMP_NUM_THREADS=1), a
straightforward stress-controlled compaction written to match our settings:

* ``pair_style granular``, ``hertz/material E e ν``, tangential ``mindlin_rescale/force NULL 0 μ``
  (incremental Mindlin force, rescaled on unloading by a/a_old: our rule; no tangential
  damping, as ours; ``--tangential-damping X`` adds LAMMPS's tangential damping X × the normal
  one, which a plain-MD relaxation of a frictional packing needs: ours has FIRE instead) or
  ``linear_nohistory 0 0`` when μ = 0; ``damping tsuji``: LAMMPS's
  η = α √(m* k a) with k a = (4/3) E* a the secant stiffness equals our 2ζ √(m* K_N),
  K_N = 2E* a, for α = 2ζ √(3/2); the "restitution" argument e is the root of LAMMPS's
  polynomial α(e) (negative for ζ = 0.98: α beyond its value at e = 0);
* ``fix nve/sphere``; time step 0.04 τ_c at the 10 kPa overlap (τ_c = π √(m*/K_N), m* = m/2),
  skin 0.15 d, neighbour check every step;
* the cell: our isotropic controller, written as a loop of ``run 50`` chunks (an input-script
  ``label``/``jump`` loop) with ``fix deform ... variable`` setting L ← L (1 + r dt) every step;
  r = (P − P*)/(3 B τ) from the stress at the start of the chunk (kinetic part included, as
  ours), clamped to our rate caps (I = 0.05 while Φ < 0.5, then 1e-3; the cap is also the
  rate when B = 0, and while P < far_pressure P* as in ours); B the affine modulus, τ = ours
  floored like ours at twice the
  sound-crossing time at B; no other damping (LAMMPS has no FIRE for a history-dependent pair
  style); the compaction ends (logged) when |P/P* − 1| < 0.02 and E_kin/E_el < 1e-2 (our
  compact stop), the run when every criterion below holds, checked every chunk;
* criteria evaluated by LAMMPS: max |ΣF| and |ΣΓ| over grains with ≥ 2 contacts < 1e-4 ⟨F_N⟩
  (and ⟨F_N⟩⟨d⟩), |P/P* − 1| < 1e-4 (contact virial), kinetic energy of those grains < 1e-8 of
  (2/5) N_c k h̄^{5/2} (the Hertz energy at the mean overlap h̄, a lower bound of the stored
  energy: stricter than ours); the controller's affine modulus is N_c K_N(h̄) d²/(9V), ours
  Σ K_N l²/(9V) (equal spheres only).

The input is the library's (:func:`quasistatic.md.lammps.lammps_input`, the recipe of
``quasistatic prepare --engine lammps``) with ``--quench none`` by default: plain damped MD,
the protocol of the recorded runs (``--quench power``: the library's relaxation).  Since the
recipe moved there, the script also prints the power Σ F·v + Γ·ω as a 13th thermo column,
marks its stage in the COMPACTED/REACHED/STEPCAP lines, dumps angular velocities and writes the
state at the step cap; the law, damping, step, controller and criteria are those of the
recorded runs, so their numbers stand.  ``parameters`` no longer records ``pdamp``, ``bmod``
and ``tau_floor`` (estimates from a typical Φ and z that the script never used: the floor is
computed in the script).

The final LAMMPS state (``dump custom`` + ``dump local`` of the pair forces, full precision)
is read with ``loaders.read(..., forces=...)`` and checked by quasistatic's own
``equilibrium.equilibrium_report``; Φ and z* are computed by quasistatic.  CPU seconds: the
LAMMPS process (getrusage of the child: setup included), ours prepare_state's process
time (``--ours``).  Writes JSON and Markdown (with the LAMMPS input, machine, versions, load
average) to ``--out``.{json,md}; runs are appended to ``--out``_runs.jsonl and the table is
rebuilt from all of them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import cpu_model  # noqa: E402

from quasistatic.md import lammps as L  # noqa: E402

RESULTS = HERE / "results"
PRESSURE = 1e4
CHUNK = 50  # steps between updates of the strain rate and checks of the criteria
DIAMETER = 1e-3

LOGS = Path(os.environ.get("QS_BENCH_CACHE", HERE / ".cache")) / "lammps_compaction"
#: columns of the thermo lines: the library's; runs recorded before it printed the power
#: (column "pw") have 12 columns, the first ten the same
THERMO = L.THERMO


def thermo_history(text: str) -> np.ndarray:
    """Rows (k, 10) of the thermo lines of a compaction log: step, cpu, P, Ptot, phi, Baff,
    rate, Fres, Tres, Kin (both the library's 13-column lines and the earlier 12-column ones)."""
    rows = []
    for line in text.splitlines():
        parts = line.split()
        if len(parts) in (len(THERMO), len(THERMO) - 1) and parts[0].isdigit():
            try:
                rows.append([float(x) for x in parts[:10]])
            except ValueError:
                continue
    return np.array(rows).reshape(-1, 10)


def static_step(text: str, criteria: dict, pressure: float = PRESSURE):
    """First step from which force, torque and pressure criteria hold at every later check
    (the kinetic one aside), with the kinetic ratio then; (None, None) if never."""
    h = thermo_history(text)
    if not len(h):
        return None, None
    ok = ((h[:, 7] < criteria["force"]) & (h[:, 8] < criteria["torque"])
          & (np.abs(h[:, 2] / pressure - 1.0) < criteria["pressure"]))
    bad = np.nonzero(~ok)[0]
    first = 0 if not len(bad) else bad[-1] + 1
    if first >= len(h):
        return None, None
    return int(h[first, 0]), float(h[first, 9])


tsuji_restitution = L.tsuji_restitution  # md_lammps_triaxial.py uses the same mapping


# ------------------------------------------------------------------ LAMMPS input: the library's
#: friction of the assembly per recipe (prepare_state's STATES, D at μ); B and A end, as in
#: prepare_state, by switching to μ = 0.3, which leaves their equilibrated states in
#: equilibrium (the Coulomb cone only widens), so the LAMMPS run stops at the assembly
MU0 = {"A": 0.0, "B": 0.02, "D": 0.3}


def _stage(state: str, pressure: float = PRESSURE):
    from quasistatic.md import Settings
    from quasistatic.packing import Material

    mat = Material.glass()
    return L.stage_for(state, pressure, mat.law.with_friction(MU0[state]), Settings(), DIAMETER, mat.density,
                       dump="final")


def parameters(state: str, n: int, pressure: float = PRESSURE, tangential_damping: float = 0.0,
               quench: str = "none") -> dict:
    """The numbers of the LAMMPS input (quasistatic.md.lammps.stage_for: our Settings and the glass law)."""
    from quasistatic.md import Settings
    from quasistatic.packing import Material

    s = Settings()
    mat = Material.glass()
    st = _stage(state, pressure)
    m = mat.density * math.pi / 6.0 * DIAMETER**3
    alpha = 2.0 * st.zeta * math.sqrt(1.5)
    return {"state": state, "mu": st.mu, "zeta": st.zeta, "tangential_damping": float(tangential_damping),
            "quench": quench, "tsuji_alpha": alpha, "tsuji_e": L.tsuji_restitution(alpha), "E": mat.law.E,
            "nu": mat.law.nu, "density": mat.density, "d": DIAMETER, "mass": m,
            "inertial_time": math.sqrt(m / (pressure * DIAMETER)), "dt": st.dt, "skin": s.skin * DIAMETER,
            "rate_gas": st.rate_gas, "rate_dense": st.rate_dense, "phi_gas": s.phi_gas, "phi_dense": s.phi_dense,
            "far_pressure": st.far_pressure, "tau_set": st.tau,
            "hertz_k": 4.0 / 3.0 * mat.law.e_star * math.sqrt(0.25 * DIAMETER), "estar": mat.law.e_star,
            "pressure": pressure, "criteria": s.to_dict()["criteria"]}


def granular_setup(p: dict, data: str, tangential: str) -> str:
    """The LAMMPS lines that read ``data`` and set the Hertz–Mindlin law (E, ν, the Tsuji
    restitution of ``p``; ``tangential`` the tangential model), neighbours and integrator
    (md_lammps_triaxial.py's set-up; the compaction's is the library's)."""
    return f"""units si
atom_style sphere
boundary p p p
newton on
comm_modify vel yes
read_data {data}
pair_style granular
pair_coeff * * hertz/material {p['E']!r} {p['tsuji_e']!r} {p['nu']!r} {tangential} damping tsuji
neighbor {p['skin']!r} bin
neigh_modify delay 0 every 1 check yes
fix nve all nve/sphere
timestep {p['dt']!r}"""


def lammps_input(p: dict, data: str, max_steps: int) -> str:
    """The LAMMPS input of one compaction (quasistatic.md.lammps.lammps_input, paths relative to the run folder)."""
    from quasistatic.md import Settings
    from quasistatic.packing import Material

    mat = Material.glass()
    return L.lammps_input([_stage(p["state"], p["pressure"])], mat.law, DIAMETER, mat.density, Settings(), data=data,
                          max_steps=max_steps, quench=p.get("quench", "none"),
                          tangential_damping=p["tangential_damping"],
                          title=f"compaction to P* = {p['pressure']:g} Pa and static equilibrium (state {p['state']})")


def run_lammps(state: str, n: int, seed: int, max_steps: int, lmp: str, keep: Path | None = None,
               tangential_damping: float = 0.0, quench: str = "none") -> dict:
    """One LAMMPS compaction: returns the record (times, stages, final state checked by quasistatic)."""
    from quasistatic.backbone import coordination_backbone, rattlers
    from quasistatic.contacts import find_contacts
    from quasistatic.equilibrium import equilibrium_report
    from quasistatic.errors import LammpsError
    from quasistatic.md import Settings
    from quasistatic.packing import Material

    p = parameters(state, n, tangential_damping=tangential_damping, quench=quench)
    mat = Material.glass()
    law0 = mat.law.with_friction(p["mu"])
    gas, v = L.initial_gas(n, seed, law0, Settings(), mat, DIAMETER, PRESSURE)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        L.write_data(tmp / "gas.data", gas, v)
        text = lammps_input(p, "gas.data", max_steps)
        load0 = os.getloadavg()[0]
        stem = "final"
        try:
            lr = L.run_lammps(text, tmp, ranks=1, lmp=lmp)
            out, cpu, wall = lr.log, lr.cpu_seconds, lr.wall_seconds
        except LammpsError as err:  # the cap: the state there is recorded (its dump is written at the cap)
            if err.reason != "step_cap":
                raise
            out, cpu, wall, stem = err.run.log, err.run.cpu_seconds, err.run.wall_seconds, "capped"
        LOGS.mkdir(parents=True, exist_ok=True)
        (LOGS / f"log_{state}_N{n}_seed{seed}{'_td' if tangential_damping else ''}.lammps").write_text(out)
        if keep is not None:
            keep.mkdir(parents=True, exist_ok=True)
            (keep / f"in.compact_{state}_N{n}").write_text(text)
            (keep / f"log_{state}_N{n}.lammps").write_text(out)
        law = mat.law  # μ = 0.3: the final law of both recipes
        pack, _, _ = L.load_state(tmp, stem, law, p["density"])
    # stages: the compaction ends when |P/P* − 1| < 0.02 and E_kin/E_el < 1e-2 (ours), then equilibration
    cm = re.search(r"COMPACTED stage 1 step (\d+)", out)
    fin = re.search(r"(?:REACHED|STEPCAP) stage 1 step (\d+) (?:P (\S+) )?phi (\S+) Fres (\S+) Tres (\S+) Kin (\S+)",
                    out)
    if fin is None:  # the STEPCAP line orders its fields otherwise
        fin = re.search(r"STEPCAP stage 1 step (\d+) Fres (\S+) Tres (\S+) Perr (\S+) Kin (\S+) phi (\S+)", out)
        final = {"P": float("nan"), "packing_fraction": float(fin.group(6)), "force_residual": float(fin.group(2)),
                 "torque_residual": float(fin.group(3)), "kinetic_ratio": float(fin.group(5))}
    else:
        final = {"P": float(fin.group(2)), "packing_fraction": float(fin.group(3)),
                 "force_residual": float(fin.group(4)), "torque_residual": float(fin.group(5)),
                 "kinetic_ratio": float(fin.group(6))}
    reached = "REACHED stage 1" in out
    ver = re.search(r"LAMMPS \((.*)\)", out)
    rep = equilibrium_report(pack)
    c = find_contacts(pack)
    ratt = rattlers(c, pack.n, False)
    steps = int(fin.group(1))
    compacted = int(cm.group(1)) if cm else None
    stages = {"compact": {"steps": compacted}, "equilibrate": {"steps": steps - compacted if cm else None}}
    sstep, skin = static_step(out, p["criteria"])
    rec = {
        "code": "lammps", "lammps": ver.group(1) if ver else "unknown", "state": state, "n": n, "seed": seed,
        "cpu_s": cpu, "wall_s": wall, "steps": steps, "stages": stages,
        # CPU split in proportion to the steps (the same work per step)
        "cpu_s_by_stage": {k: cpu * s["steps"] / steps for k, s in stages.items() if s["steps"] is not None},
        "us_per_particle_step_cpu": cpu / (steps * n) * 1e6 if steps else None,
        "reached_lammps_criteria": reached,
        # from then on the force, torque and pressure criteria held at every check
        "static_criteria_step": sstep, "kinetic_ratio_at_static_step": skin,
        "lammps_final": final,
        "check": {"force_residual": rep.force_residual, "torque_residual": rep.torque_residual,
                  "pressure_Pa": rep.pressure, "pressure_error": rep.pressure / PRESSURE - 1.0,
                  "is_equilibrium_1e-4": bool(rep.is_equilibrium(1e-4) and abs(rep.pressure / PRESSURE - 1) < 1e-4),
                  "rattler_fraction": rep.rattler_fraction, "n_contacts": rep.n_contacts},
        "packing_fraction": pack.packing_fraction, "coordination_backbone": coordination_backbone(c, ratt),
        "parameters": p, "load_average_start": load0, "load_average_end": os.getloadavg()[0],
    }
    return rec


def run_ours(state: str, n: int, seed: int) -> dict:
    """prepare_state with the defaults: CPU seconds, steps, Φ, z*, independent check."""
    from quasistatic.md import prepare_state

    load0 = os.getloadavg()[0]
    t0 = time.process_time()
    pack, run = prepare_state(state, n=n, pressure=PRESSURE, seed=seed, progress=True, return_run=True)
    cpu = time.process_time() - t0
    log = run.log_arrays()
    # milestones, to set beside a LAMMPS run that stopped early: first step at Φ ≥ x, end of the compaction
    phi = log["packing_fraction"]
    milestones = {f"phi_{x:g}": (int(log["step"][np.argmax(phi >= x)]) if (phi >= x).any() else None)
                  for x in (0.4, 0.45, 0.48, 0.5, 0.55, 0.6)}
    milestones["compact_end"] = int(log["step"][log["phase"] == 0].max())
    return _ours_record(pack, state, seed, cpu, milestones, load0)


def ours_from_study(folder: Path, state: str, seed: int) -> dict:
    """Our side from a study file (``quasistatic study``): its first packing, with the CPU
    seconds of its preparation (``cpu_seconds``: over all processes; files made before that
    field existed carry only ``cpu_seconds_this_process``, which is the whole preparation
    only if it was not resumed: recorded as such)."""
    from quasistatic.io import load

    path = Path(folder) / f"{state}_seed{seed}.h5"
    pack = load(path, 0)
    m = pack.metadata
    key = "cpu_seconds" if "cpu_seconds" in m else "cpu_seconds_this_process"
    r = _ours_record(pack, state, seed, float(m[key]), None, None)
    r.update(source_file=str(path), cpu_field=key)
    return r


def _ours_record(pack, state: str, seed: int, cpu: float, milestones, load0) -> dict:
    from quasistatic.backbone import coordination_backbone, rattlers
    from quasistatic.contacts import find_contacts
    from quasistatic.equilibrium import equilibrium_report

    n = pack.n
    rep = equilibrium_report(pack)
    c = find_contacts(pack)
    ratt = rattlers(c, pack.n, False)
    return {"code": "quasistatic", "state": state, "n": n, "seed": seed, "cpu_s": cpu, "source": source_state(),
            "steps": int(pack.metadata["steps"]), "milestones": milestones, "packing_fraction": pack.packing_fraction,
            "coordination_backbone": coordination_backbone(c, ratt),
            "us_per_particle_step_cpu": cpu / (pack.metadata["steps"] * n) * 1e6,
            "check": {"force_residual": rep.force_residual, "torque_residual": rep.torque_residual,
                      "pressure_Pa": rep.pressure, "pressure_error": rep.pressure / PRESSURE - 1.0,
                      "is_equilibrium_1e-4": bool(rep.is_equilibrium(1e-4) and abs(rep.pressure / PRESSURE - 1) < 1e-4),
                      "rattler_fraction": rep.rattler_fraction, "n_contacts": rep.n_contacts},
            "load_average_start": load0, "load_average_end": os.getloadavg()[0] if load0 is not None else None}


def partial_run(path: Path) -> dict:
    """Summary of the thermo history of a LAMMPS compaction stopped before its end."""
    text = path.read_text()
    h = thermo_history(text)
    step, _ = static_step(text, parameters("D", 1000)["criteria"])
    last = h[-1]
    m = re.match(r"log_([AD])_N(\d+)_seed(\d+)", path.name)
    return {"log": path.name, "state": m.group(1), "n": int(m.group(2)), "seed": int(m.group(3)),
            "last_step": int(last[0]), "force_residual": float(last[7]),
            "torque_residual": float(last[8]), "pressure_error": float(last[2] / PRESSURE - 1.0),
            "kinetic": float(last[9]), "kinetic_min_last_half": float(h[len(h) // 2:, 9].min()),
            "packing_fraction": float(last[4]), "static_step": step,
            "compacted_step": int(m.group(1)) if (m := re.search(r"^COMPACTED step (\d+)", text, re.M)) else None}


def source_state() -> dict:
    """Commit of the working tree and whether quasistatic/md had uncommitted changes (the MD
    engine is what the timing measures)."""
    def git(*a):
        try:
            return subprocess.run(["git", *a], cwd=HERE.parent, capture_output=True, text=True).stdout.strip()
        except OSError:
            return None

    return {"commit": git("rev-parse", "--short", "HEAD"),
            "md_modified": bool(git("status", "--porcelain", "quasistatic/md"))}


# ------------------------------------------------------------------ report
def machine(lmp: str) -> dict:
    import numba

    import quasistatic

    try:
        head = subprocess.run([lmp, "-h"], capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"}).stdout
        m = re.search(r"Large-scale Atomic/Molecular Massively Parallel Simulator - (.*)", head)
        lver = m.group(1).strip() if m else "unknown"
    except OSError:
        lver = None
    return {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "quasistatic": quasistatic.__version__, "lammps": lver}


def markdown(doc: dict) -> str:
    m = doc["machine"]
    lines = ["# Compaction to the equilibrium tolerance: LAMMPS against quasistatic.md", "",
             f"Made by `benchmarks/md_lammps_compaction.py` ({m['cpu']}, {m['cores']} cores shared with other jobs; "
             f"LAMMPS {m['lammps']}, one process, OMP_NUM_THREADS=1; quasistatic {m['quasistatic']}, numba "
             f"{m['numba']}, one thread).  Glass beads, d = 1 mm, P* = 10 kPa, same initial gas on both sides "
             "(see the script's docstring for the LAMMPS protocol).  CPU seconds of the whole process; the load "
             "average (1 min) at the start and end of each run is shown because the cores are shared.  "
             "\"study file\": our side read from a `quasistatic study` file (the CPU seconds its preparation "
             "recorded; no load average).", "",
             "| code | state | N | seed | CPU s | steps | µs/particle-step | Φ | z* | force res. | torque res. | "
             "P/P* − 1 | equilibrium (quasistatic check) | load avg |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in doc["runs"]:
        ck = r["check"]
        td = r.get("parameters", {}).get("tangential_damping", 0.0)
        load = (f"{r['load_average_start']:.1f}–{r['load_average_end']:.1f}" if r.get("load_average_start") is not None
                else "-")
        code = r["code"] + (" (study file)" if r.get("source_file") else "")
        lines.append(
            f"| {code} | {r['state']}{f' (tangential damping ×{td:g})' if td else ''} | {r['n']} | {r['seed']} | "
            f"{r['cpu_s']:.0f} | {r['steps']} | "
            f"{r['us_per_particle_step_cpu']:.3f} | {r['packing_fraction']:.4f} | {r['coordination_backbone']:.3f} | "
            f"{ck['force_residual']:.1e} | {ck['torque_residual']:.1e} | {ck['pressure_error']:.1e} | "
            f"{'yes' if ck['is_equilibrium_1e-4'] else 'no'} | {load} |")
    lm = [r for r in doc["runs"] if r["code"] == "lammps"]
    if lm:
        lines += ["", "LAMMPS stages (steps, CPU s in proportion): compaction to |P/P* − 1| < 0.02 and "
                  "E_kin/E_el < 1e-2 (our compact stop), then to all the criteria:", "",
                  "| state | N | compact | equilibrate | all criteria (LAMMPS) | force, torque, pressure criteria held from "
                  "step (CPU s in proportion; E_kin/E_el then) |", "|---|---|---|---|---|---|"]
        for r in lm:
            st, cs = r["stages"], r["cpu_s_by_stage"]
            cells = " | ".join(f"{st[k]['steps']} ({cs[k]:.0f} s)" if st[k]["steps"] is not None else "not reached"
                               for k in ("compact", "equilibrate"))
            ss = r.get("static_criteria_step")
            static = (f"{ss} ({r['cpu_s'] * ss / r['steps']:.0f} s; {r['kinetic_ratio_at_static_step']:.1e})"
                      if ss is not None else "not reached")
            lines.append(f"| {r['state']} | {r['n']} | {cells} | "
                         f"{'reached' if r['reached_lammps_criteria'] else 'not reached in ' + str(r['steps']) + ' steps'} "
                         f"| {static} |")
    for pr in doc.get("partial_runs", []):
        lines += ["", f"Stopped LAMMPS run `{pr['log']}` (no final state, so no quasistatic check): "
                  f"{pr['last_step']} steps ("
                  + (f"compaction done at step {pr['compacted_step']}" if pr["compacted_step"] else "compaction not done")
                  + f"); at the end max |ΣF| / ⟨F_N⟩ = {pr['force_residual']:.1e}, torque "
                  f"{pr['torque_residual']:.1e}, P/P* − 1 = {pr['pressure_error']:.1e}, E_kin/E_el = {pr['kinetic']:.1e} "
                  f"(min {pr['kinetic_min_last_half']:.1e} over the second half of the run); "
                  f"Φ = {pr['packing_fraction']:.5f}; "
                  + (f"force, torque and pressure criteria held from step {pr['static_step']} on." if pr["static_step"]
                     else "force, torque and pressure criteria not all held at the end.")]
        for o in doc["runs"]:
            ms = o.get("milestones")
            if o["code"] != "quasistatic" or not ms or (o["state"], o["n"], o["seed"]) != (pr["state"], pr["n"], pr["seed"]):
                continue
            below = [x for x in (0.4, 0.45, 0.48, 0.5, 0.55, 0.6)
                     if x <= pr["packing_fraction"] and ms.get(f"phi_{x:g}")]
            lines += ["", "Ours on the same gas: " + (f"Φ ≥ {below[-1]:g} at step {ms[f'phi_{below[-1]:g}']}, " if below else "")
                      + f"compaction done at step {ms['compact_end']}, every criterion met at step {o['steps']}."]
    for r in lm[:2]:
        lines += ["", f"LAMMPS input (state {r['state']}, N = {r['n']}):", "", "```", r["input"].rstrip(), "```"]
    lines += ["", doc.get("notes", "").strip(), ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--states", default="D,A")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--ours", action="store_true", help="also run prepare_state (our side)")
    ap.add_argument("--ours-from", default=None, metavar="DIR",
                    help="our side from the study files DIR/<state>_seed<seed>.h5 instead of a new run")
    ap.add_argument("--no-lammps", action="store_true")
    ap.add_argument("--max-steps", type=int, default=3_000_000, help="cap of each press/berendsen stage")
    ap.add_argument("--lmp", default="lmp")
    ap.add_argument("--tangential-damping", type=float, default=0.0,
                    help="LAMMPS tangential damping, as a factor of the normal one (ours: none; default 0)")
    ap.add_argument("--quench", default="none", choices=L.QUENCHES,
                    help="relaxation of the LAMMPS run (quasistatic.md.lammps; default none: the plain damped MD "
                         "of the recorded runs)")
    ap.add_argument("--out", default=str(RESULTS / "md_lammps_compaction"))
    ap.add_argument("--report", action="store_true", help="rebuild json/md from the recorded runs only")
    args = ap.parse_args(argv)
    from quasistatic import io

    out = Path(args.out)
    runs_file = out.parent / (out.name + "_runs.jsonl")
    if not args.report:
        for state in [s.strip().upper() for s in args.states.split(",") if s.strip()]:
            if state not in MU0:
                raise SystemExit(f"--states: {', '.join(MU0)}, got {state} (C starts with A's assembly: "
                                 "its cost is bounded below by A's)")
            recs = []
            if not args.no_lammps:
                r = run_lammps(state, args.n, args.seed, args.max_steps, args.lmp,
                               tangential_damping=args.tangential_damping, quench=args.quench)
                r["input"] = lammps_input(r["parameters"], "gas.data", args.max_steps)
                recs.append(r)
            if args.ours:
                recs.append(run_ours(state, args.n, args.seed))
            if args.ours_from:
                recs.append(ours_from_study(Path(args.ours_from), state, args.seed))
            for r in recs:
                r["date"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
                print(f"{r['code']:>11s} {state} N={args.n}: CPU {r['cpu_s']:.1f} s, {r['steps']} steps, "
                      f"Phi {r['packing_fraction']:.4f}, z* {r['coordination_backbone']:.3f}, check {r['check']}",
                      flush=True)
                with open(runs_file, "a") as f:
                    f.write(json.dumps(r) + "\n")
    from quasistatic.vocabulary import current_names

    # runs recorded earlier name some quantities otherwise (phi, z_backbone): read under today's names
    runs = [current_names(json.loads(x)) for x in runs_file.read_text().splitlines() if x.strip()] \
        if runs_file.exists() else []
    for r in runs:  # runs recorded before the static step was computed: from their saved log
        if r["code"] == "lammps" and r.get("static_criteria_step") is None:
            for log in (LOGS / f"log_{r['state']}_N{r['n']}_seed{r['seed']}.lammps",
                        LOGS / f"log_{r['state']}_N{r['n']}_seed{r['seed']}.lammps.part"):
                if log.exists():
                    r["static_criteria_step"], r["kinetic_ratio_at_static_step"] = static_step(
                        log.read_text(), r["parameters"]["criteria"])
                    r["static_criteria_log"] = log.name
                    break
    doc = {"benchmark": "md_lammps_compaction", "machine": machine(args.lmp), "runs": runs,
           "partial_runs": [partial_run(f) for f in sorted(LOGS.glob("*_stopped.lammps.part"))]}
    notes = out.parent / (out.name + "_notes.md")
    if notes.exists():
        doc["notes"] = notes.read_text()
    with io.atomic_path(out.with_suffix(".json")) as tmp:
        Path(tmp).write_text(json.dumps(doc, indent=1) + "\n")
    with io.atomic_path(out.with_suffix(".md")) as tmp:
        Path(tmp).write_text(markdown(doc))
    print(f"-> {out.with_suffix('.json')}, {out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
