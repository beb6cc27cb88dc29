"""Stress–dilatancy of triaxial curves: q/P = M + k d, d = −dε_v/dε_a.

Taylor's energy balance for σ11 = σ22 = P: the work rate per unit volume is
P dε_v + q dε_a (compression positive); if friction dissipates M P dε_a, then
q/P = M + d with d = −dε_v/dε_a the dilatancy rate (d > 0: the sample dilates), i.e.
k = 1.  :func:`fit_stress_dilatancy` measures M and k on recorded curves;
:func:`window_prediction` predicts the mean q/P over a stretch of ε_a from the volume
change alone, which needs no derivative: averaged over [a, b], M + k d gives
M + k (ε_v(a) − ε_v(b))/(b − a).  A sample that dilates while its deviator is mobilised
is thus above q/P = M by k d: a sample approaching the critical state by dilation
approaches it from above (docs/triaxial.md, "Why the D samples show a maximum").

A curve is a dict of 1-D arrays of equal length with keys ``eps_a`` (increasing),
``q_p`` and ``eps_v``: the loading rows of a `quasistatic triaxial` record
(:func:`quasistatic.md.statistics.loading_rows`) or any other code's curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .statistics import correlated_sem, moving_average

KEYS = ("eps_a", "q_p", "eps_v")


@dataclass(frozen=True)
class StressDilatancy:
    """q/P = m + k d fitted to smoothed curves.

    m: q/P at zero dilatancy (the critical value); k: the slope (Taylor: 1); rms: the r.m.s.
    residual of the smoothed q/P about the line; points: grid points used (spacing
    width/4, so neighbours are correlated: rms, not a standard error, is the quality);
    width: the ε_a width of the moving averages; eps_min: the first ε_a used.
    """

    m: float
    k: float
    rms: float
    points: int
    width: float
    eps_min: float

    @classmethod
    def from_dict(cls, d: dict) -> StressDilatancy:
        """The relation from a dict holding its fields (extra keys ignored), e.g. a JSON record."""
        return cls(**{f: d[f] for f in cls.__dataclass_fields__})

    def predict(self, d):
        """q/P at dilatancy rate d (scalar or array)."""
        return self.m + self.k * np.asarray(d, float)


def _curve(curve: dict, what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    missing = [k for k in KEYS if k not in curve]
    if missing:
        raise InputError(f"{what}: no field {', '.join(missing)} (a curve needs {', '.join(KEYS)})")
    e, q, v = (np.asarray(curve[k], float) for k in KEYS)
    for name, a in zip(KEYS, (e, q, v)):
        if a.ndim != 1 or a.size != e.size:
            raise InputError(f"{what}: field {name} has shape {a.shape}, eps_a has {e.shape}")
        if not np.all(np.isfinite(a)):
            raise InputError(f"{what}: field {name} has non-finite values (row {int(np.argmin(np.isfinite(a)))})")
    if e.size < 8:
        raise InputError(f"{what}: {e.size} rows, a curve needs at least 8")
    if np.any(np.diff(e) <= 0):
        raise InputError(f"{what}: field eps_a is not increasing (row {int(np.argmax(np.diff(e) <= 0)) + 1})")
    return e, q, v


def dilatancy_curve(curve: dict, width: float = 0.04, eps_min: float = 0.0, what: str = "curve"):
    """(ε_a grid, smoothed q/P, d = −dε_v/dε_a) on a uniform grid of spacing width/4 (d by
    central differences of the smoothed ε_v).

    Both q/P and ε_v are moving averages over ``width`` of ε_a (:func:`moving_average`);
    the grid stays ``width`` inside the curve's ends so that every average is a full one.
    """
    if not width > 0:
        raise InputError(f"{what}: width must be > 0, got {width}")
    e, q, v = _curve(curve, what)
    lo, hi = max(eps_min, e[0] + width), e[-1] - width
    if hi - lo < width:
        raise InputError(f"{what}: eps_a spans {e[0]:.3g}..{e[-1]:.3g}, too short for width {width} "
                         f"from eps_min {eps_min}")
    h = width / 4
    g = lo + h * np.arange(int((hi - lo) / h) + 1)
    qs = np.interp(g, e, moving_average(q, e, width))
    # central differences at every point (one grid step beyond each end, still inside the curve)
    vs = np.interp(np.concatenate([[g[0] - h], g, [g[-1] + h]]), e, moving_average(v, e, width))
    return g, qs, -(vs[2:] - vs[:-2]) / (2 * h)


def fit_stress_dilatancy(curves, *, width: float = 0.04, eps_min: float = 0.03) -> StressDilatancy:
    """Least-squares line q/P = m + k d through the smoothed points of all ``curves``
    with ε_a ≥ eps_min (the elastic start, where q/P is still being mobilised, left out).

    curves: an iterable of curves or a dict {label: curve}.  The moving average biases d
    and q/P by O(width² × curvature), and the noise left in d (a derivative) biases k low
    (errors in the variable): the wider the window the smaller that bias, the coarser the
    curve; 0.04 is the widest window that still resolves a dense sample's peak (at
    ε_a ≈ 0.03–0.05, docs/triaxial.md).
    """
    items = curves.items() if isinstance(curves, dict) else enumerate(curves)
    xs, ys = [], []
    for label, c in items:
        _, q, d = dilatancy_curve(c, width, eps_min, what=f"curve {label}")
        xs.append(d)
        ys.append(q)
    if not xs:
        raise InputError("fit_stress_dilatancy: no curves")
    x, y = np.concatenate(xs), np.concatenate(ys)
    if np.ptp(x) == 0:
        raise InputError("fit_stress_dilatancy: the dilatancy rate is constant over the curves: no slope")
    a = np.vstack([np.ones_like(x), x]).T
    (m, k), *_ = np.linalg.lstsq(a, y, rcond=None)
    return StressDilatancy(float(m), float(k), float(np.sqrt(np.mean((y - m - k * x) ** 2))), int(x.size),
                           float(width), float(eps_min))


def window_prediction(curve: dict, start: float, end: float, relation: StressDilatancy,
                      what: str = "curve") -> dict:
    """Mean q/P over ε_a ∈ [start, end] against the stress–dilatancy prediction.

    observed: the trapezoid mean of the raw q/P; sem: its standard error from the
    correlation length of the fluctuations (:func:`correlated_sem`; it takes the window as
    stationary, so over a stretch where q/P trends it measures the trend too and is an
    upper bound); dilatancy: the mean
    rate (ε_v(start) − ε_v(end))/(end − start), ε_v interpolated (its noise is far below
    q/P's); predicted: relation.m + relation.k × dilatancy; excess: observed − relation.m.
    """
    e, q, v = _curve(curve, what)
    if not (e[0] <= start < end <= e[-1]):
        raise InputError(f"{what}: window [{start}, {end}] is not inside eps_a {e[0]:.3g}..{e[-1]:.3g}")
    m = (e >= start) & (e <= end)
    if np.count_nonzero(m) < 8:
        raise InputError(f"{what}: {np.count_nonzero(m)} rows in [{start}, {end}], need at least 8")
    ee = np.concatenate([[start], e[m], [end]])
    qq = np.concatenate([[np.interp(start, e, q)], q[m], [np.interp(end, e, q)]])
    observed = float(np.trapezoid(qq, ee) / (end - start))
    ell, sem = correlated_sem(q[m], e[m])
    d = float((np.interp(start, e, v) - np.interp(end, e, v)) / (end - start))
    predicted = float(relation.predict(d))
    return {"window": [float(start), float(end)], "observed": observed, "sem": sem, "correlation_length": ell,
            "dilatancy": d, "predicted": predicted, "excess": observed - relation.m,
            "residual": observed - predicted,
            "residual_in_sem": (observed - predicted) / sem if sem and math.isfinite(sem) else math.nan}
