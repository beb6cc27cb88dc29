"""Several recorded triaxial tests side by side: peak, critical state, groups, stress–dilatancy.

The analysis behind ``quasistatic triaxial-report``: each record (the /log of a
``quasistatic triaxial`` output) is summarised by :func:`~quasistatic.md.statistics.triaxial_summary`;
records whose labels share their first letter (A1, A2 …) form a group, given as mean and
sample standard deviation; the stress–dilatancy line q/P = M + k d
(:mod:`quasistatic.md.dilatancy`) is fitted on the records chosen by ``calibrate`` and,
given a window, predicts each record's mean q/P there from its volume change.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from .dilatancy import fit_stress_dilatancy, window_prediction
from .statistics import LOADING, loading_rows, triaxial_summary

#: per-sample values reported (keys of the summary, then of its critical state)
SAMPLE_KEYS = ("packing_fraction_initial", "q_peak_p", "eps_peak", "friction_angle_peak_deg", "packing_fraction_max",
               "eps_packing_fraction_max", "eps_a_max")
CRITICAL_KEYS = ("q_p", "q_p_sem", "friction_angle_critical_deg", "packing_fraction", "coordination_backbone", "n2",
                 "dilatancy")


def _check_record(label: str, record: dict) -> dict:
    missing = [k for k in ("kind", "eps_a", "q_p", "eps_v", "packing_fraction") if k not in record]
    if missing:
        raise InputError(f"{label}: not a triaxial record (no log field {', '.join(missing)}); "
                         "expected the output of quasistatic triaxial")
    rows = loading_rows(record)
    if rows["eps_a"].size < 8:
        raise InputError(f"{label}: {rows['eps_a'].size} loading rows (kind {LOADING}); a test needs at least 8")
    return rows


def compare_triaxial(records: dict, *, critical_from: float | None = None, calibrate: str | None = None,
                     window: tuple[float, float] | None = None, width: float = 0.04,
                     eps_min: float = 0.03) -> dict:
    """Summaries of several triaxial records.

    records: {label: record}; critical_from: the critical state averaged over ε_a ≥ this
    (default: the last 0.1 of each test); calibrate: fit the stress–dilatancy line on the
    records whose label starts with this (default: all); window (a, b): predict each
    record's mean q/P over ε_a ∈ [a, b] from its volume change (records that do not
    cover it are skipped, with the reason); width, eps_min: of the fit
    (:func:`~quasistatic.md.dilatancy.fit_stress_dilatancy`).

    Returns {"samples": {label: {...}}, "groups": {letter: {"n_tests", key: [mean, std]}},
    "stress_dilatancy": {"calibrated_on": [...], "m", "k", "rms", "points", "width",
    "eps_min", "windows": {label: window_prediction or {"skipped": reason}}}}.
    """
    if not records:
        raise InputError("compare_triaxial: no records")
    curves = {k: _check_record(k, r) for k, r in records.items()}
    samples = {}
    for k, r in records.items():
        sm = triaxial_summary(r, critical_from=critical_from)
        s = {key: sm.get(key, math.nan) for key in SAMPLE_KEYS}
        if "critical" in sm:
            s["critical"] = {key: sm["critical"][key] for key in CRITICAL_KEYS}
            s["critical"]["window"] = sm["critical"]["window"]
        samples[k] = s
    groups = {}
    for letter in sorted({k[:1] for k in samples}):
        members = [samples[k] for k in samples if k[:1] == letter]
        g = {"n_tests": len(members)}
        for key in ("q_peak_p", "packing_fraction_initial"):
            g[key] = _mean_std([m[key] for m in members])
        for key in ("q_p", "friction_angle_critical_deg", "packing_fraction", "coordination_backbone"):
            g[key] = _mean_std([m["critical"][key] for m in members if "critical" in m])
        groups[letter] = g
    chosen = {k: c for k, c in curves.items() if calibrate is None or k.startswith(calibrate)}
    if not chosen:
        raise InputError(f"--calibrate {calibrate!r}: no record label starts with it (labels: {sorted(curves)})")
    rel = fit_stress_dilatancy(chosen, width=width, eps_min=eps_min)
    sd = {"calibrated_on": sorted(chosen), **rel.__dict__, "windows": {}}
    if window is not None:
        a, b = window
        for k, c in curves.items():
            if not (c["eps_a"][0] <= a < b <= c["eps_a"][-1]):
                sd["windows"][k] = {"skipped": f"the test covers eps_a {c['eps_a'][0]:.3g}..{c['eps_a'][-1]:.3g}"}
            else:
                sd["windows"][k] = window_prediction(c, a, b, rel, what=k)
    return {"samples": samples, "groups": groups, "stress_dilatancy": sd}


def _mean_std(values) -> list[float]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if v.size == 0:
        return [math.nan, math.nan]
    return [float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else math.nan]
