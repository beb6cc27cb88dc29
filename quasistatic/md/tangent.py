"""Checks of the static method against MD along triaxial paths: the tangent moduli of
saved states and the measured response to small axial strain increments.

:func:`path_moduli` computes the static tangent tensors of equilibrated states (the states
a triaxial test saves); :func:`tangent_check` strains an equilibrated packing by small axial
increments with the MD of :mod:`quasistatic.md.triaxial` (lateral stresses held), and
compares the measured slopes, loading and unloading, with the static prediction;
:func:`tangent_criteria` gives the equilibrium tolerances such a measurement needs.
Conventions: docs/triaxial.md.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import asdict, dataclass, field

import numpy as np

from ..elasticity import elastic_tensor, isotropic_projection, triaxial_response
from ..errors import InputError, QuasistaticError
from ..laws import is_frictionless
from ..packing import Packing
from ..validation import positive
from .engine import Engine
from .protocol import Criteria, Run, Settings, _dt, _tau
from .statistics import HOLD, LOADING, work_steps
from .triaxial import AXIAL, LATERAL, _add_fields, _fail, _loop, _rectangular, _relax, _row, _state_packing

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
    amps = sorted({positive("amplitude", a) for a in np.atleast_1d(amplitudes)})
    if not amps:
        raise InputError("amplitudes: give at least one positive amplitude")
    if amps[-1] >= 0.1:
        raise InputError(f"amplitudes must be small strains (< 0.1), got {amps[-1]:g}")
    precision = positive("precision", precision)
    inertia = positive("inertia", inertia)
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
