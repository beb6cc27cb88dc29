"""Triaxial compression by MD: the protocol.

Conventions (docs/triaxial.md): axis 3 (index 2) is the axial axis; strains and stresses
are compression positive: ε_i = 1 − H_ii/H0_ii (H the rectangular cell, H0 its value at
the start of the test), ε_v = 1 − V/V0 = 1 − (1−ε1)(1−ε2)(1−ε3), q = σ33 − (σ11+σ22)/2.

The test is a sequence of :class:`quasistatic.md.protocol.Run` phases (so it is logged,
shows progress and resumes from a checkpoint bit for bit): an optional isotropic
compaction to the confining pressure, a per-axis consolidation at σ11 = σ22 = σ33 = P, then
loading phases at a constant axial rate up to each saved strain, each followed by a hold
(equilibration) that saves an equilibrated state, after which the test continues from the
state as it was *before* the hold.

Lateral stress control: the kernel's per-axis proportional controller (L_aa = (σ_aa − σ*_a)
/ (M_a τ), M_a an affine upper bound of the stiffness) tracks a moving target with an error
M_a τ L_aa — tens of per cent of P at I = 1e-3, since M_a ~ 1e4 P — so each loading chunk
ends with an integral correction of the targets handed to the kernel,
σ*_a ← σ*_a − (Δt/T_I)(σ̄_aa − P), σ̄ the stress averaged over the chunk.

The statistics of its record (peak, critical state, costs) are in
:mod:`quasistatic.md.statistics`, the checks of the static method along its path (moduli of
the saved states, the tangent check) in :mod:`quasistatic.md.tangent`.
"""

from __future__ import annotations

import hashlib
import math
import time as _time
from dataclasses import asdict, dataclass, field

import numpy as np

from ..backbone import rattlers
from ..errors import ConvergenceError, InputError
from ..laws import is_frictionless
from ..packing import Packing
from ..units import html_table
from ..validation import positive
from .engine import Check, Engine, _Pairs
from .layout import P_TARGET
from .protocol import Criteria, Run, Settings, _dt, _tau, check_law_validity, check_target_pressure, compact
from .statistics import FIELDS, HOLD, LOADING, PREPARE, loading_rows, triaxial_summary, work_steps

AXIAL = 2  # 0-based index of the axial axis (axis 3)
LATERAL = (0, 1)

#: stress samples per loading chunk (the chunk-mean stress drives the integral control)
SAMPLES = 10


# =============================================================================== helpers
def _rectangular(packing: Packing, what: str) -> None:
    h = np.asarray(packing.box.matrix, dtype=float)
    off = h - np.diag(np.diag(h))
    if np.abs(off).max() > 1e-12 * np.abs(h).max():
        raise InputError(f"{what} needs a rectangular (orthorhombic) cell; this cell is sheared")


def _fingerprint(packing: Packing) -> str:
    """Identifies the starting packing in the checkpoint metadata."""
    h = hashlib.sha1(np.ascontiguousarray(packing.positions).tobytes())
    h.update(np.ascontiguousarray(packing.radii).tobytes())
    if packing.contact_forces is not None:
        h.update(np.ascontiguousarray(packing.contact_forces.tangential_force).tobytes())
    return h.hexdigest()


def axis_errors(criteria: Criteria, c: Check, targets, axes) -> dict:
    """Criteria ratios (≤ 1: satisfied) with the stress test applied to each stress-controlled
    axis in ``axes``: |σ_aa/σ*_a − 1| / criteria.pressure, the worst axis."""
    stress = max(abs(c.stress[a, a] / targets[a] - 1.0) for a in axes)
    return {"force": c.force_residual / criteria.force, "torque": c.torque_residual / criteria.torque,
            "stress": stress / criteria.pressure, "kinetic": c.kinetic / criteria.kinetic}


def normal_moments(eng: Engine, frictionless: bool = False) -> tuple[float, float]:
    """(⟨n3²⟩, ⟨n3⁴⟩) over the force-carrying contacts (overlapping pairs between non-rattlers)."""
    mask = eng.contact_mask()
    i, j, k = eng.pi[:eng.npair][mask], eng.pj[:eng.npair][mask], eng.pk[:eng.npair][mask]
    if i.size == 0:
        return math.nan, math.nan
    ratt = rattlers(_Pairs(i, j), eng.n, frictionless)
    keep = ~(ratt[i] | ratt[j])
    if not keep.any():
        return math.nan, math.nan
    l = (eng.s[j[keep]] - eng.s[i[keep]] + k[keep]) @ eng.H.T
    x2 = l[:, AXIAL] ** 2 / np.einsum("ij,ij->i", l, l)
    return float(x2.mean()), float((x2 * x2).mean())


def _add_fields(run: Run) -> None:
    """Add the triaxial columns to the run log; the CPU clock continues that of a resumed run."""
    for name in FIELDS:
        run.log.setdefault(name, [])
    run.cpu_before = float(run.log["cpu_s"][-1]) if run.log["cpu_s"] else 0.0
    run.cpu_start = _time.process_time()


def _cpu(run: Run) -> float:
    """The run's CPU clock (s, resumed runs included), as recorded in the cpu_s column."""
    return run.cpu_before + _time.process_time() - run.cpu_start


def _pad_compaction_rows(run: Run, cpu0: float) -> None:
    """Give the rows of the compaction phase (recorded by protocol.compact with the Run's
    own columns only; it is the first phase) their triaxial columns: kind PREPARE, no
    strains or stresses (NaN), cpu_s from ``cpu0`` (the clock at the start of the
    compaction) to now, so that phase_cpu counts it.  Idempotent (a resumed run)."""
    missing = len(run.log["phase"]) - len(run.log["kind"])
    if missing <= 0:
        return
    now = _cpu(run)
    for name in FIELDS:
        if name == "kind":
            pad = [PREPARE] * missing
        elif name == "cpu_s":
            pad = [cpu0] + [now] * (missing - 1)
        else:
            pad = [math.nan] * missing
        run.log[name][:0] = pad


def _row(eng: Engine, c: Check, kind: int, pressure: float, h0, mean_stress, frictionless: bool) -> dict:
    """One row of the triaxial columns: strains against h0 (diag of H0, or None before the
    test starts), chunk-mean stress / P (the current stress if ``mean_stress`` is None)."""
    sig = eng.stress() if mean_stress is None else np.asarray(mean_stress)
    d = np.diag(sig)
    if h0 is None:
        e = (math.nan,) * 3
        ev = math.nan
    else:
        e = tuple(1.0 - eng.H[a, a] / h0[a] for a in range(3))
        ev = 1.0 - eng.volume / float(np.prod(h0))
    n2, n4 = normal_moments(eng, frictionless)
    sc = np.diag(c.stress)
    return {"kind": kind, "eps_a": e[AXIAL], "eps_1": e[0], "eps_2": e[1], "eps_v": ev,
            "q_p": (d[AXIAL] - 0.5 * (d[0] + d[1])) / pressure, "s1_p": d[0] / pressure, "s2_p": d[1] / pressure,
            "s3_p": d[2] / pressure, "q_static_p": (sc[AXIAL] - 0.5 * (sc[0] + sc[1])) / pressure,
            "n2": n2, "n4": n4}


def _loop(run: Run, name: str, pressure: float, stop, advance, max_steps: int, done: int, row, score=None):
    """Run.loop with a custom chunk (``advance(eng) -> steps``) and the triaxial columns
    (``row(c) -> dict``) recorded at every check.  Returns (check, converged); on
    non-convergence the best state by ``score`` is in ``run.best`` (a Packing) if asked."""
    best_score = math.inf
    run.best = None
    while True:
        eng = run.engine
        c = eng.check(run.final_frictionless)
        run._record(name, c, pressure)
        r = row(c)
        check_law_validity(eng, c, name, pressure, r["eps_a"])
        r["cpu_s"] = _cpu(run)
        for k in FIELDS:
            run.log[k].append(r[k])
        label = f"{name} ea={r['eps_a']:.5f} q/P={r['q_p']:+.4f} ev={r['eps_v']:+.5f}"
        if run.progress.current is not None:
            run.progress.current.describe(name)
            run.progress.current.set(r["eps_a"])
        run.progress(label, eng, c, pressure)
        if stop(c, done):
            run.progress(label, eng, c, pressure, force=True)
            run.last_check = c
            return c, True
        if score is not None:
            sc = score(c)
            if sc < best_score:
                best_score = sc
                run.best = _state_packing(eng, {})
        if done >= max_steps:
            run.last_check = c
            return c, False
        done += advance(eng)
        if run.checkpoint is not None and _time.monotonic() - run._last_ckpt >= run.checkpoint_interval:
            run.save_checkpoint(done)


def _state_packing(eng: Engine, meta: dict) -> Packing:
    """The engine's state as a Packing at rest (velocities dropped; the engine keeps them)."""
    v, w = eng.v.copy(), eng.w.copy()
    eng.v[:] = 0.0
    eng.w[:] = 0.0
    try:
        return eng.to_packing(None, meta)
    finally:
        eng.v[:], eng.w[:] = v, w


def _equilibrium_meta(c: Check, targets, axes) -> dict:
    return {"packing_fraction": c.phi, "coordination": c.z, "coordination_backbone": c.zstar,
            "rattler_fraction": c.rattler_fraction,
            "stress": np.asarray(c.stress).tolist(),
            "residuals": {"force": c.force_residual, "torque": c.torque_residual, "kinetic": float(c.kinetic),
                          "stress": max(abs(c.stress[a, a] / targets[a] - 1.0) for a in axes)}}


def _chunk(e: Engine, n: int) -> np.ndarray:
    """Advance n steps; the stress (3, 3) averaged over SAMPLES points of the chunk."""
    sub = max(1, n // SAMPLES)
    acc = np.zeros((3, 3))
    left = n
    while left > 0:
        m = min(sub, left)
        e.run(m)
        acc += m * e.stress()
        left -= m
    return acc / n


def _integral(e: Engine, mean: np.ndarray, targets, axes, duration: float, gain: float) -> None:
    """Integral action on the controller targets: σ*_kernel ← σ*_kernel − gain Δt (σ̄ − σ*)."""
    for a in axes:
        e.par[P_TARGET + a] -= duration * gain * (mean[a, a] - targets[a])


def _relax(run: Run, name: str, pressure: float, targets, axes, rates, criteria: Criteria, *, zeta: float,
           tau: float, rate_cap: float, max_times: float, ti: float, row, score_best: bool = False,
           integral: float | None = None, floor: float | None = None):
    """FIRE relaxation with the axes in ``axes`` stress-controlled at ``targets`` and the
    others at the prescribed ``rates`` (1/s), until ``criteria`` hold on every controlled
    axis, for at most ``max_times`` inertial times ``ti``.  ``integral``: gain (1/s) of an
    integral action on the targets (for a creeping state, whose stress a proportional
    controller cannot hold), with the kernel's response-time floor ``floor``.  Returns
    (check, converged); the check is None for a phase a resumed run had already completed."""
    s = run.settings
    setup, done = run.begin(name)
    key = f"converged:{run.phase}"
    if done < 0:
        return None, run.results.get(key, True)
    eng = run.engine
    controlled = [a in axes for a in range(3)]
    if setup:
        eng.set_damping(zeta)
        eng.set_dt(_dt(eng, s, pressure))
        eng.set_fire(True, s.fire_dt_max)
        eng.set_axis_control(targets, controlled, rates, tau, rate_cap)
    tauc = eng.control_floor
    if floor is not None:
        eng.control_floor = floor
    max_steps = int(max_times * ti / eng.dt)

    def stop(c, _done):
        return all(v <= 1.0 for v in axis_errors(criteria, c, targets, axes).values())

    def advance(e):
        if integral is None:
            e.run(s.check_every)
        else:
            t0 = e.time
            mean = _chunk(e, s.check_every)
            _integral(e, mean, targets, axes, e.time - t0, integral)
        return s.check_every

    score = (lambda c: max(axis_errors(criteria, c, targets, axes).values())) if score_best else None
    c, ok = _loop(run, name, pressure, stop, advance, max_steps, done, row, score)
    eng.set_fire(False)
    eng.control_floor = tauc
    run.results[key] = ok
    return c, ok


# =============================================================================== triaxial test
@dataclass(frozen=True)
class TriaxialResult:
    """Outcome of :func:`triaxial_compression`.

    record: the run log, one entry per check, dict of 1-D arrays (Run columns + FIELDS;
    ``kind`` 0 preparation, 1 loading, 2 hold); states: equilibrated Packings at
    ``strains`` (ε_a; the first is the consolidated initial state, the last the end of the
    test), labels: their labels; summary: :func:`triaxial_summary` of the record;
    info: parameters and costs.
    """

    record: dict
    states: list
    strains: list
    labels: list
    summary: dict
    info: dict = field(default_factory=dict)

    def _repr_html_(self) -> str:
        sm, crit = self.summary, self.summary.get("critical", {})
        rows = [("confining pressure P", self.info.get("pressure"), "pressure"),
                ("final axial strain", self.info.get("to"), "eps_a"), ("saved states", len(self.states), None),
                ("peak q/P", sm.get("q_peak_p"), "q_p"), ("axial strain at the peak", sm.get("eps_peak"), "eps_a"),
                ("friction angle at the peak", sm.get("friction_angle_peak_deg"), "friction_angle_peak_deg")]
        if crit:
            rows += [("critical q/P", crit["q_p"], "q_p"),
                     ("critical friction angle", crit["friction_angle_critical_deg"], "friction_angle_critical_deg"),
                     ("critical packing fraction", crit["packing_fraction"], "packing_fraction")]
        rows += [("protocol change", c, None) for c in self.info.get("protocol_changes", [])]
        return html_table("TriaxialResult", rows)

    def loading(self) -> dict:
        """The record's loading rows only (the curve q/P, ε_v, Φ … against ε_a)."""
        return loading_rows(self.record)


def _axial_rate(eng: Engine, pressure: float, strain_rate, inertia_number) -> tuple[float, float]:
    """(ε̇ in 1/s, I) from exactly one of strain_rate, inertia_number."""
    if (strain_rate is None) == (inertia_number is None):
        raise InputError("give exactly one of strain_rate (1/s) and inertia_number")
    ti = eng.inertial_time(pressure)
    if strain_rate is not None:
        rate = positive("strain_rate", strain_rate)
        return rate, rate * ti
    inertia = positive("inertia_number", inertia_number)
    return inertia / ti, inertia


def _save_points(save_at, to: float) -> list[float]:
    pts = sorted({positive("save_at", x) for x in (save_at or ())})
    bad = [x for x in pts if x >= to]
    if bad:
        raise InputError(f"save_at values must lie below the final strain to = {to:g}, got {bad}")
    return pts + [to]


def triaxial_compression(packing: Packing, pressure: float, *, to: float, strain_rate: float | None = None,
                         inertia_number: float | None = None, save_at=(), zeta: float = 0.98,
                         integral_time: float = 1.0, sound_floor: float = 0.5, hold: str = "stress",
                         hold_inertial_times: float = 100.0, settings: Settings | None = None, progress=True,
                         checkpoint=None, checkpoint_interval: float = 60.0, unloading_rescale: bool = True,
                         affine_contact_velocity: bool = True) -> TriaxialResult:
    """Triaxial compression of ``packing`` (its law, μ and springs kept) at confining
    pressure ``pressure`` (Pa) up to the axial strain ``to``.

    Axial rate: ``strain_rate`` ε̇ (1/s, the rate of −ln(H33), constant) or
    ``inertia_number`` I = ε̇ √(m/(P d)).  ``save_at``: axial strains at which an
    equilibrated state is saved (the initial state and the state at ``to`` are always saved).
    ``zeta``: normal damping during the loading (equilibrations use Settings.zeta);
    ``integral_time`` T_I of the lateral integral
    control, in inertial times √(m/(P d)); ``sound_floor``: the kernel controller's response
    time floor, in sound-crossing times of the cell, during loading (the engine's default 2
    is for compaction; 0.5 halves the lateral fluctuations, docs/triaxial.md); ``hold``:
    "stress" (default: σ11 = σ22 = P and the current σ33 held, i.e. creep at constant stress,
    falling back to "strain" if it does not converge within ``hold_inertial_times``) or
    "strain" (axial strain fixed, lateral stresses held).  Criteria, time step, check
    interval and caps: ``settings`` (protocol.Settings).  ``checkpoint``: a path; an
    existing checkpoint of the same test is resumed.  ``unloading_rescale``,
    ``affine_contact_velocity``: the engine's law experiments (:class:`Engine`; default the
    law), for benchmarks/md_triaxial_rate.py.
    """
    s = Settings() if settings is None else settings
    pressure = positive("pressure", pressure)
    to = positive("to (final axial strain)", to)
    if to >= 1.0:
        raise InputError(f"to (final axial strain) must be below 1, got {to!r}")
    points = _save_points(save_at, to)
    if hold not in ("stress", "strain"):
        raise InputError(f"hold must be 'stress' or 'strain', got {hold!r}")
    integral_time = positive("integral_time", integral_time)
    sound_floor = positive("sound_floor", sound_floor)
    hold_inertial_times = positive("hold_inertial_times", hold_inertial_times)
    if not 0.0 <= zeta < 1.0:
        raise InputError(f"zeta must lie in [0, 1), got {zeta!r}")
    _rectangular(packing, "the triaxial test")
    law = packing.material.law
    check_target_pressure(law, pressure, 2.0 * float(packing.radii.mean()), "triaxial")
    experiments = {k: False for k, on in (("unloading_rescale", unloading_rescale),
                                          ("affine_contact_velocity", affine_contact_velocity)) if not on}
    probe = Engine.from_packing(packing, skin=s.skin * 2.0 * float(packing.radii.mean()), **experiments)
    rate, inertia = _axial_rate(probe, pressure, strain_rate, inertia_number)
    # a law experiment is part of the test's identity (a checkpoint of the law is not resumed
    # by an experiment); the law's tests keep the metadata they always had
    meta = {"triaxial": True, "pressure": pressure, "strain_rate": rate, "to": to, "save_at": points, "zeta": zeta,
            "integral_time": integral_time, "sound_floor": sound_floor, "hold": hold,
            "hold_inertial_times": hold_inertial_times, "settings": s.to_dict(), "n": packing.n,
            "start": _fingerprint(packing), **experiments}
    t_cpu = _time.process_time()
    run = Run(None, s, progress=progress, checkpoint=checkpoint, checkpoint_interval=checkpoint_interval,
              final_frictionless=is_frictionless(law), meta=meta)
    if run.engine is None:
        run.engine = probe
    _add_fields(run)
    fr = run.final_frictionless
    ti = run.engine.inertial_time(pressure)
    run.results.setdefault("tauc0", run.engine.control_floor)
    iso = (pressure, pressure, pressure)
    # equilibrations (consolidation, holds) use the strong damping of Settings.zeta whatever
    # the loading's: damping only serves to reach the static state (with ζ = 0.05 a hold
    # at constant stress near the critical state did not settle in 100 inertial times)
    hold_kw = {"zeta": s.zeta, "tau": _tau(s, law) * ti, "rate_cap": s.inertia / ti, "ti": ti}
    creep_kw = {"zeta": s.zeta, "tau": 0.0, "rate_cap": s.inertia / ti, "ti": ti, "floor": sound_floor,
                "integral": 1.0 / (integral_time * ti)}

    with run.progress.bar(to, "triaxial", "eps_a"):  # the bar follows the axial strain (_loop)
        # --- preparation: compaction to P if far from it, then per-axis consolidation at P
        if "start_pressure" not in run.results:
            run.results["start_pressure"] = float(np.trace(run.engine.check(fr).stress) / 3.0)
        if abs(run.results["start_pressure"] / pressure - 1.0) > 0.02:
            cpu0 = _cpu(run)
            compact(run, "compact", pressure, law)
            _pad_compaction_rows(run, cpu0)

        def prep_row(c):
            return _row(run.engine, c, PREPARE, pressure, None, None, fr)

        c, ok = _relax(run, "consolidate", pressure, iso, (0, 1, 2), (0.0, 0.0, 0.0), s.criteria,
                       max_times=s.max_inertial_times, row=prep_row, score_best=True, **hold_kw)
        if not ok:
            _fail(run, "the consolidation at the confining pressure", c)
        if "H0" not in run.results:
            run.results["H0"] = np.diag(run.engine.H).copy()
            m = {"made_by": "quasistatic.md.triaxial_compression", "eps_a_target": 0.0, "eps_a": 0.0, "eps_v": 0.0,
                 "q_p": float((c.stress[2, 2] - 0.5 * (c.stress[0, 0] + c.stress[1, 1])) / pressure),
                 "hold": "consolidation", "pressure_target": pressure, **_equilibrium_meta(c, iso, (0, 1, 2))}
            run.results["state_0"] = _state_packing(run.engine, m)
        h0 = run.results["H0"]
        cap = max(10.0 * rate, s.inertia / ti)
        gain_per_s = 1.0 / (integral_time * ti)

        def advance(e):
            """One chunk at the imposed axial rate; the chunk-mean stress drives the integral
            correction of the lateral targets."""
            e.set_dt(_dt(e, s, pressure))
            mean = _chunk(e, s.check_every)
            _integral(e, mean, iso, LATERAL, s.check_every * e.dt, gain_per_s)
            run.results["mean_stress"] = mean
            return s.check_every

        def load_row(c):
            return _row(run.engine, c, LOADING, pressure, h0, run.results.get("mean_stress"), fr)

        for k, target in enumerate(points, start=1):
            # ---- loading until ε_a ≥ target (whole chunks: the loading path is the same
            # whatever the save points, since each hold works on a copy of the state)
            name = f"load {target:g}"
            setup, done = run.begin(name)
            if done >= 0:
                eng = run.engine
                if setup and not run.results.get("loading_started"):
                    eng.set_damping(zeta)
                    eng.set_fire(False)
                    eng.set_dt(_dt(eng, s, pressure))
                    eng.set_axis_control((pressure, pressure, 0.0), (True, True, False), (0.0, 0.0, -rate), 0.0, cap)
                    run.results["loading_started"] = True
                eng.control_floor = sound_floor

                def reached(c, d, target=target):
                    return 1.0 - run.engine.H[AXIAL, AXIAL] / h0[AXIAL] >= target

                _loop(run, name, pressure, reached, advance, 10**15, done, load_row)
                run.engine.control_floor = run.results["tauc0"]
            # ---- hold and save
            _hold(run, k, target, pressure, h0, hold, hold_inertial_times, fr, creep_kw)

        states = [run.results[f"state_{k}"] for k in range(len(points) + 1)]
        strains = [float(st.metadata["eps_a"]) for st in states]
        record = run.log_arrays()
        info = {"pressure": pressure, "strain_rate": rate, "inertia_number": inertia, "to": to, "save_at": points,
                "zeta": zeta, "integral_time": integral_time, "sound_floor": sound_floor, "hold": hold,
                "n": packing.n, "steps": work_steps(record), "cpu_seconds_this_process": _time.process_time() - t_cpu,
                "hold_modes": [st.metadata.get("hold") for st in states], "settings": s.to_dict(),
                "protocol_changes": list(run.results.get("protocol_changes", []))}
        return TriaxialResult(record, states, strains, [f"{e:.4g}" for e in strains], triaxial_summary(record), info)


def _hold(run: Run, k: int, target: float, pressure: float, h0, hold: str, hold_inertial_times: float,
          fr: bool, kw: dict) -> None:
    """Equilibrate the state reached at ``target``, save it as state k, restore the
    continuing state (kept in the results, hence in the checkpoint, meanwhile)."""
    s = run.settings
    key, done_key = f"continue_{k}", f"state_{k}"
    if done_key not in run.results and key not in run.results:  # first entry
        run.results[key] = run.engine.state_dict()
        run.results[f"sigma33_{k}"] = float(run.results["mean_stress"][AXIAL, AXIAL])

    def hold_row(c):
        return _row(run.engine, c, HOLD, pressure, h0, None, fr)

    targets = (pressure, pressure, run.results[f"sigma33_{k}"])
    need_strain = hold == "strain"
    if hold == "stress":
        c, ok = _relax(run, f"hold {target:g} stress", pressure, targets, (0, 1, 2), (0.0, 0.0, 0.0), s.criteria,
                       max_times=hold_inertial_times, row=hold_row, **kw)
        if c is not None and ok and done_key not in run.results:
            _save_state(run, k, target, pressure, c, targets, (0, 1, 2), "stress")
        if c is not None and not ok:  # the creep did not stop: start again from the same state at fixed ε_a
            run.engine = Engine.from_state_dict(run.results[key])
            change = (f"hold at eps_a = {target:g}: the creep at constant stress did not stop within "
                      f"{hold_inertial_times:g} inertial times; holding the axial strain instead")
            run.results.setdefault("protocol_changes", []).append(change)
            run.progress.note(f"triaxial: {change}")
        need_strain = not ok
    if need_strain:
        c, ok = _relax(run, f"hold {target:g} strain", pressure, targets, LATERAL, (0.0, 0.0, 0.0), s.criteria,
                       max_times=s.max_inertial_times, row=hold_row, score_best=True, **kw)
        if c is not None and not ok:
            _fail(run, f"the hold at eps_a = {target:g}", c)
        if c is not None and done_key not in run.results:
            _save_state(run, k, target, pressure, c, targets, LATERAL, "strain")
    else:
        run.begin(f"hold {target:g} strain")  # not needed; keeps the phase numbering fixed
    if key in run.results:
        run.engine = Engine.from_state_dict(run.results.pop(key))


def _save_state(run: Run, k: int, target: float, pressure: float, c: Check, targets, axes, mode: str) -> None:
    eng = run.engine
    h0 = run.results["H0"]
    e = [1.0 - eng.H[a, a] / h0[a] for a in range(3)]
    sig = np.diag(c.stress)
    meta = {"made_by": "quasistatic.md.triaxial_compression", "eps_a_target": target, "eps_a": e[AXIAL],
            "eps_1": e[0], "eps_2": e[1], "eps_v": 1.0 - eng.volume / float(np.prod(h0)),
            "q_p": float((sig[AXIAL] - 0.5 * (sig[0] + sig[1])) / pressure), "hold": mode,
            "pressure_target": pressure, "sigma33_target": float(targets[AXIAL]),
            **_equilibrium_meta(c, targets, axes)}
    run.results[f"state_{k}"] = _state_packing(eng, meta)


def _fail(run: Run, what: str, c: Check):
    s = run.settings
    err = ConvergenceError(
        f"md triaxial: {what} did not converge: force residual {c.force_residual:.2e}, torque residual "
        f"{c.torque_residual:.2e}, Ek/Eel = {c.kinetic:.1e} (criteria {asdict(s.criteria)}); "
        "the best state reached is attached")
    err.packing = run.best if getattr(run, "best", None) is not None else _state_packing(run.engine, {})
    err.check = c
    err.log = run.log_arrays()
    raise err
