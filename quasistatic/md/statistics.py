"""Statistics of triaxial records: their columns, per-phase costs, moving averages, the
standard error of a correlated mean, and the summary of a test (peak, critical state).

A record (the log of :func:`quasistatic.md.triaxial_compression`, or of another code's
test) is a dict of 1-D arrays, one entry per check: the columns of the protocol's Run
(``phase``, ``step``, ``phi``, ``zstar`` …) and :data:`FIELDS`.  Nothing here runs MD.
Conventions (docs/triaxial.md): strains and stresses compression positive, ε_a the axial
strain, q = σ33 − (σ11+σ22)/2.
"""

from __future__ import annotations

import math

import numpy as np

#: columns a triaxial test adds to the run log (one value per check, as the Run's own columns)
FIELDS = ("kind", "eps_a", "eps_1", "eps_2", "eps_v", "q_p", "s1_p", "s2_p", "s3_p", "q_static_p", "n2", "n4",
          "cpu_s")
#: values of the "kind" column
PREPARE, LOADING, HOLD = 0, 1, 2


def friction_angle(q_over_p: float) -> float:
    """φ (degrees) from q/P = 2 sin φ / (1 − sin φ), i.e. sin φ = (q/P) / (2 + q/P)."""
    return float(np.degrees(np.arcsin(q_over_p / (2.0 + q_over_p))))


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


def autocorrelation(x: np.ndarray) -> np.ndarray:
    """Normalised autocorrelation (n,) of x (n,) at the lags k = 0 … n−1,
    Σ_i x_i x_{i+k} / Σ_i x_i² (centre x first for that of its fluctuations).

    By FFT, zero-padded to at least 2n − 1 points so that no lag wraps around: O(n log n),
    where the direct sum is O(n²) (seconds at n = 40 000).
    """
    x = np.asarray(x, float)
    n = x.size
    nfft = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(x, nfft)
    return np.fft.irfft(f.real**2 + f.imag**2, nfft)[:n] / np.dot(x, x)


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
    ac = autocorrelation(x)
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
