"""Recorded triaxial tests side by side (quasistatic.md.comparison, `quasistatic triaxial-report`),
on synthetic records whose peak, critical state and stress–dilatancy are known exactly."""

import json

import numpy as np
import pytest

from quasistatic import io
from quasistatic.cli import main
from quasistatic.errors import InputError
from quasistatic.lattices import lattice
from quasistatic.md.comparison import compare_triaxial
from quasistatic.md.statistics import LOADING

M, K, H = 0.88, 0.9, 1e-4


def record(amplitude: float, scale: float, phi0: float, end: float = 0.6) -> dict:
    """A loading record with ε_v = −a tanh(ε_a/b) (dilatancy d = (a/b) sech²) and q/P = M + k d
    exactly; Φ = Φ0 (1 − 0)/(1 − ε_v); lateral stresses exact, z* and moments constant."""
    e = np.arange(0.0, end + H / 2, H)
    ev = -amplitude * np.tanh(e / scale)
    d = (amplitude / scale) / np.cosh(e / scale) ** 2
    n = e.size
    return {"kind": np.full(n, LOADING), "step": np.arange(n), "eps_a": e, "eps_v": ev, "q_p": M + K * d,
            "packing_fraction": phi0 / (1 - ev), "s1_p": np.ones(n), "s2_p": np.ones(n),
            "coordination_backbone": np.full(n, 4.7),
            "n2": np.full(n, 0.4), "n4": np.full(n, 0.25)}


def records():
    return {"A1": record(0.06, 0.08, 0.637), "A2": record(0.05, 0.07, 0.636), "D1": record(0.01, 0.1, 0.600),
            "D2": record(-0.005, 0.05, 0.590, end=0.4)}


def test_compare_recovers_peak_critical_state_groups_and_the_relation():
    res = compare_triaxial(records(), critical_from=0.3, calibrate="A", window=(0.08, 0.22))
    s = res["samples"]
    # dense: the maximum sits at the start (d largest), q/P = M + k a/b at eps 0.005 (smoothing 0.01)
    assert s["A1"]["q_peak_p"] == pytest.approx(M + K * 0.06 / 0.08, rel=1e-3)
    assert s["A1"]["packing_fraction_initial"] == 0.637 and s["D2"]["eps_a_max"] == pytest.approx(0.4)
    for v in s.values():  # critical window: d < 1e-4 at eps >= 0.3 for these scales, so q/P = M to 1e-4
        assert v["critical"]["q_p"] == pytest.approx(M, abs=K * 0.06 / 0.08 * 4 * np.exp(-2 * 0.3 / 0.08) + 1e-12)
    assert res["groups"]["A"]["n_tests"] == 2 and res["groups"]["D"]["n_tests"] == 2
    assert res["groups"]["A"]["packing_fraction_initial"] == pytest.approx([0.6365, np.std([0.637, 0.636], ddof=1)])
    sd = res["stress_dilatancy"]
    assert sd["calibrated_on"] == ["A1", "A2"]
    assert sd["m"] == pytest.approx(M, abs=2e-3) and sd["k"] == pytest.approx(K, rel=1e-2)
    # the window mean is M + K d̄ (d̄ = Δε_v/Δε_a over the window): residual = (M − m) + (K − k) d̄, plus
    # the trapezoid rule's H²/12 K max|d''| (≤ 1.8e-7 for A1, the sharpest) and the ends' interpolation
    # 2 K H²/8 max|ε_v''|/(b − a) (≤ 1.2e-7): 5e-7
    for k, w in sd["windows"].items():
        assert abs(w["residual"]) <= abs(sd["m"] - M) + abs(sd["k"] - K) * abs(w["dilatancy"]) + 5e-7, k
    assert sd["windows"]["D2"]["dilatancy"] < 0  # contracting: below M


def test_compare_skips_windows_outside_a_test_and_refuses_bad_records():
    res = compare_triaxial(records(), window=(0.3, 0.5), critical_from=0.45)
    assert "skipped" in res["stress_dilatancy"]["windows"]["D2"]
    assert "critical" not in res["samples"]["D2"]  # it ends at 0.4: no critical window, the group from D1 alone
    d1 = res["samples"]["D1"]["critical"]["q_p"]
    assert res["groups"]["D"]["q_p"][0] == d1 and np.isnan(res["groups"]["D"]["q_p"][1])
    assert res["stress_dilatancy"]["calibrated_on"] == ["A1", "A2", "D1", "D2"]
    with pytest.raises(InputError, match="no record label starts with it"):
        compare_triaxial(records(), calibrate="Z")
    bad = records()
    del bad["D1"]["eps_v"]
    with pytest.raises(InputError, match="D1: not a triaxial record.*eps_v"):
        compare_triaxial(bad)
    with pytest.raises(InputError, match="no records"):
        compare_triaxial({})


@pytest.fixture
def files(tmp_path):
    pack = lattice("sc", 2)
    out = {}
    for k, r in records().items():
        out[k] = tmp_path / f"{k}.h5"
        io.save(out[k], pack, log=r)
    return out


def test_cli_triaxial_report(files, tmp_path, capsys):
    args = [str(f) for f in files.values()]
    assert main(["triaxial-report", *args, "--from", "0.3", "--calibrate", "A", "--window", "0.08,0.22",
                 "--plot", str(tmp_path / "c.png"), "--dilatancy-plot", str(tmp_path / "d.png")]) == 0
    out = capsys.readouterr()
    assert "stress-dilatancy on A1, A2" in out.out and "excess over M" in out.out
    assert "group" in out.out and "drawn in" in out.err
    for name in ("c.png", "d.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["triaxial-report", f"dense={files['A1']}", str(files["D1"]), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d["samples"]) == {"dense", "D1"} and d["files"]["dense"] == str(files["A1"])
    assert d["samples"]["D1"]["critical"]["q_p"] == pytest.approx(M, abs=1e-3)


@pytest.mark.parametrize("extra, message", [
    (["--window", "0.2"], "--window '0.2': expected A,B"),
    (["--window", "0.3,0.1"], "expected 0 <= A < B"),
    (["--from", "1.5"], "--from must lie in"),
    (["--plot", "x.bmp"], "--plot x.bmp: unknown picture format"),
    (["--calibrate", "Q"], "no record label starts with it"),
])
def test_cli_triaxial_report_bad_input(files, capsys, extra, message):
    assert main(["triaxial-report", str(files["A1"]), str(files["D1"]), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_cli_triaxial_report_bad_files(files, tmp_path, capsys):
    plain = tmp_path / "plain.h5"
    io.save(plain, lattice("sc", 2))
    assert main(["triaxial-report", str(plain)]) == 2
    assert "no /log in the file" in capsys.readouterr().err
    assert main(["triaxial-report", str(files["A1"]), f"A1={files['D1']}"]) == 2
    assert "label 'A1' given twice" in capsys.readouterr().err
    assert main(["triaxial-report", str(tmp_path / "none.h5")]) == 2
    assert "Traceback" not in capsys.readouterr().err
