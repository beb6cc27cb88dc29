"""Recipes A–D and isotropic compression run by LAMMPS (``mpirun -np K lmp``).

The same system and protocol as :func:`quasistatic.md.prepare_state` and
:func:`quasistatic.md.compress_isotropic`, written as a LAMMPS input script for big
packings on many cores; the result is read back through :mod:`loaders` with its pair
forces and judged by quasistatic's own equilibrium criteria (docs/md.md §LAMMPS engine).

What the script does (every number from :class:`~quasistatic.md.Settings` and the law):

* ``pair_style granular``: ``hertz/material E e ν``, tangential ``mindlin_rescale/force``
  (incremental Mindlin spring, rescaled by a/a_old on unloading: our rule) with friction μ,
  or ``linear_nohistory 0 0`` in a run that is frictionless throughout; normal damping
  ``damping tsuji``, whose η = α √(m* k a) with the secant stiffness k a = (4/3) E* a
  equals our 2ζ √(m* K_N), K_N = 2 E* a, for α = 2ζ √(3/2); the "restitution" e given to
  LAMMPS is the root of its polynomial α(e) (below 0 for ζ = 0.98, which LAMMPS accepts).
  No tangential damping, as ours.
* ``fix nve/sphere``, time step dt_fraction × τ_c at the overlap carrying P⟨d⟩², skin and
  neighbour check every step as ours.
* The pressure controller: ours, as a ``fix deform`` with ``variable`` style driven by an
  input-script loop of 50-step chunks: L ← L (1 + r dt) every step, r = (P − P*)/(3 B τ)
  from the stress at the start of the chunk (kinetic part included, as ours), clamped to
  our rate caps (I_gas while Φ < phi_dense, then I; the cap while P < far_pressure P*),
  B the affine modulus N_c K_N(h̄) d²/(9V), τ floored at twice the sound-crossing time.
  ``fix deform`` rather than ``fix press/berendsen`` or ``fix nph``: it is the only one
  that takes the strain rate our controller computes (Berendsen scales by its own
  compressibility law; ``nph`` is a barostat with inertia that overshoots), so the
  compaction follows the same path of rates as ours.
* The relaxation (FIRE has no LAMMPS counterpart for a history-dependent pair style):
  once compacted (|P/P* − 1| < 0.02, E_kin/E_el < 1e-2: our compact stop), after every
  chunk the power Σ F·v + Γ·ω is computed and, when negative, every velocity and angular
  velocity is set to zero — FIRE's quench without its velocity mixing.  Measured on the
  same D gas at N = 1000 (benchmarks/results/lammps_engine.md, "Relaxation"; plain damped
  MD: md_lammps_compaction.md): plain damped MD did not reach E_kin/E_el < 1e-8 in 1e6
  steps, with or without LAMMPS's tangential damping; the power quench met all our criteria
  in 148 900 steps (39 CPU s), 13 700 of them after the compaction; with tangential damping
  added, 164 350 (43 s); ``fix viscous`` had not at its 400 000-step cap.  So a stage with
  friction relaxes by the power quench without tangential damping: the fastest, and our
  damping exactly.  A frictionless stage (A's assembly) relaxes by plain damped MD: there the
  quench interrupts the creep that settles the assembly (N = 4000: plain damping met the
  criteria 536 350 steps after the compaction, the quench had not 1.4e6 steps after it;
  benchmarks/results/lammps_engine.md).  ``QUENCH = "auto"`` is that rule.
* The script stops when its own estimates of our criteria hold (max |ΣF| and |ΣΓ| over
  grains with ≥ 2 contacts, |P/P* − 1| from the contact virial, E_kin over a lower bound of
  the stored energy: each at least as strict as ours) and prints ``STEPCAP`` when its loop
  of ``max_steps`` ends first.  Only those decide when to stop: the state read back is
  judged by :func:`quasistatic.equilibrium.equilibrium_report` and our kinetic ratio.

State C (A's frictionless assembly dilated ×1.005, mixed by frictionless undamped
collisions at constant volume, velocities zeroed, recompressed with μ) is the same
sequence of phases; its mixing velocities come from LAMMPS's generator (``velocity
create``, Gaussian, zero momentum) at our mixing speed, not from our seed's stream.
"""

from __future__ import annotations

import math
import numbers
import os
import re
import resource
import shutil
import signal
import subprocess
import tempfile
import threading
import time as _time
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import ConvergenceError, InputError, LammpsError, MissingDependencyError

#: steps between updates of the strain rate, quench tests and checks of the criteria
CHUNK = 50
#: relaxation of the equilibration stages: "power" (zero all velocities when Σ F·v + Γ·ω < 0),
#: "viscous" (fix viscous), "none" (plain damped MD), "auto" (power in a stage with friction,
#: none in a frictionless one: the quench keeps a frictionless creep from settling, see above)
QUENCHES = ("auto", "power", "viscous", "none")
QUENCH = "auto"


def stage_quench(quench: str, stage: Stage) -> str:
    """The relaxation ``quench`` (:data:`QUENCHES`) resolved for ``stage``."""
    if quench == "auto":
        return "power" if stage.mu > 0 else "none"
    return quench
#: columns of the thermo lines the script prints (one per chunk)
THERMO = ("step", "cpu", "P", "Ptot", "phi", "Baff", "rate", "Fres", "Tres", "Kin", "pw", "loose", "done")
#: lines of the LAMMPS log quoted in an error
LOG_TAIL = 15
#: friction of the assembly per recipe (prepare_state's STATES; D: the final μ)
MU0 = {"A": 0.0, "B": 0.02, "C": 0.0}
#: LAMMPS's restitution → Tsuji coefficient polynomial (pair granular, damping tsuji)
_TSUJI = (1.2728, -4.2783, 11.087, -22.348, 27.467, -18.022, 4.8218)


def tsuji_alpha(e: float) -> float:
    """LAMMPS's Tsuji damping coefficient α for the restitution argument ``e``."""
    return sum(c * e**k for k, c in enumerate(_TSUJI))


def tsuji_restitution(alpha: float) -> float:
    """The e for which LAMMPS's polynomial gives ``alpha`` (bisection on [-1, 1], decreasing)."""
    lo, hi = -1.0, 1.0
    if not tsuji_alpha(hi) <= alpha <= tsuji_alpha(lo):
        raise InputError(f"tsuji damping coefficient {alpha} outside LAMMPS's polynomial range on [-1, 1] "
                         "(zeta too large for damping tsuji)")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if tsuji_alpha(mid) > alpha:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def zeta_restitution(zeta: float) -> float:
    """LAMMPS's restitution argument of ``damping tsuji`` for our damping ratio ζ."""
    return tsuji_restitution(2.0 * zeta * math.sqrt(1.5))


# ------------------------------------------------------------------ stages
@dataclass(frozen=True)
class Stage:
    """One pressure-controlled phase of the script (compaction, then relaxation to equilibrium).

    pressure (Pa) target; mu friction; zeta normal damping ratio; dt (s) time step;
    rate_gas, rate_dense (1/s) rate caps below / above Φ = phi_dense; tau (s) controller
    response time before its floor; far_pressure (fraction of P*) below which the rate is the
    cap; quench_from_start: relax from the first chunk (a dense start) rather than after
    the compaction; dump: file stem of the state written when it ends (None: none);
    mix (s): before the stage, dilate ×``dilation``, mix frictionless for this time (0: no
    mixing) at speed ``mix_speed`` (m/s).
    """

    name: str
    pressure: float
    mu: float
    zeta: float
    dt: float
    rate_gas: float
    rate_dense: float
    tau: float
    far_pressure: float
    quench_from_start: bool = False
    dump: str | None = None
    mix: float = 0.0
    mix_speed: float = 0.0
    dilation: float = 1.0


def _grain(diameter: float, density: float) -> tuple[float, float]:
    """Mass (kg) of a grain of ``diameter`` (m) and ``density`` (kg/m³), and its Hertz
    prefactor k_h's square-root radius factor (√(R*) for equal spheres, m^½)."""
    return density * math.pi / 6.0 * diameter**3, math.sqrt(0.25 * diameter)


def stage_for(name: str, pressure: float, law, settings, diameter: float, density: float, *,
              zeta: float | None = None, compaction: bool = True, **extra) -> Stage:
    """A :class:`Stage` at ``pressure`` (Pa) with the friction of ``law`` and our Settings:
    time step at the overlap carrying P d², rate caps I/τ_i, τ of the frictional or
    frictionless phases, damping ζ (``zeta`` overrides)."""
    from ..laws import is_frictionless

    frictionless = is_frictionless(law)
    m, srs = _grain(diameter, density)
    ti = math.sqrt(m / (pressure * diameter))
    kh = 4.0 / 3.0 * law.e_star * srs
    h = (pressure * diameter * diameter / kh) ** (2.0 / 3.0)
    kn = 2.0 * law.e_star * srs * math.sqrt(h)
    dt = settings.dt_fraction * math.pi * math.sqrt(0.5 * m / kn)
    z = (settings.zeta if frictionless else settings.zeta_frictional) if zeta is None else zeta
    tau = (settings.tau if frictionless else settings.tau_frictional) * ti
    return Stage(name, float(pressure), float(law.mu), float(z), dt,
                 (settings.inertia_gas if compaction else settings.inertia) / ti, settings.inertia / ti, tau,
                 settings.far_pressure if compaction else 0.0, **extra)


# ------------------------------------------------------------------ input writer
def pair_coeff(law, zeta: float, mu: float, history: bool, tangential_damping: float = 0.0) -> str:
    """The ``pair_coeff`` line of the Hertz–Mindlin law with friction ``mu``, normal damping
    ratio ``zeta`` (0: none); ``history``: a Mindlin spring even at μ = 0 (a later stage
    has friction: LAMMPS keeps the contact history only if the first pair style has one)."""
    if mu > 0 or history:
        tang = f"tangential mindlin_rescale/force NULL {float(tangential_damping)!r} {float(mu)!r}"
    else:
        tang = "tangential linear_nohistory 0.0 0.0"
    if zeta > 0:
        damp, e = "tsuji", zeta_restitution(zeta)
    else:  # undamped (the mixing of C): velocity damping with coefficient 0
        damp, e = "velocity", 0.0
    return f"pair_coeff * * hertz/material {float(law.E)!r} {e!r} {float(law.nu)!r} {tang} damping {damp}"


def lammps_input(stages, law, diameter: float, density: float, settings, *, data: str = "start.data",
                 max_steps: int, quench: str = QUENCH, tangential_damping: float = 0.0, seed: int = 1,
                 title: str = "") -> str:
    """The LAMMPS input script running ``stages`` in turn from the data file ``data``
    (paths relative to the run folder); ``max_steps`` caps each stage.  ``law`` gives E, ν
    (each stage its μ); ``settings`` the criteria and skin."""
    if quench not in QUENCHES:
        raise InputError(f"quench must be one of {', '.join(QUENCHES)}, got {quench!r}")
    if not stages:
        raise InputError("lammps_input: no stage")
    c = settings.criteria
    d = float(diameter)
    m, srs = _grain(d, density)
    kh = 4.0 / 3.0 * law.e_star * srs
    history = any(s.mu > 0 for s in stages)
    s0 = stages[0]
    out = [f"# {title or 'compaction to static equilibrium'}",
           "# written by quasistatic.md.lammps (docs/md.md: LAMMPS engine)",
           "units si", "atom_style sphere", "boundary p p p", "newton on", "comm_modify vel yes",
           f"read_data {data}", "pair_style granular",
           pair_coeff(law, s0.zeta, s0.mu, history, tangential_damping),
           f"neighbor {settings.skin * d!r} bin", "neigh_modify delay 0 every 1 check yes",
           "fix nve all nve/sphere", f"timestep {s0.dt!r}", "",
           f"variable Pt equal {s0.pressure!r}",
           "compute p all pressure NULL virial", "variable P equal c_p",
           f"variable phi equal (count(all)*PI/6*{d!r}^3)/vol",
           "compute cnt all contact/atom",
           "compute ids all property/local patom1 patom2 cutoff radius",
           "compute fn all pair/local force cutoff radius",
           "compute ft all pair/local p1 p2 p3 cutoff radius",
           "compute del all pair/local p10 p11 p12 cutoff radius",
           "# mean normal force as sum / count: the average of an empty list (a gas) is NaN",
           "compute fns all reduce sum c_fn", "compute nc all reduce sum c_cnt",
           "variable fnm equal abs(c_fns)/(0.5*c_nc+1e-300)  # damping can make a sum of few pairs negative",
           "# mean overlap of the touching pairs: the affine modulus and stored energy from the geometry, as ours",
           "compute dl all pair/local dist cutoff radius", "compute dave all reduce ave c_dl",
           f"variable hm equal ({d!r}-c_dave)*(c_dave>0)",
           "compute tq all property/atom tqx tqy tqz", "compute om all property/atom omegax omegay omegaz",
           "compute rad all property/atom radius",
           "variable act atom c_cnt>=2",
           "variable fres atom v_act*sqrt(fx*fx+fy*fy+fz*fz)",
           "variable tres atom v_act*sqrt(c_tq[1]^2+c_tq[2]^2+c_tq[3]^2)",
           "variable kact atom v_act*0.5*mass*(vx*vx+vy*vy+vz*vz+0.4*c_rad*c_rad*(c_om[1]^2+c_om[2]^2+c_om[3]^2))",
           "# power of the forces and torques: the quench zeroes every velocity when it is negative",
           "variable pwa atom fx*vx+fy*vy+fz*vz+c_tq[1]*c_om[1]+c_tq[2]*c_om[2]+c_tq[3]*c_om[3]",
           "compute res all reduce max v_fres v_tres", "compute kin all reduce sum v_kact",
           "compute pwr all reduce sum v_pwa",
           "variable pw equal c_pwr",
           "variable Fres equal c_res[1]/(v_fnm+1e-300)",
           f"variable Tres equal c_res[2]/(v_fnm*{d!r}+1e-300)",
           f"variable eel equal 0.4*(c_nc/2)*{kh!r}*v_hm^2.5",
           "variable Kin equal c_kin/(v_eel+1e-300)",
           "variable Perr equal abs(v_P/v_Pt-1)",
           "variable loose equal (v_Perr<0.02)&&(v_Kin<1e-2)",
           f"variable done equal (v_Fres<{c.force!r})&&(v_Tres<{c.torque!r})&&(v_Perr<{c.pressure!r})"
           f"&&(v_Kin<{c.kinetic!r})",
           "compute ptot all pressure thermo_temp", "variable Ptot equal c_ptot",
           f"variable Baff equal (c_nc/2)*2*{law.e_star!r}*sqrt({0.25 * d!r}*v_hm)*{d!r}^2/(9*vol)",
           "variable tfl equal 2*vol^(1.0/3.0)*sqrt(mass(all)/vol/(v_Baff+1e-30))"]
    out += _stage_variables(s0)
    out += ["variable tau equal v_tset*(v_tset>=v_tfl)+v_tfl*(v_tfl>v_tset)",
            f"variable cap equal (v_phi<{settings.phi_dense!r})*v_rgas+(v_phi>={settings.phi_dense!r})*v_rdense",
            "variable r0 equal (v_Ptot-v_Pt)/(3*(v_Baff+1e-30)*v_tau)",
            "# with no load-bearing contact (B = 0) the clamp gives the cap, as in our controller",
            "variable rc equal v_r0*(abs(v_r0)<=v_cap)+v_cap*(v_r0>v_cap)-v_cap*(v_r0<-v_cap)",
            "variable far equal v_P<v_farP*v_Pt",
            "variable rate equal v_far*(-v_cap)+(1-v_far)*v_rc",
            "thermo_style custom step cpu v_P v_Ptot v_phi v_Baff v_rate v_Fres v_Tres v_Kin v_pw v_loose v_done",
            f"thermo {CHUNK}", "thermo_modify norm no flush yes", ""]
    n_chunks = max(1, int(math.ceil(max_steps / CHUNK)))
    for k, st in enumerate(stages, 1):
        out += _stage_block(k, st, stages[k - 2] if k > 1 else None, law, history, tangential_damping,
                            n_chunks, quench, m, seed)
    out += ["label finish", 'print "FINISHED"', ""]
    return "\n".join(out)


def _stage_variables(st: Stage) -> list[str]:
    return [f"variable Pt equal {st.pressure!r}", f"variable rgas equal {st.rate_gas!r}",
            f"variable rdense equal {st.rate_dense!r}", f"variable tset equal {st.tau!r}",
            f"variable farP equal {st.far_pressure!r}"]


def _stage_block(k: int, st: Stage, prev: Stage | None, law, history: bool, td: float, n_chunks: int,
                 quench: str, m: float, seed: int) -> list[str]:
    quench = stage_quench(quench, st)
    out = [f"# ---- stage {k}: {st.name} (P* = {st.pressure:g} Pa, mu = {st.mu:g}, relaxation {quench})",
           f"print 'STAGE {k} Pt {st.pressure!r}'"]
    if prev is not None:
        out += ["unfix def"] + _stage_variables(st)
    if st.mix > 0:
        # state C: homothety (all contacts open), frictionless undamped collisions at constant
        # volume from random velocities of r.m.s. speed mix_speed, then at rest
        kb = 1.380649e-23
        temp = m * st.mix_speed**2 / (3.0 * kb)  # (3/2) k T = (1/2) m <v²>, translational
        nmix = int(math.ceil(st.mix / st.dt))
        s = st.dilation
        out += [f"change_box all x scale {s!r} y scale {s!r} z scale {s!r} remap",
                pair_coeff(law, 0.0, 0.0, history, td), f"timestep {st.dt!r}",
                f"velocity all create {temp!r} {seed + 1} dist gaussian mom yes rot no",
                "set group all omega 0.0 0.0 0.0",
                f"print 'MIXING stage {k} steps {nmix}'",
                f"run {nmix}",
                "velocity all set 0.0 0.0 0.0", "set group all omega 0.0 0.0 0.0"]
    if prev is not None:
        out += [pair_coeff(law, st.zeta, st.mu, history, td), f"timestep {st.dt!r}"]
    out += ["run 0", "# cell: L <- L (1 + r dt) every step, r held for a chunk (from the stress at its start)",
            "variable rnow equal ${rate}", "variable L0 equal $(lx)",
            "variable dL equal (lx-v_L0)+lx*v_rnow*dt", "variable vL equal lx*v_rnow",
            "fix def all deform 1 x variable v_dL v_vL y variable v_dL v_vL z variable v_dL v_vL remap x",
            "run 0  # set-up with the fix: the chunks skip it (fix deform's reference box is this one)",
            f"variable q{k} equal {1 if st.quench_from_start else 0}"]
    quench_on = [f"variable q{k} equal 1"]
    if quench == "viscous":
        # damping time: the sound-crossing time of the cell at the affine modulus (its slowest modes)
        out += [f"variable gam equal {m!r}/(0.5*v_tfl+1e-300)"]
        if st.quench_from_start:
            out += ["fix visc all viscous ${gam}"]
        quench_on += ["fix visc all viscous ${gam}"]
    qcmd = " ".join(f'"{x}"' for x in quench_on)
    out += [f"variable c{k} loop {n_chunks}", f"label loop{k}", f"run {CHUNK} pre no post no",
            "variable rnow equal ${rate}",
            f'if "${{q{k}}} == 0 && ${{loose}} == 1" then "print \'COMPACTED stage {k} step $(step)\'" {qcmd}',
            f'if "${{done}} == 1" then "jump SELF end{k}"']
    if quench == "power":
        out += [f'if "${{q{k}}} == 1 && ${{pw}} < 0" then "velocity all set 0.0 0.0 0.0" '
                '"set group all omega 0.0 0.0 0.0"']
    out += [f"next c{k}", f"jump SELF loop{k}",
            f"print 'STEPCAP stage {k} step $(step) Fres $(v_Fres:%.3e) Tres $(v_Tres:%.3e) "
            f"Perr $(v_Perr:%.3e) Kin $(v_Kin:%.3e) phi $(v_phi:%.6f)'",
            # the state at the cap, for a caller that keeps the folder (an error otherwise)
            *_dump_lines("capped"), "jump SELF finish", f"label end{k}"]
    if quench == "viscous":
        out += ["unfix visc"]
    out += [f"print 'REACHED stage {k} step $(step) P $(v_P:%.10g) phi $(v_phi:%.10g) Fres $(v_Fres:%.4e) "
            f"Tres $(v_Tres:%.4e) Kin $(v_Kin:%.4e)'"]
    if st.dump:
        out += _dump_lines(st.dump)
    return out


def _dump_lines(stem: str) -> list[str]:
    return [f"dump d1 all custom 1 {stem}.dump id type radius mass x y z vx vy vz omegax omegay omegaz "
            "fx fy fz tqx tqy tqz",
            "dump_modify d1 format float %.17g",
            f"dump d2 all local 1 {stem}.local c_ids[1] c_ids[2] c_fn c_ft[1] c_ft[2] c_ft[3] c_del[1] c_del[2] c_del[3]",
            "dump_modify d2 format float %.17g",
            "run 0 post no", "undump d1", "undump d2"]


# ------------------------------------------------------------------ data file
def write_data(path: Path, packing, velocities=None) -> None:
    """LAMMPS data file of ``packing`` (loaders' writer), plus a Velocities section (m/s)."""
    import loaders

    loaders.write(path, packing, format="lammps_data")
    if velocities is not None:
        with open(path, "a") as f:
            f.write("\nVelocities\n\n")
            for k, (a, b, c) in enumerate(np.asarray(velocities, dtype=float)):
                f.write(f"{k + 1} {float(a)!r} {float(b)!r} {float(c)!r} 0 0 0\n")


def initial_gas(n: int, seed: int, law, settings, material, diameter: float, pressure: float):
    """The gas and velocities prepare_state starts from (its seed's gas stream): (Packing, (n, 3) m/s)."""
    from .protocol import random_gas

    rng_gas, _ = (np.random.default_rng(x) for x in np.random.SeedSequence(seed).spawn(2))
    gas = random_gas(n, settings.phi_gas, diameter, rng_gas, material.density, law)
    v = np.zeros((n, 3))
    if settings.gas_speed > 0:
        m = material.density * math.pi / 6.0 * diameter**3
        ti = math.sqrt(m / (pressure * diameter))
        v = rng_gas.normal(size=(n, 3))
        v -= v.mean(axis=0)
        v *= settings.gas_speed * diameter / ti / math.sqrt(np.mean(np.sum(v * v, axis=1)))
    return gas, v


# ------------------------------------------------------------------ runner
@dataclass
class LammpsRun:
    """A finished LAMMPS process: folder, log text, version, ranks, CPU (s, over all
    ranks: the children's rusage), wall (s), load average (1 min) at start and end."""

    folder: Path
    log: str
    version: str
    ranks: int
    cpu_seconds: float
    wall_seconds: float
    load_average: tuple


def find_executables(lmp: str | None, ranks: int) -> list[str]:
    """The command prefix running LAMMPS on ``ranks`` processes; MissingDependencyError naming
    the package to install when ``lmp`` (default ``lmp`` on PATH) or ``mpirun`` is missing."""
    exe = shutil.which(lmp or "lmp")
    if exe is None:
        raise MissingDependencyError(
            f"LAMMPS executable {lmp or 'lmp'!r} not found: install the Debian package lammps "
            "(apt-get install lammps; the README set-up does) or give its path with --lmp")
    if ranks == 1:  # one process needs no launcher (MPI starts as a singleton)
        return [exe]
    mpirun = shutil.which("mpirun")
    if mpirun is None:
        raise MissingDependencyError(
            f"mpirun not found (needed for {ranks} ranks): install the Debian package openmpi-bin "
            "(apt-get install openmpi-bin; the README set-up does), or run with --ranks 1")
    # unbound ranks: OpenMPI binds each rank to a core by default, and on cores shared with
    # other work a rank bound to a busy core stalls every rank waiting for it (measured: a
    # 2-rank run 20 times slower under load than unbound)
    cmd = [mpirun, "-np", str(ranks), "--bind-to", "none"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd.append("--allow-run-as-root")  # OpenMPI refuses root otherwise
    if ranks > (os.cpu_count() or 1):
        cmd.append("--oversubscribe")  # more ranks than cores: OpenMPI refuses unless told
    return cmd + [exe]


def check_ranks(ranks, label: str = "ranks") -> int:
    """``ranks`` as an integer >= 1 (InputError naming ``label`` otherwise)."""
    if isinstance(ranks, bool) or not isinstance(ranks, numbers.Integral) or ranks < 1:
        raise InputError(f"{label} must be an integer >= 1, got {ranks!r}")
    return int(ranks)


def log_tail(text: str, lines: int = LOG_TAIL) -> str:
    """The last ``lines`` non-empty lines of a LAMMPS log."""
    rows = [x for x in text.splitlines() if x.strip()]
    return "\n".join(rows[-lines:])


def thermo_history(text: str) -> np.ndarray:
    """Rows (k, len(THERMO)) of the thermo lines of a log (columns :data:`THERMO`)."""
    rows = []
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == len(THERMO) and parts[0].isdigit():
            try:
                rows.append([float(x) for x in parts])
            except ValueError:
                continue
    return np.array(rows).reshape(-1, len(THERMO))


def run_lammps(text: str, folder: Path, *, ranks: int = 1, lmp: str | None = None, progress=None,
               wall_limit: float | None = None) -> LammpsRun:
    """Run the input ``text`` in ``folder`` (holding its data file) on ``ranks`` MPI
    processes.  LammpsError with the log's last lines when LAMMPS exits non-zero, hits its
    step cap or runs past ``wall_limit`` seconds (then stopped); ``progress``: an
    md.Progress whose note() gets one status line every few seconds."""
    ranks = check_ranks(ranks)
    cmd = find_executables(lmp, ranks) + ["-in", "in.lammps", "-log", "log.lammps"]
    folder = Path(folder)
    (folder / "in.lammps").write_text(text)
    env = dict(os.environ, OMP_NUM_THREADS="1",
               # shared-memory transport without cross-memory attach, which containers often forbid
               OMPI_MCA_btl_vader_single_copy_mechanism="none",
               # a rank waiting for another yields its core rather than spinning: on cores shared
               # with other work a spinning rank starves the one it waits for
               OMPI_MCA_mpi_yield_when_idle="1")
    load0 = os.getloadavg()[0]
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = _time.perf_counter()
    proc = None
    try:
        with _terminate_as_interrupt():  # from before the start: a signal never finds LAMMPS unwatched
            try:
                proc = subprocess.Popen(cmd, cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                        text=True, env=env)
            except OSError as exc:
                raise LammpsError(f"cannot start LAMMPS ({' '.join(cmd)}): {exc}", reason="start") from None
            screen, stopped = _follow(proc, progress, wall_limit, t0)
    except BaseException:
        # interrupted (Ctrl-C, SIGTERM) or failed while following: stop LAMMPS, then let the
        # caller remove the run folder
        if proc is None:
            raise
        proc.terminate()  # mpirun passes it on to its ranks (a SIGKILL it could not)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        raise
    rc = proc.wait()
    wall = _time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    logf = folder / "log.lammps"
    log = logf.read_text(errors="replace") if logf.exists() else ""
    text_out = log if log.strip() else "".join(screen)
    if stopped:
        raise LammpsError(f"LAMMPS stopped after {wall:.0f} s, past the wall-time limit of {wall_limit:g} s; "
                          "last lines of the log:\n" + log_tail(text_out), reason="wall_limit",
                          log_tail=log_tail(text_out))
    if rc != 0:
        extra = "" if log.strip() else " (no log.lammps written)"
        raise LammpsError(f"LAMMPS exited with status {rc}{extra}; last lines of its output:\n"
                          + log_tail(_merge(log, screen)), reason="exit", log_tail=log_tail(_merge(log, screen)))
    ver = re.search(r"^LAMMPS \((.*)\)", text_out, re.M)
    run = LammpsRun(folder, text_out, ver.group(1) if ver else "unknown", ranks, cpu, wall,
                    (load0, os.getloadavg()[0]))
    m = re.search(r"^STEPCAP stage (\d+) step (\d+)(.*)$", text_out, re.M)
    if m:
        tail = log_tail(text_out[:m.end()])  # up to the cap (what follows is the dump of the state there)
        err = LammpsError(f"LAMMPS stage {m.group(1)} hit its step cap at step {m.group(2)} without meeting the "
                          f"criteria ({m.group(3).strip()}); raise --max-inertial-times; the log up to the cap:\n"
                          + tail, reason="step_cap", log_tail=tail)
        err.run = run  # times and log of the run that hit the cap (its state: capped.dump, .local)
        raise err
    if "FINISHED" not in text_out:
        raise LammpsError("LAMMPS ended without finishing its script; last lines of the log:\n" + log_tail(text_out),
                          reason="incomplete", log_tail=log_tail(text_out))
    return run


def _follow(proc, progress, wall_limit, t0) -> tuple[list, bool]:
    """Read LAMMPS's screen output to its end: one status line to ``progress`` every few
    seconds; terminate it past ``wall_limit`` seconds.  (lines, stopped)."""
    screen = []
    last = -math.inf
    target = None
    stopped = False
    for line in proc.stdout:
        screen.append(line)
        if wall_limit is not None and not stopped and _time.perf_counter() - t0 > wall_limit:
            proc.terminate()  # mpirun passes SIGTERM on to its ranks
            stopped = True
        if progress is None or not progress.enabled:
            continue
        m = re.match(r"STAGE \d+ Pt (\S+)", line.strip())
        if m:
            target = _float(m.group(1))
        parts = line.split()
        now = _time.monotonic()
        if len(parts) == len(THERMO) and parts[0].isdigit() and now - last >= progress.interval:
            last = now
            v = {k: _float(x) for k, x in zip(THERMO, parts)}
            pr = f"{v['P'] / target:9.6f}" if target else f"{v['P']:.4g} Pa"
            progress.note(f"[lammps {now - progress._t0:7.1f}s] step {parts[0]:>9s}  P/P*={pr}  "
                          f"Phi={v['phi']:.5f}  |F|res={v['Fres']:8.2e}  |T|res={v['Tres']:8.2e}  "
                          f"Ek/Eel={v['Kin']:8.1e}")
    return screen, stopped


@contextmanager
def _terminate_as_interrupt():
    """SIGTERM raised as KeyboardInterrupt while LAMMPS runs (main thread only), so that the
    run is stopped and its folder removed rather than left behind by a killed Python."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _merge(log: str, screen: list) -> str:
    """The log, followed by what the process printed that the log does not hold (MPI errors)."""
    s = "".join(screen)
    if not log.strip():
        return s
    # a set: a long run's log has millions of lines (a substring search per line would not end)
    known = set(log.splitlines())
    extra = [x for x in s.splitlines()[-10 * LOG_TAIL:] if x.strip() and x not in known]
    return log + ("\n" + "\n".join(extra) if extra else "")


def _float(x: str) -> float:
    try:
        return float(x)
    except ValueError:
        return math.nan


# ------------------------------------------------------------------ reading back and checking
def load_state(folder: Path, stem: str, law, density: float):
    """The Packing of ``stem``.dump / ``stem``.local (pair forces), and its velocities
    and angular velocities (N, 3) (m/s, 1/s), rows in atom-id order."""
    import loaders
    from loaders.lammps_dump import read_frame

    dump, local = Path(folder) / f"{stem}.dump", Path(folder) / f"{stem}.local"
    for f in (dump, local):
        if not f.exists():
            raise LammpsError(f"LAMMPS finished without writing {f.name}", reason="output")
    pack = loaders.read(dump, forces=local, law=law, density=density)
    _, af = read_frame(dump)
    return pack, af.vectors.get("velocity"), af.vectors.get("omega")


def check_state(pack, v, w, target: float) -> dict:
    """Our criteria on a state read back: force, torque residuals (equilibrium_report),
    P/P* − 1 (contact stress), kinetic E_kin(non-rattlers)/E_elastic, and Φ, z, z*, x0."""
    from ..backbone import coordination_backbone, rattlers
    from ..contacts import find_contacts, reduced_radius
    from ..equilibrium import equilibrium_report
    from ..laws import is_frictionless

    c = find_contacts(pack)
    ratt = rattlers(c, pack.n, is_frictionless(pack.material.law))
    rep = equilibrium_report(pack, c)
    law = pack.material.law
    rstar = reduced_radius(pack.radii[c.i], pack.radii[c.j])
    kt = np.asarray(law.tangential_stiffness(c.overlap, rstar), dtype=float)
    ft2 = np.einsum("ij,ij->i", c.tangential_force, c.tangential_force)
    eel = float(np.sum(law.normal_energy(c.overlap, rstar)) + np.sum(np.where(kt > 0, 0.5 * ft2 / np.where(
        kt > 0, kt, 1.0), 0.0)))
    act = ~ratt
    m = pack.material.density * 4.0 / 3.0 * math.pi * pack.radii**3
    ek = 0.0
    if v is not None:
        ek += 0.5 * float(np.sum(m[act, None] * v[act] ** 2))
    if w is not None:
        ek += 0.5 * float(np.sum((0.4 * m * pack.radii**2)[act, None] * w[act] ** 2))
    kin = ek / eel if eel > 0 else (0.0 if ek == 0 else math.inf)
    return {"force": rep.force_residual, "torque": rep.torque_residual, "pressure": rep.pressure / target - 1.0,
            "kinetic": kin, "packing_fraction": pack.packing_fraction, "coordination": 2.0 * len(c) / pack.n,
            "coordination_backbone": coordination_backbone(c, ratt) if len(c) else 0.0,
            "rattler_fraction": float(ratt.mean()), "n_contacts": len(c)}


def criteria_errors(residuals: dict, criteria) -> dict:
    """Each residual over its tolerance (≤ 1: met), as Criteria.errors."""
    return {"force": residuals["force"] / criteria.force, "torque": residuals["torque"] / criteria.torque,
            "pressure": abs(residuals["pressure"]) / criteria.pressure,
            "kinetic": residuals["kinetic"] / criteria.kinetic}


def _log_arrays(text: str, targets: list) -> dict:
    """The run log in our /log vocabulary from the thermo lines (stage from the STAGE prints)."""
    stage, rows = 0, []
    for line in text.splitlines():
        m = re.match(r"STAGE (\d+) Pt ", line)
        if m:
            stage = int(m.group(1)) - 1
            continue
        parts = line.split()
        if len(parts) == len(THERMO) and parts[0].isdigit():
            try:
                rows.append([stage] + [float(x) for x in parts])
            except ValueError:
                continue
    h = np.array(rows).reshape(-1, len(THERMO) + 1)
    col = {k: h[:, i + 1] for i, k in enumerate(THERMO)}
    pt = np.array([targets[int(k)] for k in h[:, 0]]) if len(h) else np.zeros(0)
    return {"phase": h[:, 0].astype(np.int64), "step": col["step"].astype(np.int64),
            "p_ratio": col["P"] / np.where(pt > 0, pt, 1.0), "packing_fraction": col["phi"],
            "force_residual": col["Fres"], "torque_residual": col["Tres"], "kinetic": col["Kin"]}


# ------------------------------------------------------------------ recipes
def _workdir(workdir):
    """A new run folder inside ``workdir`` (default the system's temporary folder)."""
    if workdir is not None:
        Path(workdir).mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=".lammps-run-", dir=workdir))


def _max_steps(settings, stage: Stage, diameter: float, density: float) -> int:
    """Step cap of a stage: max_inertial_times inertial times, as ours."""
    m, _ = _grain(diameter, density)
    return int(settings.max_inertial_times * math.sqrt(m / (stage.pressure * diameter)) / stage.dt)


def _require_hertz(law, what: str):
    from ..laws import HertzMindlin

    if not isinstance(law, HertzMindlin):
        raise InputError(f"{what}: the LAMMPS engine writes Hertz–Mindlin contacts (hertz/material); "
                         f"the law {law.name!r} has no LAMMPS recipe here")


def prepare_state(state: str = "A", *, n: int = 4000, pressure: float = 1e4, seed=0, mu: float = 0.3,
                  material=None, diameter: float = 1e-3, settings=None, ranks: int = 1, lmp: str | None = None,
                  progress=True, workdir=None, keep: bool = False, quench: str = QUENCH,
                  tangential_damping: float = 0.0, wall_limit: float | None = None, return_run: bool = False):
    """The packing of :func:`quasistatic.md.prepare_state`, made by LAMMPS on ``ranks``
    processes (``lmp``: the executable, default ``lmp`` on PATH; ``workdir``: where the
    run folder is made, removed afterwards unless ``keep``; ``quench``, ``tangential_damping``:
    the relaxation, :data:`QUENCHES`; ``wall_limit``: seconds before LAMMPS is stopped).

    Metadata as prepare_state's, plus ``engine`` ("lammps"), ``engine_version``, ``ranks``,
    ``cpu_seconds`` (LAMMPS's processes, all ranks) and ``wall_seconds``.  LammpsError
    (with the log's last lines) when LAMMPS fails or hits its step cap; ConvergenceError
    (``.packing`` the state) when the state read back misses our criteria.
    """
    from ..packing import Material
    from .engine import require_md_memory
    from .protocol import Progress, Settings, check_target_pressure

    state = str(state).upper()
    if state not in ("A", "B", "C", "D"):
        raise InputError(f"state must be one of A, B, C, D, got {state!r}")
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 20:
        raise InputError(f"n must be an integer of at least 20, got {n!r}")
    n = int(n)
    if not (isinstance(pressure, numbers.Real) and pressure > 0 and math.isfinite(pressure)):
        raise InputError(f"pressure must be positive, got {pressure!r}")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    ranks = check_ranks(ranks)
    require_md_memory(n)  # the gas is made here, as by our engine
    material = Material.glass() if material is None else material
    _require_hertz(material.law, "material")
    s = Settings() if settings is None else settings
    final_law = material.law.with_friction(mu)
    mu0 = MU0.get(state, mu)
    law0 = final_law.with_friction(mu0)
    check_target_pressure(law0, pressure, diameter, "compaction")  # as ours, before any work
    prog = progress if isinstance(progress, Progress) else Progress(bool(progress))
    find_executables(lmp, ranks)  # a missing binary is reported before any work
    stem = "final"
    stages = [stage_for("assembly" if state != "D" else "compaction", pressure, law0, s, diameter,
                        material.density, dump=None if state == "C" else stem)]
    if state == "C":
        # ours: mixing speed with impact energy equal to the elastic energy (2/5) F h at F = P d²
        m, _ = _grain(diameter, material.density)
        h = float(final_law.overlap_for_force(pressure * diameter**2, 0.25 * diameter))
        vmix = math.sqrt(2.0 * 0.4 * pressure * diameter**2 * h / m)
        gap = (1.005 - 1.0) * diameter
        stages.append(replace(stage_for("recompaction", pressure, final_law, s, diameter, material.density),
                              dump=stem, mix=s.mix_time * gap / vmix, mix_speed=vmix, dilation=1.005))
    cap = max(_max_steps(s, st, diameter, material.density) for st in stages)
    gas, v = initial_gas(n, int(seed), law0, s, material, diameter, pressure)
    text = lammps_input(stages, final_law, diameter, material.density, s, max_steps=cap, quench=quench,
                        tangential_damping=tangential_damping, seed=int(seed),
                        title=f"state {state}: N = {n}, P* = {pressure:g} Pa, seed {seed}")
    folder = _workdir(workdir)
    try:
        write_data(folder / "start.data", gas, v)
        prog.note(f"LAMMPS: state {state}, N = {n}, {ranks} rank(s), in {folder}")
        lr = run_lammps(text, folder, ranks=ranks, lmp=lmp, progress=prog, wall_limit=wall_limit)
        pack, vel, om = load_state(folder, stem, final_law, material.density)
    finally:
        if not keep:
            shutil.rmtree(folder, ignore_errors=True)
    res = check_state(pack, vel, om, pressure)
    steps = _steps(lr.log)
    meta = {"made_by": "quasistatic.md.lammps.prepare_state", "state": state, "mu0": mu0, "mu": mu,
            "seed": int(seed), "pressure_target": float(pressure), "n": n, "settings": s.to_dict(),
            **_engine_meta(lr, quench, tangential_damping), "steps": steps,
            "packing_fraction": res["packing_fraction"], "coordination": res["coordination"],
            "coordination_backbone": res["coordination_backbone"], "rattler_fraction": res["rattler_fraction"],
            "residuals": {k: res[k] for k in ("force", "torque", "pressure", "kinetic")},
            "criteria": s.to_dict()["criteria"]}
    pack = replace(pack, metadata=meta)  # the loader's source (files of the removed run folder) dropped
    _judge(pack, res, s, f"LAMMPS state {state}")
    log = _log_arrays(lr.log, [st.pressure for st in stages])
    if return_run:
        return pack, lr, log, text
    return pack


def _steps(log: str) -> int:
    steps = [int(x) for x in re.findall(r"^REACHED stage \d+ step (\d+)", log, re.M)]
    return steps[-1] if steps else 0


def _engine_meta(lr: LammpsRun, quench: str, td: float) -> dict:
    return {"engine": "lammps", "engine_version": lr.version, "ranks": lr.ranks, "cpu_seconds": lr.cpu_seconds,
            "wall_seconds": lr.wall_seconds, "relaxation": quench, "tangential_damping": float(td)}


def _judge(pack, res: dict, s, what: str) -> None:
    """ConvergenceError (``.packing`` = the state) unless our criteria hold on the state read back."""
    err = criteria_errors(res, s.criteria)
    if all(v <= 1.0 for v in err.values()):
        return
    e = ConvergenceError(
        f"{what}: LAMMPS stopped on its criteria but the state read back misses ours: force residual "
        f"{res['force']:.2e}, torque {res['torque']:.2e}, P/P* - 1 = {res['pressure']:+.2e}, Ek/Eel = "
        f"{res['kinetic']:.1e} (criteria {s.to_dict()['criteria']})")
    e.packing = pack
    raise e


def compress_isotropic(packing, pressures, *, settings=None, ranks: int = 1, lmp: str | None = None,
                       progress=True, workdir=None, keep: bool = False, quench: str = QUENCH,
                       return_run: bool = False):
    """The states of :func:`quasistatic.md.compress_isotropic` (one per pressure, Pa), made
    by LAMMPS.  The start's contact forces are not carried over: LAMMPS cannot read the
    tangential springs of a data file, so they start at zero (the normal forces follow from
    the overlaps).  Equal spheres of a Hertz–Mindlin law only (the script's affine modulus
    and stored-energy estimate use one diameter)."""
    from .protocol import Progress, Settings, check_target_pressure

    pressures = [float(p) for p in np.atleast_1d(pressures)]
    if not pressures or any(not (p > 0 and math.isfinite(p)) for p in pressures):
        raise InputError(f"pressures must be positive numbers, got {pressures}")
    ranks = check_ranks(ranks)
    law = packing.material.law
    _require_hertz(law, "packing")
    r = packing.radii
    if float(r.max() - r.min()) > 1e-9 * float(r.mean()):
        raise InputError("the LAMMPS engine compresses equal spheres only (its controller's affine modulus uses "
                         f"one diameter); the packing's radii span {r.min():.6g}..{r.max():.6g} m")
    s = Settings() if settings is None else settings
    for p in pressures:
        check_target_pressure(law, p, 2.0 * float(r.mean()), f"compress {p:.3g}")
    prog = progress if isinstance(progress, Progress) else Progress(bool(progress))
    find_executables(lmp, ranks)
    d, rho = 2.0 * float(r.mean()), packing.material.density
    stages = [stage_for(f"compress {p:.3g}", p, law, s, d, rho, compaction=True, dump=f"state{k}")
              for k, p in enumerate(pressures)]
    cap = max(_max_steps(s, st, d, rho) for st in stages)
    text = lammps_input(stages, law, d, rho, s, max_steps=cap, quench=quench,
                        title=f"isotropic compression through {', '.join(f'{p:g}' for p in pressures)} Pa")
    folder = _workdir(workdir)
    out = []
    try:
        write_data(folder / "start.data", packing)
        prog.note(f"LAMMPS: compression of N = {packing.n} through {len(pressures)} pressure(s), {ranks} rank(s)")
        lr = run_lammps(text, folder, ranks=ranks, lmp=lmp, progress=prog)
        states = [load_state(folder, st.dump, law, rho) for st in stages]
    finally:
        if not keep:
            shutil.rmtree(folder, ignore_errors=True)
    steps = [int(x) for x in re.findall(r"^REACHED stage \d+ step (\d+)", lr.log, re.M)]
    base = {k: v for k, v in packing.metadata.items() if not k.startswith("cpu_seconds") and k != "wall_seconds"}
    base.update({f"prepare_{k}": v for k, v in packing.metadata.items()
                 if k.startswith("cpu_seconds") or k == "wall_seconds"})
    for k, ((pk, vel, om), p) in enumerate(zip(states, pressures)):
        res = check_state(pk, vel, om, p)
        meta = {**base, "made_by": "quasistatic.md.lammps.compress_isotropic", "pressure_target": p,
                "path": pressures, **_engine_meta(lr, quench, 0.0), "steps": steps[k] if k < len(steps) else 0,
                "packing_fraction": res["packing_fraction"], "coordination": res["coordination"],
                "coordination_backbone": res["coordination_backbone"], "rattler_fraction": res["rattler_fraction"],
                "residuals": {q: res[q] for q in ("force", "torque", "pressure", "kinetic")},
                "criteria": s.to_dict()["criteria"]}
        pk = replace(pk, metadata=meta)
        try:
            _judge(pk, res, s, f"LAMMPS compression to {p:g} Pa")
        except ConvergenceError as e:
            e.done = out
            raise
        out.append(pk)
    if return_run:
        return out, lr, _log_arrays(lr.log, pressures), text
    return out


def lammps_version(lmp: str | None = None) -> str | None:
    """The version line of ``lmp -h`` (None when it cannot be run)."""
    exe = shutil.which(lmp or "lmp")
    if exe is None:
        return None
    try:
        head = subprocess.run([exe, "-h"], capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    m = re.search(r"Large-scale Atomic/Molecular Massively Parallel Simulator - (.*)", head)
    return m.group(1).strip() if m else None


__all__ = ["prepare_state", "compress_isotropic", "lammps_input", "run_lammps", "check_state", "QUENCH",
           "QUENCHES", "CHUNK", "LammpsRun", "find_executables", "tsuji_restitution", "zeta_restitution"]
