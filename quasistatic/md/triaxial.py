"""Triaxial compression by MD, moduli along its path, and the unloading-tangent check.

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
"""

from __future__ import annotations

import hashlib
import math
import time as _time
from dataclasses import asdict, dataclass, field

import numpy as np

from ..backbone import rattlers
from ..elasticity import elastic_tensor, isotropic_projection, triaxial_response
from ..errors import ConvergenceError, InputError, QuasistaticError
from ..laws import is_frictionless
from ..packing import Packing
from . import _kernels as K
from .engine import Check, Engine, _Pairs
from .protocol import Criteria, Run, Settings, _dt, _tau, check_law_validity, check_target_pressure, compact

AXIAL = 2  # 0-based index of the axial axis (axis 3)
LATERAL = (0, 1)

#: columns added to the run log (one value per check, as the Run's own columns)
FIELDS = ("kind", "eps_a", "eps_1", "eps_2", "eps_v", "q_p", "s1_p", "s2_p", "s3_p", "q_static_p", "n2", "n4",
          "cpu_s")
#: values of the "kind" column
PREPARE, LOADING, HOLD = 0, 1, 2

#: stress samples per loading chunk (the chunk-mean stress drives the integral control)
SAMPLES = 10


# =============================================================================== helpers
def _positive(name: str, value, allow_none: bool = False):
    if value is None and allow_none:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise InputError(f"{name} must be positive and finite, got {value!r}")
    return v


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


def friction_angle(q_over_p: float) -> float:
    """φ (degrees) from q/P = 2 sin φ / (1 − sin φ), i.e. sin φ = (q/P) / (2 + q/P)."""
    return float(np.degrees(np.arcsin(q_over_p / (2.0 + q_over_p))))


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


def phase_range(record: dict, column: str, kind: int | None = None) -> float:
    """Sum over the phases of a record (those of ``kind`` only, if given) of the range of
    ``column``: the work done when a column restarts with a phase (the engine's step counter
    goes back when a hold or a tangent-check amplitude restarts from a stored state)."""
    phase, values = np.asarray(record["phase"]), np.asarray(record[column])
    kinds = np.asarray(record["kind"]) if kind is not None else None
    total = 0.0
    for p in np.unique(phase):
        sel = phase == p
        if kind is None or kinds[sel][0] == kind:
            total += float(values[sel].max() - values[sel].min())
    return total


def work_steps(record: dict, kind: int | None = None) -> int:
    """MD steps done in all phases of a record (of ``kind`` only, if given)."""
    return int(phase_range(record, "step", kind))


def phase_cpu(record: dict, kind: int | None = None) -> float:
    """CPU seconds spent in the phases of a record (process time, resumed runs included)."""
    return phase_range(record, "cpu_s", kind)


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
        e.par[K.P_TARGET + a] -= duration * gain * (mean[a, a] - targets[a])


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

    def loading(self) -> dict:
        """The record's loading rows only (the curve q/P, ε_v, Φ … against ε_a)."""
        return loading_rows(self.record)


def loading_rows(record: dict) -> dict:
    """Rows of a triaxial record with kind == LOADING (dict of 1-D arrays)."""
    kind = np.asarray(record["kind"])
    sel = kind == LOADING
    # a loading phase after a hold starts from the state that ended the previous one: same step
    step = np.asarray(record["step"])
    idx = np.nonzero(sel)[0]
    dup = idx[1:][step[idx[1:]] == step[idx[:-1]]]
    sel[dup] = False
    return {k: np.asarray(v)[sel] for k, v in record.items() if np.asarray(v).shape == kind.shape}


def moving_average(x: np.ndarray, eps: np.ndarray, width: float) -> np.ndarray:
    """Mean of x over the rows with ε in [ε_k − width/2, ε_k + width/2] (the record is
    sampled uniformly in time, hence nearly so in ε)."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    lo = np.searchsorted(eps, eps - 0.5 * width, side="left")
    hi = np.searchsorted(eps, eps + 0.5 * width, side="right")
    return (c[hi] - c[lo]) / np.maximum(hi - lo, 1)


def correlated_sem(x: np.ndarray, eps: np.ndarray) -> tuple[float, float]:
    """(ℓ, standard error of the mean of x) for a noisy record x(ε) sampled nearly uniformly.

    ℓ: the lag in ε over which the autocorrelation of x − x̄ stays above 1/e; the mean then
    has about (ε_max − ε_min)/(2ℓ) independent values, so s.e. = std · √(min(1, 2ℓ/Δε)).
    NaN for fewer than 8 samples or a constant record.
    """
    x = np.asarray(x, float)
    span = float(eps[-1] - eps[0]) if len(eps) > 1 else 0.0
    if x.size < 8 or np.ptp(x) == 0 or span <= 0:
        return math.nan, math.nan
    x = x - x.mean()
    ac = np.correlate(x, x, mode="full")[x.size - 1:] / np.dot(x, x)
    below = np.nonzero(ac < math.exp(-1.0))[0]
    ell = float(below[0] * span / (x.size - 1)) if below.size else span
    return ell, float(x.std() * math.sqrt(min(1.0, 2.0 * ell / span)))


def triaxial_summary(record: dict, *, smooth: float = 0.01, critical_window: float = 0.1,
                     critical_from: float | None = None) -> dict:
    """Peak, critical state and boundary-condition statistics of a triaxial record.

    smooth: width in ε_a of the moving average used to locate the peak (the raw chunk means
    fluctuate, and the maximum of noisy data is biased upwards); critical_window: the last
    stretch of ε_a averaged as the critical state (only if the test went beyond twice that);
    critical_from: average over ε_a ≥ this instead (tests carried to large strains).
    Friction angles from q/P = 2 sin φ/(1 − sin φ).  Lateral stress: mean and r.m.s. of
    σ̄_aa/P − 1 over the loading rows, and the worst mean over windows of ε_a width ``smooth``.
    Critical state: means over the window, q/P's standard deviation, the standard error of
    its mean (:func:`correlated_sem`) and the standard deviation of the smoothed curve there
    (``q_smooth_std``: the noise against which a maximum of the smoothed curve is judged).
    ``packing_fraction_max``: the densest state of the loading (the end of contraction) and
    its ε_a, ``eps_packing_fraction_max``.
    """
    r = loading_rows(record)
    ea = r["eps_a"]
    if ea.size < 2:
        return {"n_rows": int(ea.size)}
    q = r["q_p"]
    qs = moving_average(q, ea, smooth)
    k = int(np.argmax(qs))
    pf = r["packing_fraction"]
    out = {"n_rows": int(ea.size), "eps_a_max": float(ea[-1]), "q_peak_p": float(qs[k]), "eps_peak": float(ea[k]),
           "friction_angle_peak_deg": friction_angle(float(qs[k])), "eps_v_max": float(np.max(r["eps_v"])),
           "eps_v_final": float(r["eps_v"][-1]), "packing_fraction_initial": float(pf[0]), "smooth": smooth,
           "packing_fraction_max": float(np.max(pf)), "eps_packing_fraction_max": float(ea[int(np.argmax(pf))]),
           "packing_fraction_at_peak": float(pf[k])}
    lat = np.concatenate([r["s1_p"] - 1.0, r["s2_p"] - 1.0])
    win = np.maximum(np.abs(moving_average(r["s1_p"] - 1.0, ea, smooth)),
                     np.abs(moving_average(r["s2_p"] - 1.0, ea, smooth)))
    out["lateral"] = {"mean": float(lat.mean()), "rms": float(np.sqrt(np.mean(lat**2))),
                      "worst_window_mean": float(win[ea >= smooth].max()) if np.any(ea >= smooth) else math.nan}
    if critical_from is not None:
        start = critical_from if ea[-1] > critical_from else math.inf
    else:
        start = ea[-1] - critical_window if ea[-1] >= 2 * critical_window else math.inf
    cs = ea >= start
    if np.count_nonzero(cs) >= 2:
        qc = q[cs]
        # dilatancy in the window: slope of ε_v(ε_a) by least squares (≈ 0 at the critical state)
        slope = float(np.polyfit(ea[cs], r["eps_v"][cs], 1)[0])
        ell, sem = correlated_sem(qc, ea[cs])
        out["critical"] = {
            "window": [float(ea[cs][0]), float(ea[-1])], "q_p": float(qc.mean()), "q_p_std": float(qc.std()),
            "q_p_sem": sem, "correlation_length": ell, "q_smooth_std": float(qs[cs].std()),
            "friction_angle_critical_deg": friction_angle(float(qc.mean())),
            "packing_fraction": float(pf[cs].mean()), "packing_fraction_std": float(pf[cs].std()),
            "coordination_backbone": float(r["coordination_backbone"][cs].mean()),
            "n2": float(np.nanmean(r["n2"][cs])), "n4": float(np.nanmean(r["n4"][cs])),
            "dilatancy": -slope,
        }
        out["peak_over_critical"] = float(qs[k] / qc.mean()) if qc.mean() > 0 else math.nan
    return out


def _axial_rate(eng: Engine, pressure: float, strain_rate, inertia_number) -> tuple[float, float]:
    """(ε̇ in 1/s, I) from exactly one of strain_rate, inertia_number."""
    if (strain_rate is None) == (inertia_number is None):
        raise InputError("give exactly one of strain_rate (1/s) and inertia_number")
    ti = eng.inertial_time(pressure)
    if strain_rate is not None:
        rate = _positive("strain_rate", strain_rate)
        return rate, rate * ti
    inertia = _positive("inertia_number", inertia_number)
    return inertia / ti, inertia


def _save_points(save_at, to: float) -> list[float]:
    pts = sorted({_positive("save_at", x) for x in (save_at or ())})
    bad = [x for x in pts if x >= to]
    if bad:
        raise InputError(f"save_at values must lie below the final strain to = {to:g}, got {bad}")
    return pts + [to]


def triaxial_compression(packing: Packing, pressure: float, *, to: float, strain_rate: float | None = None,
                         inertia_number: float | None = None, save_at=(), zeta: float = 0.98,
                         integral_time: float = 1.0, sound_floor: float = 0.5, hold: str = "stress",
                         hold_inertial_times: float = 100.0, settings: Settings | None = None, progress=True,
                         checkpoint=None, checkpoint_interval: float = 60.0) -> TriaxialResult:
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
    existing checkpoint of the same test is resumed.
    """
    s = Settings() if settings is None else settings
    pressure = _positive("pressure", pressure)
    to = _positive("to (final axial strain)", to)
    if to >= 1.0:
        raise InputError(f"to (final axial strain) must be below 1, got {to!r}")
    points = _save_points(save_at, to)
    if hold not in ("stress", "strain"):
        raise InputError(f"hold must be 'stress' or 'strain', got {hold!r}")
    integral_time = _positive("integral_time", integral_time)
    sound_floor = _positive("sound_floor", sound_floor)
    hold_inertial_times = _positive("hold_inertial_times", hold_inertial_times)
    if not 0.0 <= zeta < 1.0:
        raise InputError(f"zeta must lie in [0, 1), got {zeta!r}")
    _rectangular(packing, "the triaxial test")
    law = packing.material.law
    check_target_pressure(law, pressure, 2.0 * float(packing.radii.mean()), "triaxial")
    probe = Engine.from_packing(packing, skin=s.skin * 2.0 * float(packing.radii.mean()))
    rate, inertia = _axial_rate(probe, pressure, strain_rate, inertia_number)
    meta = {"triaxial": True, "pressure": pressure, "strain_rate": rate, "to": to, "save_at": points, "zeta": zeta,
            "integral_time": integral_time, "sound_floor": sound_floor, "hold": hold,
            "hold_inertial_times": hold_inertial_times, "settings": s.to_dict(), "n": packing.n,
            "start": _fingerprint(packing)}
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
            "hold_modes": [st.metadata.get("hold") for st in states], "settings": s.to_dict()}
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


# =============================================================================== moduli along the path
VOIGT_COMPONENTS = {"C11": (0, 0), "C22": (1, 1), "C33": (2, 2), "C12": (0, 1), "C13": (0, 2), "C23": (1, 2),
                    "C44": (3, 3), "C55": (4, 4), "C66": (5, 5)}


def path_moduli(states, strains=None, *, sliding: str = "elastic") -> dict:
    """Tangent tensors of equilibrated states (the saved states of a triaxial test).

    Returns {"eps_a": (k,), "C11" … "C66": (k,) Pa (NaN where the tensor could not be
    computed), "bulk_modulus", "shear_modulus" (Voigt averages, Pa), "dq_deps_a",
    "dev_deps_a" (static triaxial prediction), "n_sliding", "errors": list of messages or
    None}.  Off-diagonal components
    are the symmetric parts (C_ab + C_ba)/2 (with prestress C lacks major symmetry at O(σ)).
    """
    states = list(states)
    eps = [float(p.metadata.get("eps_a", math.nan)) for p in states] if strains is None else [float(e) for e in strains]
    out = {"eps_a": np.asarray(eps)}
    names = list(VOIGT_COMPONENTS) + ["bulk_modulus", "shear_modulus", "dq_deps_a", "dev_deps_a", "n_sliding"]
    for nm in names:
        out[nm] = np.full(len(states), math.nan)
    out["errors"] = []
    for k, p in enumerate(states):
        try:
            r = elastic_tensor(p, sliding=sliding)
        except QuasistaticError as exc:
            out["errors"].append(f"state {k}: {exc}")
            continue
        out["errors"].append(None)
        cv = np.asarray(r.voigt)
        for nm, (a, b) in VOIGT_COMPONENTS.items():
            out[nm][k] = 0.5 * (cv[a, b] + cv[b, a])
        out["bulk_modulus"][k], out["shear_modulus"][k] = isotropic_projection(cv)
        out["dq_deps_a"][k], out["dev_deps_a"][k] = triaxial_response(cv, AXIAL)
        out["n_sliding"][k] = r.n_sliding
    return out


# =============================================================================== tangent check
@dataclass(frozen=True)
class TangentCheck:
    """Measured triaxial slopes at small amplitudes against the static prediction.

    Arrays (k,) over ``amplitudes``: ``strain`` the axial strain reached, ``dq_load``,
    ``dev_load`` the loading slopes (q(δ) − q0)/δ (Pa) and ε_v(δ)/δ, ``dq_unload``,
    ``dev_unload`` those of the return to ε_a = 0, ``err_*`` their relative deviations
    from the prediction ``predicted`` = (dq/dε_a, dε_v/dε_a) of triaxial_response(C);
    ``isotropic`` = (E, 1 − 2ν) of the isotropic projection; ``contacts_changed`` the
    number of contacts made or lost at +δ; ``sliding`` the contacts at the Coulomb limit
    at +δ; ``criteria`` the equilibrium tolerances used; ``reference`` its stress etc.
    """

    amplitudes: np.ndarray
    strain: np.ndarray
    dq_load: np.ndarray
    dev_load: np.ndarray
    dq_unload: np.ndarray
    dev_unload: np.ndarray
    predicted: tuple
    isotropic: tuple
    contacts_changed: np.ndarray
    sliding: np.ndarray
    criteria: dict
    reference: dict
    info: dict = field(default_factory=dict)

    def _err(self, x, k):
        return np.asarray(x) / self.predicted[k] - 1.0

    @property
    def err_dq_load(self):
        return self._err(self.dq_load, 0)

    @property
    def err_dev_load(self):
        return self._err(self.dev_load, 1)

    @property
    def err_dq_unload(self):
        return self._err(self.dq_unload, 0)

    @property
    def err_dev_unload(self):
        return self._err(self.dev_unload, 1)

    def to_dict(self) -> dict:
        d = {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(self).items()}
        for name in ("err_dq_load", "err_dev_load", "err_dq_unload", "err_dev_unload"):
            d[name] = np.asarray(getattr(self, name)).tolist()
        return d


def tangent_criteria(young: float, pressure: float, amplitude: float, precision: float = 1e-3) -> Criteria:
    """Equilibrium tolerances for measuring slopes to ``precision`` at strain ``amplitude``.

    A slope from two equilibria with stress errors ≤ tol·P is off by ≤ 2 tol P/(E δ); so
    tol = precision · E δ / (2 P) on the controlled stresses and on the force and torque
    residuals (a residual r ⟨F_N⟩ per grain displaces the grains by about r ⟨F_N⟩/K_N and
    the stress by about r P: measured in docs/triaxial.md), and tol² on E_kin/E_el (an
    energy, quadratic in the residual displacements).
    """
    tol = precision * young * amplitude / (2.0 * pressure)
    return Criteria(force=tol, torque=tol, pressure=tol, kinetic=tol * tol)


def tangent_check(packing: Packing, amplitudes=(1e-6, 1e-5, 1e-4), *, precision: float = 1e-3,
                  inertia: float = 1e-4, zeta: float = 0.98, sliding: str = "elastic",
                  settings: Settings | None = None, progress=True) -> TangentCheck:
    """Triaxial response of an equilibrated ``packing`` to small axial strain increments.

    The lateral stresses are held at their values in the packing, the cell stays rectangular.
    The state is first relaxed tightly at fixed ε_a (the reference); for each amplitude δ the
    axial strain is ramped from the reference to δ at inertia number ``inertia`` (damped MD,
    lateral stress control), the state is relaxed (FIRE, ε_a fixed), then ramped back to
    ε_a = 0 and relaxed again.  Tolerances: :func:`tangent_criteria` with the smallest
    amplitude and the static prediction (measurement error ≤ ``precision`` of the slope).
    The prediction is triaxial_response(C) of the relaxed reference state (``sliding`` as
    in elastic_tensor).
    """
    amps = sorted({_positive("amplitude", a) for a in np.atleast_1d(amplitudes)})
    if not amps:
        raise InputError("amplitudes: give at least one positive amplitude")
    if amps[-1] >= 0.1:
        raise InputError(f"amplitudes must be small strains (< 0.1), got {amps[-1]:g}")
    precision = _positive("precision", precision)
    inertia = _positive("inertia", inertia)
    _rectangular(packing, "the tangent check")
    s = Settings() if settings is None else settings
    law = packing.material.law
    t_cpu = _time.process_time()
    eng = Engine.from_packing(packing, skin=s.skin * 2.0 * float(packing.radii.mean()))
    fr = is_frictionless(law)
    c0 = eng.check(fr)
    lateral = np.diag(c0.stress).copy()
    if not np.all(lateral[list(LATERAL)] > 0):
        raise InputError("the packing carries no lateral compressive stress: is it an equilibrated, compressed state?")
    p_ref = float(np.mean(lateral[list(LATERAL)]))
    # tolerances from the prediction for the packing as given (the reference differs by ≪ 1 %)
    r_in = elastic_tensor(packing, sliding=sliding)
    dq_in, _ = triaxial_response(r_in.voigt, AXIAL)
    crit = tangent_criteria(dq_in, p_ref, amps[0], precision)
    run = Run(eng, s, progress=progress, final_frictionless=fr)
    _add_fields(run)
    ti = eng.inertial_time(p_ref)
    targets = (lateral[0], lateral[1], 0.0)
    h_ref = None

    def row(kind):
        return lambda c: _row(run.engine, c, kind, p_ref, h_ref, None, fr)

    def relax(name):
        c, ok = _relax(run, name, p_ref, targets, LATERAL, (0.0, 0.0, 0.0), crit, zeta=zeta,
                       tau=_tau(s, law) * ti, rate_cap=s.inertia / ti, max_times=s.max_inertial_times, ti=ti,
                       row=row(HOLD))
        if not ok:
            _fail(run, f"the tangent-check relaxation {name!r} (criteria {asdict(crit)})", c)
        return c

    c_ref = relax("reference")
    h_ref = np.diag(run.engine.H).copy()
    ref_state = run.engine.state_dict()
    ref_pack = _state_packing(run.engine, {})
    r = elastic_tensor(ref_pack, sliding=sliding)
    pred = triaxial_response(r.voigt, AXIAL)
    iso = (r.young_modulus, 1.0 - 2.0 * r.poisson_ratio)
    nc_ref = _contact_set(run.engine)

    def q_of(c):
        d = np.diag(c.stress)
        return d[AXIAL] - 0.5 * (d[0] + d[1])

    q_ref = q_of(c_ref)
    res = {k: [] for k in ("strain", "dq_load", "dev_load", "dq_unload", "dev_unload", "changed", "sliding")}
    for delta in amps:
        run.engine = Engine.from_state_dict(ref_state)
        _ramp(run, f"ramp +{delta:g}", p_ref, targets, 1.0 - delta, h_ref, inertia, ti, zeta, row(LOADING))
        c_up = relax(f"relax +{delta:g}")
        e_up = 1.0 - run.engine.H[AXIAL, AXIAL] / h_ref[AXIAL]
        v_up = 1.0 - run.engine.volume / float(np.prod(h_ref))
        res["changed"].append(len(_contact_set(run.engine) ^ nc_ref))
        res["sliding"].append(_n_sliding(run.engine))
        _ramp(run, f"ramp back {delta:g}", p_ref, targets, 1.0, h_ref, inertia, ti, zeta, row(LOADING))
        c_back = relax(f"relax back {delta:g}")
        e_back = 1.0 - run.engine.H[AXIAL, AXIAL] / h_ref[AXIAL]
        v_back = 1.0 - run.engine.volume / float(np.prod(h_ref))
        res["strain"].append(e_up)
        res["dq_load"].append((q_of(c_up) - q_ref) / e_up)
        res["dev_load"].append(v_up / e_up)
        res["dq_unload"].append((q_of(c_up) - q_of(c_back)) / (e_up - e_back))
        res["dev_unload"].append((v_up - v_back) / (e_up - e_back))
    ref = {"stress": np.asarray(c_ref.stress).tolist(), "lateral_targets": [float(targets[0]), float(targets[1])],
           "packing_fraction": c_ref.phi, "coordination": c_ref.z, "coordination_backbone": c_ref.zstar,
           "n_sliding_static": int(r.n_sliding),
           "n_contacts": c_ref.n_contacts, "force_residual": c_ref.force_residual}
    info = {"precision": precision, "inertia": inertia, "zeta": zeta, "sliding": sliding, "n": packing.n,
            "steps": work_steps(run.log), "cpu_seconds": _time.process_time() - t_cpu,
            "prestress_ratio": r.prestress_ratio, "log": run.log_arrays()}
    return TangentCheck(np.asarray(amps), np.asarray(res["strain"]), np.asarray(res["dq_load"]),
                        np.asarray(res["dev_load"]), np.asarray(res["dq_unload"]), np.asarray(res["dev_unload"]),
                        (float(pred[0]), float(pred[1])), (float(iso[0]), float(iso[1])),
                        np.asarray(res["changed"]), np.asarray(res["sliding"]), asdict(crit), ref, info)


def _ramp(run: Run, name: str, pressure: float, targets, ratio: float, h_ref, inertia: float, ti: float,
          zeta: float, row) -> None:
    """Damped MD bringing H33 to ``ratio`` × h_ref[2] at a constant rate of inertia number
    ``inertia`` (at least 20 steps), lateral stresses controlled at ``targets``."""
    s = run.settings
    run.begin(name)
    eng = run.engine
    eng.set_damping(zeta)
    eng.set_dt(_dt(eng, s, pressure))
    eng.set_fire(False)
    start = eng.H[AXIAL, AXIAL]
    goal = ratio * h_ref[AXIAL]
    lnr = math.log(goal / start)
    n = max(20, math.ceil(abs(lnr) / (inertia / ti * eng.dt)))
    rate = math.expm1(lnr / n) / eng.dt  # (1 + L dt)^n = goal / start
    eng.set_axis_control(targets, (True, True, False), (0.0, 0.0, rate), _tau(s, eng.law) * ti, s.inertia / ti)
    left = [n]

    def advance(e):
        m = min(s.check_every, left[0])
        e.run(m)
        left[0] -= m
        return m

    _loop(run, name, pressure, lambda c, d: left[0] == 0, advance, 10**15, 0, row)


def _contact_set(eng: Engine) -> set:
    mask = eng.contact_mask()
    i, j, k = eng.order[eng.pi[:eng.npair][mask]], eng.order[eng.pj[:eng.npair][mask]], eng.pk[:eng.npair][mask]
    return {(min(a, b), max(a, b), *(tuple(kk) if a < b else tuple(-kk))) for a, b, kk in zip(i, j, k)}


def _n_sliding(eng: Engine) -> int:
    cf = eng.contact_forces()
    ft = np.linalg.norm(cf.tangential_force, axis=1)
    return int(np.sum(ft >= eng.law.mu * cf.normal_force * (1.0 - 1e-9))) if eng.law.mu > 0 else 0
