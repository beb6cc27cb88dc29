"""Stress–dilatancy of triaxial curves (quasistatic.md.dilatancy) on curves where it is known."""

import numpy as np
import pytest

from quasistatic.errors import InputError
from quasistatic.md.dilatancy import StressDilatancy, dilatancy_curve, fit_stress_dilatancy, window_prediction

M, K = 0.88, 0.9
A, B = 0.05, 0.1  # ε_v = −A tanh(ε_a/B): dilatancy d = (A/B) sech²(ε_a/B), from 0.5 down to 0
H = 1e-4  # row spacing in ε_a


def _curve(noise=0.0, seed=0):
    e = np.arange(0.0, 0.6 + H / 2, H)
    ev = -A * np.tanh(e / B)
    d = (A / B) / np.cosh(e / B) ** 2
    q = M + K * d + noise * np.random.default_rng(seed).standard_normal(e.size)
    return {"eps_a": e, "q_p": q, "eps_v": ev}


def _d2_max():
    """max |d''| of the curve's dilatancy, on a fine grid (d = (A/B) sech² x, x = ε/B)."""
    x = np.linspace(0, 6, 60001)
    s2 = 1 / np.cosh(x) ** 2
    return float(np.max(np.abs((A / B**3) * (4 * s2 - 6 * s2**2))))


def test_fit_recovers_the_relation_within_the_difference_error():
    """Noise-free: q/P = M + k d exactly, and the moving average commutes with d/dε, so the
    only error is the central difference of the smoothed ε_v on the grid (spacing
    Δ = width/4): |δd| ≤ Δ²/6 max|d''| (the average does not raise |d''|)."""
    width = 0.04
    rel = fit_stress_dilatancy([_curve()], width=width, eps_min=0.03)
    err_d = (width / 4) ** 2 / 6 * _d2_max()
    _, _, d = dilatancy_curve(_curve(), width, 0.03)
    assert rel.rms <= K * err_d
    assert abs(rel.k - K) <= 2 * K * err_d / np.ptp(d)
    assert abs(rel.m - M) <= 2 * K * err_d
    assert rel.points == d.size and rel.width == width
    assert rel.predict([0.0, 0.1]) == pytest.approx([rel.m, rel.m + 0.1 * rel.k])


def test_fit_accepts_a_dict_and_averages_out_white_noise():
    """White noise σ = 0.03 on the rows: the moving average over 0.04/H = 400 rows leaves
    σ/20; k is then within a few of its standard errors of the exact value."""
    sigma = 0.03
    rel = fit_stress_dilatancy({"a": _curve(sigma, 1), "b": _curve(sigma, 2)}, width=0.04, eps_min=0.03)
    assert rel.rms == pytest.approx(sigma / 20, rel=0.5)
    _, _, d = dilatancy_curve(_curve(), 0.04, 0.03)
    # s.e. of a slope: residual / (std(d) √n_independent), one independent point per window width
    n_ind = 2 * (0.6 - 0.03) / 0.04
    assert abs(rel.k - K) <= 4 * (sigma / 20) / (d.std() * np.sqrt(n_ind))


def test_window_prediction_is_exact_on_the_relation_and_within_its_error_with_noise():
    rel = StressDilatancy(M, K, 0.0, 0, 0.04, 0.0)
    for a, b in ((0.0, 0.1), (0.05, 0.2), (0.3, 0.6), (0.01234, 0.0987)):
        w = window_prediction(_curve(), a, b, rel)
        # mean of M + k d over [a, b] is M + k (ε_v(a) − ε_v(b))/(b − a); the trapezoid rule
        # errs by H²/12 max|q''| (q'' = k d'')
        # (ε_v interpolated linearly between rows at ends off the rows: H²/8 max|ε_v''| at each)
        interp = 2 * H**2 / 8 * (A / B**2) * 0.77 / (b - a) * K  # max |2 sech²x tanh x| = 0.7698
        assert w["predicted"] == pytest.approx(M + K * (A * np.tanh(b / B) - A * np.tanh(a / B)) / (b - a),
                                               abs=interp + 1e-13)
        assert abs(w["residual"]) <= H**2 / 12 * K * _d2_max() + 2 * interp + 1e-13
        assert w["excess"] == pytest.approx(w["observed"] - M)
    hits = []
    for seed in range(20):
        w = window_prediction(_curve(0.03, seed), 0.08, 0.22, rel)
        hits.append(abs(w["residual_in_sem"]) <= 3)
    assert sum(hits) >= 18  # 3 s.e.: 99.7 % each (the s.e. from the correlation length ~ 1 row)


def test_bad_curves_are_refused_with_the_field_named():
    c = _curve()
    with pytest.raises(InputError, match="eps_v"):
        fit_stress_dilatancy([{"eps_a": c["eps_a"], "q_p": c["q_p"]}])
    with pytest.raises(InputError, match="eps_a is not increasing"):
        dilatancy_curve({**c, "eps_a": c["eps_a"][::-1]})
    bad = dict(c, q_p=c["q_p"].copy())
    bad["q_p"][7] = np.nan
    with pytest.raises(InputError, match=r"q_p has non-finite values \(row 7\)"):
        dilatancy_curve(bad)
    with pytest.raises(InputError, match="shape"):
        dilatancy_curve({**c, "q_p": c["q_p"][:-1]})
    with pytest.raises(InputError, match="not inside"):
        window_prediction(c, 0.5, 0.7, StressDilatancy(M, K, 0, 0, 0.04, 0))
    with pytest.raises(InputError, match="too short"):
        dilatancy_curve(c, width=0.3)
    with pytest.raises(InputError, match="no curves"):
        fit_stress_dilatancy([])
    flat = {"eps_a": c["eps_a"], "q_p": c["q_p"], "eps_v": 0 * c["eps_v"]}
    with pytest.raises(InputError, match="constant"):
        fit_stress_dilatancy([flat])


def test_plot_stress_dilatancy(tmp_path):
    from quasistatic.plots import plot_stress_dilatancy

    rel = fit_stress_dilatancy([_curve(0.03, 1)])
    out = tmp_path / "sd.png"
    plot_stress_dilatancy([("A1", _curve(0.03, 1)), ("D1", _curve(0.03, 2))], rel, out, along=["D1"])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(InputError, match="unknown curves"):
        plot_stress_dilatancy([("A1", _curve())], rel, tmp_path / "x.png", along=["Z9"])
    with pytest.raises(InputError, match="no curves"):
        plot_stress_dilatancy([], rel, tmp_path / "x.png")
