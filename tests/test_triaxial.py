"""Triaxial compression by MD: the static prediction under the triaxial boundary conditions,
the boundary conditions of the MD test, saved states, resume, moduli along the path, CLI,
pictures.  The validation at N = 4000 (peak, dilatancy, critical state) is marked slow."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from builders import interrupting_progress

import quasistatic as q
from quasistatic import io
from quasistatic.cli import main
from quasistatic.elasticity import elastic_tensor, triaxial_response
from quasistatic.equilibrium import equilibrium_report
from quasistatic.lattices import lattice, lattice_constant
from quasistatic.md import prepare_state
from quasistatic.md.protocol import Settings
from quasistatic.md.statistics import FIELDS, LOADING, PREPARE, autocorrelation, correlated_sem, friction_angle, triaxial_summary
from quasistatic.md.tangent import path_moduli
from quasistatic.md.triaxial import triaxial_compression

D = 1e-3
P = 1e5
N = 150  # small enough for seconds: κ = (E/P)^(2/3) ≈ 8000, τ_i/dt ≈ 1100 steps
I_RATE = 1e-3


# ------------------------------------------------------------------ static prediction
def test_fcc_triaxial_prediction_is_the_closed_form():
    """FCC (cubic) without prestress: C11 = 2(K_N + K_T)/a, C12 = (K_N − K_T)/a (docs/theory.md §6),
    so under the triaxial conditions dq/dε_a = E = (C11 − C12)(C11 + 2 C12)/(C11 + C12) and
    dε_v/dε_a = 1 − 2ν, ν = C12/(C11 + C12) (docs/triaxial.md).  C is exactly affine for a
    Bravais lattice, so the comparison is to rounding: 1e-12."""
    law = q.HertzMindlin(70e9, 0.3, 0.3)
    h = 1e-4 * D
    a_star = math.sqrt(D / 4 * h)
    kn, kt = 2 * law.e_star * a_star, 8 * law.g_star * a_star
    a = lattice_constant("fcc", D, 1e-4)
    c11, c12 = 2 * (kn + kt) / a, (kn - kt) / a
    young = (c11 - c12) * (c11 + 2 * c12) / (c11 + c12)
    nu = c12 / (c11 + c12)
    assert nu == pytest.approx((kn - kt) / (3 * kn + kt), rel=1e-14)
    r = elastic_tensor(lattice("fcc", 3, D, 1e-4), prestress=False)
    for axis in (0, 1, 2):
        dq, dev = triaxial_response(r.voigt, axis)
        assert dq == pytest.approx(young, rel=1e-12)
        assert dev == pytest.approx(1 - 2 * nu, rel=1e-12)


def test_triaxial_prediction_solves_the_normal_block():
    """Any C (anisotropic, without major symmetry, with normal–shear coupling): shear strains
    are zero by the boundary conditions, so only the normal block C_n enters; with
    S = C_n⁻¹, dq/dε_a = 1/S33 and dε_v/dε_a = (S13 + S23 + S33)/S33.  Linear algebra only:
    agreement to rounding (1e-12)."""
    rng = np.random.default_rng(3)
    m = rng.normal(size=(6, 6))
    c = m @ m.T + 6 * np.eye(6) + 0.05 * rng.normal(size=(6, 6))  # non-symmetric, well conditioned
    for axis in (0, 1, 2):
        s = np.linalg.inv(c[:3, :3])
        dq, dev = triaxial_response(c, axis)
        assert dq == pytest.approx(1 / s[axis, axis], rel=1e-12)
        assert dev == pytest.approx(s[:, axis].sum() / s[axis, axis], rel=1e-12)
    c2 = c.copy()
    c2[:3, 3:] += 1.0  # normal–shear coupling does not enter (shear strain held at zero)
    assert triaxial_response(c2) == pytest.approx(triaxial_response(c), rel=1e-14)


def test_friction_angle_and_summary_on_a_known_curve():
    """q/P = 2 sin φ/(1 − sin φ); the summary finds the peak and the plateau of a synthetic curve."""
    assert friction_angle(2 * math.sin(math.radians(20)) / (1 - math.sin(math.radians(20)))) == pytest.approx(20)
    ea = np.linspace(0, 0.4, 2001)
    qp = 1.04 + 0.4 * np.exp(-((ea - 0.05) / 0.02) ** 2)  # peak 1.44 at 0.05, plateau 1.04
    rec = {"kind": np.full(ea.size, LOADING), "step": np.arange(ea.size), "eps_a": ea, "q_p": qp,
           "eps_v": -0.5 * ea, "packing_fraction": np.full(ea.size, 0.6),
           "coordination_backbone": np.full(ea.size, 4.2),
           "n2": np.full(ea.size, 0.36), "n4": np.full(ea.size, 0.22), "s1_p": np.ones(ea.size),
           "s2_p": np.ones(ea.size)}
    sm = triaxial_summary(rec)
    assert sm["eps_peak"] == pytest.approx(0.05, abs=1e-3)
    # moving average over ±h = ±0.005 of exp(−x²/w²): 1 − r²/3 + r⁴/10 − O(r⁶/42), r = h/w; the
    # discrete window of 51 samples changes the mean of x² by O(1/51²): tolerance 2e-4
    r = 0.005 / 0.02
    assert sm["q_peak_p"] == pytest.approx(1.04 + 0.4 * (1 - r**2 / 3 + r**4 / 10), abs=2e-4)
    assert sm["critical"]["q_p"] == pytest.approx(1.04, abs=1e-9)
    assert sm["critical"]["friction_angle_critical_deg"] == pytest.approx(20.0, abs=0.01)
    assert sm["critical"]["dilatancy"] == pytest.approx(0.5, rel=1e-9)
    assert sm["lateral"]["rms"] == 0
    # a constant plateau: no noise, no standard error
    assert sm["critical"]["q_smooth_std"] == pytest.approx(0, abs=1e-12) and math.isnan(sm["critical"]["q_p_sem"])
    # the densest state and the window given by its start
    phi = 0.6 + 0.01 * np.exp(-((ea - 0.1) / 0.05) ** 2)
    sm2 = triaxial_summary({**rec, "packing_fraction": phi}, critical_from=0.25)
    assert sm2["eps_packing_fraction_max"] == pytest.approx(0.1, abs=2e-4)
    assert sm2["packing_fraction_max"] == pytest.approx(0.61, abs=1e-9)
    assert sm2["packing_fraction_at_peak"] == pytest.approx(phi[np.argmin(abs(ea - sm2["eps_peak"]))])
    assert sm2["critical"]["window"][0] == pytest.approx(0.25, abs=2e-4)
    assert "critical" not in triaxial_summary(rec, critical_from=0.5)


def test_correlated_sem_on_block_noise():
    """Noise constant over blocks of m samples: the mean of n samples has n/m independent
    values, s.e. = σ √(m/n).  The autocorrelation falls linearly to 0 at lag m, below 1/e at
    lag (1 − 1/e) m, so ℓ = 0.632 m steps and the estimate σ √(2ℓ/Δε) is √1.264 = 1.12 times
    the true s.e.; with 2000 blocks the sampling error of σ and of the autocorrelation is
    ~2 %: bounds 1.12 ± 0.08.  White noise (m = 1): ℓ = one step, estimate √2 σ/√n."""
    rng = np.random.default_rng(7)
    m, blocks = 20, 2000
    x = np.repeat(rng.normal(size=blocks), m)
    eps = np.linspace(0.0, 1.0, x.size)
    ell, sem = correlated_sem(x, eps)
    step = 1.0 / (x.size - 1)
    assert ell / step == pytest.approx(0.632 * m, abs=1.0)
    assert sem / (x.std() * math.sqrt(m / x.size)) == pytest.approx(1.12, abs=0.08)
    w = rng.normal(size=4000)
    ell, sem = correlated_sem(w, np.linspace(0, 1, w.size))
    assert ell == pytest.approx(1 / 3999) and sem == pytest.approx(w.std() * math.sqrt(2 / 3999), rel=1e-9)
    assert all(math.isnan(v) for v in correlated_sem(np.ones(50), np.linspace(0, 1, 50)))


def test_autocorrelation_by_fft_is_the_direct_sum():
    """The FFT autocorrelation (zero-padded: no lag wraps around) against the direct sum
    Σ_i x_i x_{i+k} / Σ x_i², on a correlated series (a random walk: every lag matters) and
    on white noise, n = 2000 and an odd length: 1e-12."""
    rng = np.random.default_rng(11)
    for x in (np.cumsum(rng.normal(size=2000)), rng.normal(size=2000), rng.normal(size=1999) + 3.0):
        x = x - x.mean()
        direct = np.correlate(x, x, mode="full")[x.size - 1:] / np.dot(x, x)
        np.testing.assert_allclose(autocorrelation(x), direct, rtol=0, atol=1e-12)


# ------------------------------------------------------------------ MD test on a small sample
@pytest.fixture(scope="module")
def sample():
    return prepare_state("D", n=N, pressure=P, seed=3, progress=False)


@pytest.fixture(scope="module")
def test_run(sample):
    return triaxial_compression(sample, P, to=0.02, inertia_number=I_RATE, save_at=[0.01], progress=False)


def test_axial_rate_is_as_imposed(test_run):
    """H33 is multiplied by (1 − ε̇ dt) per step, so −ln(1 − ε_a) grows as ε̇ t up to a relative
    O(ε̇ dt) ≈ 1e-6: tolerance 1e-5.  And ε̇ = I/√(m/(P d))."""
    r = test_run
    rows = r.loading()
    rate = r.info["strain_rate"]
    m = 2500 * math.pi / 6 * D**3
    assert rate == pytest.approx(I_RATE / math.sqrt(m / (P * D)), rel=1e-12)
    x = -np.log(1 - rows["eps_a"])
    slope = np.diff(x) / np.diff(rows["time"])
    assert np.all(np.abs(slope / rate - 1) < 1e-5)
    assert rows["eps_a"][-1] >= 0.02


def test_lateral_stress_is_held(sample, test_run):
    """σ̄11, σ̄22 (chunk means) stay at P in the mean.  The chunk means fluctuate by the
    sample's own stress fluctuations (a few % of P at N = 150); over the ~100 loading
    rows, correlated over the integral time (≈ 6 rows), the standard error of the mean is
    ≈ 0.5 %: we require |mean − 1| < 2 % after the initial transient (2 integral times).
    Without the integral action the proportional controller lags by M_a τ L_aa ≈ 7 % of P
    here (τ: half a sound crossing of this small cell; more in larger cells): the test sees it."""
    def mean_error(res):
        rows = res.loading()
        late = rows["eps_a"] > 2 * I_RATE  # two default integral times (1 inertial time each)
        return max(abs(np.mean(rows["s1_p"][late]) - 1), abs(np.mean(rows["s2_p"][late]) - 1))

    assert mean_error(test_run) < 0.02
    assert test_run.summary["lateral"]["rms"] < 0.1
    lagging = triaxial_compression(sample, P, to=0.01, inertia_number=I_RATE, integral_time=1e9, hold="strain",
                                   progress=False)
    assert mean_error(lagging) > 0.04


def test_record_columns(test_run):
    rec = test_run.record
    n = len(rec["step"])
    assert all(len(rec[k]) == n for k in FIELDS)
    rows = test_run.loading()
    for k in ("eps_a", "q_p", "eps_v", "packing_fraction", "coordination_backbone", "n2", "n4"):
        assert np.all(np.isfinite(rows[k])), k
    assert np.all((rows["n2"] > 0) & (rows["n2"] < 1) & (rows["n4"] < rows["n2"]))
    # strain bookkeeping: ε_v = 1 − (1−ε1)(1−ε2)(1−ε3) (rectangular cell: V = H11 H22 H33)
    ev = 1 - (1 - rows["eps_1"]) * (1 - rows["eps_2"]) * (1 - rows["eps_a"])
    np.testing.assert_allclose(rows["eps_v"], ev, rtol=0, atol=1e-13)
    assert np.all(np.diff(rows["eps_a"]) > 0)
    assert rows["q_p"][-1] > 0.2  # the deviator builds up


def test_saved_states_are_equilibrated(test_run):
    """Initial, 0.01 and 0.02 states: the core's independent check (1e-4), lateral stresses
    at P and, for a stress hold, σ33 at the value the test carried (1e-4 of each).  Each
    loading phase stops at the first check past its target (at most one chunk beyond)."""
    r = test_run
    assert len(r.states) == 3 and r.strains[0] == 0.0
    rows = r.loading()
    chunk = np.diff(rows["eps_a"]).max()
    for st, target in zip(r.states, (0.0, 0.01, 0.02)):
        md = st.metadata
        rep = equilibrium_report(st)
        assert rep.is_equilibrium(1e-4), str(rep)
        sig = np.diag(np.asarray(rep.stress))
        np.testing.assert_allclose(sig[:2], P, rtol=1e-4)
        assert sig[2] == pytest.approx(md["sigma33_target"] if target else P, rel=1e-4)
        assert md["hold"] == ("consolidation" if target == 0 else "stress")
        if target:
            reached = rows["eps_a"][np.searchsorted(rows["eps_a"], target)]
            assert target <= reached < target + chunk
            # a constant-stress hold creeps forwards
            assert md["eps_a"] >= reached
    assert r.states[2].metadata["q_p"] > 0.2


def test_loading_path_does_not_depend_on_the_saved_states(sample, test_run):
    """Holds work on copies of the state: the loading rows are bit for bit those of a test
    without saved states."""
    plain = triaxial_compression(sample, P, to=0.02, inertia_number=I_RATE, progress=False)
    a, b = test_run.loading(), plain.loading()
    for k in ("step", "eps_a", "q_p", "eps_v", "s1_p", "n2"):
        np.testing.assert_array_equal(a[k], b[k])
    assert len(plain.states) == 2


def test_resume_from_checkpoint_gives_the_same_test(tmp_path, sample, test_run):
    """Killed during the first hold (the continuing state then lives in the checkpoint),
    resumed: the same record and states, bit for bit."""
    phase = np.asarray(test_run.record["phase"])
    kind = np.asarray(test_run.record["kind"])
    first_hold = int(np.nonzero(kind == 2)[0][0])
    after = first_hold + 20 + len(np.unique(phase[:first_hold]))  # checks + one extra display per finished phase
    ckpt = tmp_path / "t.ckpt"
    with pytest.raises(KeyboardInterrupt):
        triaxial_compression(sample, P, to=0.02, inertia_number=I_RATE, save_at=[0.01],
                             progress=interrupting_progress(after), checkpoint=ckpt, checkpoint_interval=0.0)
    assert ckpt.exists()
    again = triaxial_compression(sample, P, to=0.02, inertia_number=I_RATE, save_at=[0.01], progress=False,
                                 checkpoint=ckpt)
    for k in ("step", "eps_a", "q_p", "kind", "phase"):
        np.testing.assert_array_equal(again.record[k], test_run.record[k])
    for s1, s2 in zip(again.states, test_run.states):
        np.testing.assert_array_equal(s1.positions, s2.positions)
        np.testing.assert_array_equal(s1.contact_forces.tangential_force, s2.contact_forces.tangential_force)
    with pytest.raises(q.InputError, match="another run"):
        triaxial_compression(sample, P, to=0.03, inertia_number=I_RATE, progress=False, checkpoint=ckpt)


def test_test_from_another_pressure_compacts_first(tmp_path, sample):
    """A packing equilibrated at P/2: the test compacts it to P (protocol.compact, which logs
    the Run's columns only), then runs as usual.  Every column of the record has one value
    per check, the compaction rows are kind PREPARE with no strains, and their CPU time is
    counted; killed during the compaction and resumed, the same record bit for bit."""
    from quasistatic.md import compress_isotropic
    from quasistatic.md.statistics import phase_cpu

    half = compress_isotropic(sample, [P / 2], progress=False)[0]
    kw = dict(to=0.003, inertia_number=I_RATE, progress=False, settings=Settings(check_every=100))
    res = triaxial_compression(half, P, **kw)
    rec = res.record
    n = len(rec["step"])
    assert all(len(rec[k]) == n for k in rec)
    phase, kind = np.asarray(rec["phase"]), np.asarray(rec["kind"])
    comp = phase == 0
    assert comp.any() and np.all(kind[comp] == PREPARE) and np.all(np.isnan(np.asarray(rec["eps_a"])[comp]))
    assert phase_cpu(rec, PREPARE) > 0 and np.all(np.isfinite(rec["cpu_s"]))
    assert res.summary["eps_a_max"] >= 0.003
    ckpt = tmp_path / "c.ckpt"
    with pytest.raises(KeyboardInterrupt):
        triaxial_compression(half, P, **{**kw, "progress": interrupting_progress(int(comp.sum()) // 2)},
                             checkpoint=ckpt, checkpoint_interval=0.0)
    again = triaxial_compression(half, P, **kw, checkpoint=ckpt)
    for k in ("step", "phase", "kind", "eps_a", "q_p", "packing_fraction"):
        np.testing.assert_array_equal(again.record[k], rec[k])


def test_moduli_along_the_path(test_run):
    mod = path_moduli(test_run.states)
    assert mod["errors"] == [None] * 3
    r0 = elastic_tensor(test_run.states[0])
    assert mod["C33"][0] == r0.voigt[2, 2] and mod["C12"][0] == 0.5 * (r0.voigt[0, 1] + r0.voigt[1, 0])
    for name in ("C11", "C22", "C33", "C44", "C55", "C66"):
        assert np.all(mod[name] > 0), name
    assert np.all(mod["dq_deps_a"] > 0)


def test_bad_input(sample):
    with pytest.raises(q.InputError, match="exactly one"):
        triaxial_compression(sample, P, to=0.01, progress=False)
    with pytest.raises(q.InputError, match="exactly one"):
        triaxial_compression(sample, P, to=0.01, strain_rate=1.0, inertia_number=1e-3, progress=False)
    with pytest.raises(q.InputError, match="strain_rate"):
        triaxial_compression(sample, P, to=0.01, strain_rate=-1.0, progress=False)
    with pytest.raises(q.InputError, match="to"):
        triaxial_compression(sample, P, to=0.0, inertia_number=1e-3, progress=False)
    with pytest.raises(q.InputError, match="save_at"):
        triaxial_compression(sample, P, to=0.01, inertia_number=1e-3, save_at=[0.02], progress=False)
    sheared = sample.deformed(np.array([[1, 0.01, 0], [0, 1, 0], [0, 0, 1]])).wrapped()
    with pytest.raises(q.InputError, match="rectangular"):
        triaxial_compression(sheared, P, to=0.01, inertia_number=1e-3, progress=False)


# ------------------------------------------------------------------ CLI and pictures
@pytest.fixture(scope="module")
def sample_file(tmp_path_factory, sample):
    path = tmp_path_factory.mktemp("tri") / "d.h5"
    io.save(path, sample)
    return path


def test_cli_triaxial(tmp_path, sample_file, capsys):
    out = tmp_path / "tri.h5"
    assert main(["triaxial", str(sample_file), "--pressure", "1e5", "--inertia-number", "1e-3", "--to", "0.004",
                 "--save-at", "0.002", "--quiet", "--plot", str(tmp_path / "tri.png"), "-o", str(out)]) == 0
    states, labels = io.load_series(out)
    assert len(states) == 3 and labels[0] == "0"
    log = io.load_log(out)
    assert {"eps_a", "q_p", "eps_v", "n2", "n4", "coordination_backbone", "packing_fraction"} <= set(log)
    res = io.load_results(out)
    assert len(res["moduli"]["C33"]) == 3 and res["triaxial"]["pressure"] == 1e5
    assert not (tmp_path / "tri.h5.ckpt").exists()
    text = capsys.readouterr().out
    assert "q/P" in text and "C33 MPa" in text
    for name in ("tri.png", "tri-texture.png", "tri-moduli.png"):
        assert _is_png(tmp_path / name), name


@pytest.mark.parametrize("args, message", [
    (["--inertia-number", "1e-3", "--to", "0.01"], "no such file"),
    (["--strain-rate", "-5", "--to", "0.01"], "--strain-rate must be positive"),
    (["--inertia-number", "1e-3", "--to", "0"], "--to must lie in"),
    (["--inertia-number", "1e-3", "--to", "-0.1"], "--to must lie in"),
    (["--strain-rate", "1", "--inertia-number", "1e-3", "--to", "0.01"], "only one of"),
    (["--to", "0.01"], "give the axial rate"),
    (["--inertia-number", "1e-3", "--to", "0.01", "--save-at", "0.001,x"], "--save-at"),
    (["--inertia-number", "1e-3", "--to", "0.01", "--plot", "curves.gif"], "--plot curves.gif: unknown picture format"),
])
def test_cli_triaxial_bad_input(tmp_path, sample_file, capsys, args, message):
    f = str(tmp_path / "missing.h5") if message == "no such file" else str(sample_file)
    assert main(["triaxial", f, "--pressure", "1e5", *args, "--quiet", "-o", str(tmp_path / "o.h5")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def _is_png(path) -> bool:
    data = Path(path).read_bytes()
    return data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_pictures(tmp_path, test_run):
    from quasistatic.plots import plot_orientation_path, plot_path_moduli, plot_triaxial
    from quasistatic.texture import texture

    plot_triaxial([("D1", test_run.record), ("D2", test_run.record)], tmp_path / "t.png",
                  critical_q_p=1.04, critical_packing_fraction=0.596)
    assert _is_png(tmp_path / "t.png")
    q_before = test_run.record["q_p"].copy()
    plot_triaxial([("D1", test_run.record)], tmp_path / "s.png", smooth=0.01)
    assert _is_png(tmp_path / "s.png")
    assert np.array_equal(test_run.record["q_p"], q_before)  # smoothing draws a copy, the record stays
    tex = [texture(s) for s in test_run.states]
    plot_orientation_path(tex, [f"eps_a = {e:.3f}" for e in test_run.strains], tmp_path / "o.png")
    assert _is_png(tmp_path / "o.png")
    plot_path_moduli(path_moduli(test_run.states), tmp_path / "m.png")
    assert _is_png(tmp_path / "m.png")
    with pytest.raises(q.InputError):
        plot_triaxial([], tmp_path / "x.png")


# ------------------------------------------------------------------ validation (slow)
VALIDATION_N = 4000


def _validation_packings():
    """Packings for the validation: $QS_TRIAXIAL_PACKINGS (a folder with A*.h5 and D*.h5 at
    N = 4000, P = 100 kPa), else made here (seeds 1, 2)."""
    folder = os.environ.get("QS_TRIAXIAL_PACKINGS")
    if folder:
        files = sorted(Path(folder).glob("[AD]*.h5"))
        return {f.stem: io.load(f) for f in files}
    return {f"{s}{seed}": prepare_state(s, n=VALIDATION_N, pressure=P, seed=seed, progress=False)
            for s in ("A", "D") for seed in (1, 2)}


#: a record reaching this strain gets its critical state from ε_a ≥ CRITICAL_FROM (docs/triaxial.md:
#: q/P still falls between 0.2 and 0.3, and is flat from 0.3 to 0.6); shorter ones from their last 0.1
CRITICAL_FROM, LONG = 0.3, 0.4


def _validation_records():
    """Triaxial records {label: log}: the recorded tests in $QS_TRIAXIAL_RESULTS (outputs of
    ``quasistatic triaxial ... --inertia-number 1e-3``, files LABEL[_…].h5: A<k> dense A,
    D<k> recipe D, L<k> looser D samples), else tests to 0.6 run here on the validation
    packings (about 15 CPU minutes each)."""
    folder = os.environ.get("QS_TRIAXIAL_RESULTS")
    if folder:
        files = sorted(Path(folder).glob("[ADL][0-9]*.h5"))
        assert files, f"{folder}: no A*.h5 / D*.h5 / L*.h5 records"
        return {f.name.split("_")[0].removesuffix(".h5"): io.load_log(f) for f in files}
    return {k: triaxial_compression(p, P, to=0.6, inertia_number=1e-3, progress=False).record
            for k, p in _validation_packings().items()}


@pytest.fixture(scope="module")
def validation_records():
    return _validation_records()


def _validation_summaries(records):
    """{label: (summary, max of the smoothed q/P, its critical value, s)}: s the standard
    deviation of the smoothed curve over the critical window (the noise a maximum is judged by)."""
    from quasistatic.md.statistics import loading_rows, triaxial_summary

    out = {}
    for k, record in records.items():
        long = loading_rows(record)["eps_a"][-1] >= LONG
        sm = triaxial_summary(record, critical_from=CRITICAL_FROM if long else None)
        cs = sm["critical"]
        out[k] = (sm, sm["q_peak_p"], cs["q_p"], cs["q_smooth_std"])
    return out


@pytest.fixture(scope="module")
def validation(validation_records):
    return _validation_summaries(validation_records)


@pytest.mark.slow
def test_validation_dense_peaks_and_all_reach_the_same_critical_state(validation):
    """N = 4000, P = 100 kPa, μ = 0.3, I = 1e-3 (review Fig. 6b, docs/triaxial.md): A samples
    peak and dilate; A and D samples reach the same critical state, φc ≈ 20°, Φc ≈ 0.596.

    "Peak": the maximum of q/P smoothed over 0.01 of ε_a stands more than 10 standard
    deviations s of the smoothed curve over the critical window above the critical value.
    Same critical state: group means within 0.1 in q/P (≈ 2°) and 0.005 in Φ (the
    sample-to-sample spread measured at N = 1000, which shrinks as N^-1/2).  Values: the
    review's φc = 20° and Φc = 0.596 within 2.5° and 0.006 (its N = 4000 spread and the
    ≈ −2° offset measured here)."""
    groups = {}
    for k, (sm, qmax, qc, s) in validation.items():
        cs = sm["critical"]
        assert abs(cs["friction_angle_critical_deg"] - 20.0) <= 2.5, (k, cs)
        assert abs(cs["packing_fraction"] - 0.596) <= 0.006, (k, cs)
        if k.startswith("A"):
            assert qmax > qc + 10 * s, (k, qmax, qc, s)
            assert sm["eps_v_final"] < sm["eps_v_max"] - 0.02, (k, sm)  # dilates after a small contraction
        groups.setdefault(k[0], []).append((cs["q_p"], cs["packing_fraction"]))
    assert "A" in groups and "D" in groups, sorted(validation)
    means = np.array([np.mean(v, axis=0) for v in groups.values()])
    assert np.ptp(means[:, 0]) <= 0.1 and np.ptp(means[:, 1]) <= 0.005, groups


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="not reproduced (docs/triaxial.md, 'Why the D samples show a maximum'): "
                   "the D samples contract past Phi_c and dilate back, and their q/P then exceeds M by the k d "
                   "that the stress-dilatancy relation of the A samples predicts (tested above), whatever the "
                   "damping, the rate, the F_T rescaling or the cell, and in LAMMPS too; only the loosest "
                   "sample (0.582), which does not dilate, rises without a maximum")
def test_validation_loose_samples_do_not_peak(validation):
    """The review's D samples rise gradually to the critical state: the maximum of the
    smoothed q/P within 3 s of the critical value (the largest of ~15 independent windows
    of noise, ℓ ≈ 0.01 over 0.3 of ε_a, exceeds 3 s with probability ≈ 2 %)."""
    loose = {k: v for k, v in validation.items() if k[0] in "DL"}
    assert loose
    for k, (_sm, qmax, qc, s) in loose.items():
        assert qmax <= qc + 3 * s, (k, qmax, qc, s)


@pytest.mark.slow
def test_validation_the_loose_maximum_is_the_stress_dilatancy_excess(validation_records):
    """Why the D samples show a maximum (docs/triaxial.md): q/P = M + k d (d = −dε_v/dε_a),
    fitted on the dense A records alone, predicts the mean q/P of every D and L record over
    ε_a 0.08–0.22 (where the D maxima are) from its volume change there alone.

    Tolerance: 3 √(s.e.² + σ_c²), s.e. the window mean's standard error (from the correlation
    length of its fluctuations) and σ_c the sample-to-sample standard deviation of the
    critical q/P (a sample's own M, which a fit on other samples cannot know).  The D samples
    dilate there, and their excess over M is more than 3 of its standard errors: a real
    maximum, of the size their dilatancy demands."""
    from quasistatic.md.dilatancy import fit_stress_dilatancy, window_prediction
    from quasistatic.md.statistics import loading_rows

    curves = {k: loading_rows(r) for k, r in validation_records.items()}
    dense = {k: c for k, c in curves.items() if k.startswith("A")}
    loose = {k: c for k, c in curves.items() if k[0] in "DL"}
    assert dense and loose, sorted(curves)
    rel = fit_stress_dilatancy(dense, width=0.04, eps_min=0.03)
    crit = [window_prediction(c, CRITICAL_FROM, c["eps_a"][-1], rel)["observed"]
            for c in curves.values() if c["eps_a"][-1] >= LONG]
    assert len(crit) >= 3, "the test needs records beyond eps_a = 0.4 for the critical spread"
    sigma_c = float(np.std(crit, ddof=1))
    for k, c in loose.items():
        w = window_prediction(c, 0.08, 0.22, rel, what=k)
        assert abs(w["residual"]) <= 3 * np.hypot(w["sem"], sigma_c), (k, w, sigma_c)
        if k.startswith("D"):
            assert w["dilatancy"] > 0 and w["excess"] > 3 * w["sem"], (k, w)

