"""The unloading-tangent check: MD triaxial slopes at small strains against the static
prediction triaxial_response(C) of the stiffness-matrix tensor (docs/triaxial.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import quasistatic as q
from quasistatic import io
from quasistatic.cli import main
from quasistatic.elasticity import elastic_tensor, triaxial_response
from quasistatic.md import prepare_state
from quasistatic.md.tangent import tangent_check, tangent_criteria

P = 1e5
N = 120  # A state: frictionless assembly, all springs zero at the start


@pytest.fixture(scope="module")
def state_a():
    return prepare_state("A", n=N, pressure=P, seed=2, progress=False)


@pytest.fixture(scope="module")
def check(state_a):
    return tangent_check(state_a, (1e-6, 1e-4), progress=False)


def test_criteria_follow_the_error_budget():
    """tol = precision · E δ / (2 P): two stress errors of tol·P move a slope by ≤ precision."""
    c = tangent_criteria(4000 * P, P, 1e-6, 1e-3)
    assert c.pressure == pytest.approx(2e-6) and c.force == c.pressure == c.torque
    assert c.kinetic == pytest.approx(4e-12)


def test_smallest_amplitude_agrees_with_the_static_tangent(state_a, check):
    """At δ = 1e-6 ≪ h/d ≈ 1.2e-4 (100 kPa) the response is elastic: the measured slopes
    (loading and unloading, dq/dε_a and dε_v/dε_a) agree with the prediction within the
    measurement error (1e-3 by the tolerances) plus the rescaling of F_T on unloading, of
    relative order δ l/(2h) ≈ 0.4 % here (docs/triaxial.md): we require 2 %."""
    r = check
    for name in ("err_dq_load", "err_dq_unload", "err_dev_load", "err_dev_unload"):
        assert abs(getattr(r, name)[0]) < 0.02, (name, getattr(r, name))
    assert r.strain[0] == pytest.approx(1e-6, rel=1e-9)
    # contacts can only change where a gap or an overlap is within reach of the strain:
    # relative normal motions are δ·l affine, a few times that non-affine (factor 3)
    assert r.contacts_changed[0] <= _pairs_within(state_a, 3 * 1e-6)
    # the comparison has teeth: the affine tensor predicts a slope off by far more than 2 %
    aff, _ = triaxial_response(elastic_tensor(state_a).affine)
    assert abs(r.dq_load[0] / aff - 1) > 0.1
    # the prediction is that of the relaxed reference state (close to the input's)
    assert r.predicted[0] == pytest.approx(triaxial_response(elastic_tensor(state_a).voigt)[0], rel=1e-2)


def _pairs_within(packing, reach: float) -> int:
    """Pairs whose gap or overlap is below ``reach`` × (R_i + R_j): those a strain of that
    order can close or open."""
    s = packing.box.fractional(packing.positions)
    ds = s[None, :, :] - s[:, None, :]
    ds -= np.round(ds)
    r = np.linalg.norm(ds @ packing.box.matrix.T, axis=2)
    rr = packing.radii[:, None] + packing.radii[None, :]
    iu = np.triu_indices(packing.n, 1)
    return int(np.sum(np.abs(r[iu] - rr[iu]) < reach * rr[iu]))


def test_large_amplitude_is_not_elastic(check):
    """δ = 1e-4 ≈ h/d: contacts open or slide, and the slope falls below the tangent."""
    r = check
    assert r.contacts_changed[1] > 0 or r.sliding[1] > r.sliding[0]
    assert r.dq_load[1] < r.dq_load[0]


def test_cli_check_tangent(tmp_path, state_a, capsys):
    f = tmp_path / "a.h5"
    io.save(f, state_a)
    out, png = tmp_path / "tc.h5", tmp_path / "tc.png"
    assert main(["check-tangent", str(f), "--amplitudes", "1e-6", "--quiet", "--json", "--plot", str(png),
                 "-o", str(out)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["dq_load"]) == 1 and abs(d["err_dq_load"][0]) < 0.02
    data = Path(png).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert io.load_results(out)["tangent_check"]["amplitudes"] == [1e-6]
    assert main(["check-tangent", str(f), "--amplitudes", "1e-6", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "static prediction" in text and "1e-06" in text


@pytest.mark.parametrize("args, message", [
    (["--amplitudes", "0"], "must be positive"),
    (["--amplitudes", "1e-6,x"], "comma-separated"),
    (["--amplitudes", "0.2"], "small strains"),
    (["--precision", "-1"], "--precision must be positive"),
])
def test_cli_check_tangent_bad_input(tmp_path, state_a, capsys, args, message):
    f = tmp_path / "a.h5"
    io.save(f, state_a)
    assert main(["check-tangent", str(f), *args, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert main(["check-tangent", str(tmp_path / "none.h5"), "--quiet"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_bad_input(state_a):
    with pytest.raises(q.InputError, match="amplitude"):
        tangent_check(state_a, (), progress=False)
    with pytest.raises(q.InputError, match="amplitude"):
        tangent_check(state_a, (-1e-6,), progress=False)
    sheared = state_a.deformed(np.array([[1, 0.01, 0], [0, 1, 0], [0, 0, 1]])).wrapped()
    with pytest.raises(q.InputError, match="rectangular"):
        tangent_check(sheared, (1e-6,), progress=False)
