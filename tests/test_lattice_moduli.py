"""Lattices: the static moduli equal closed forms (docs/theory.md §5), prestress included."""

import numpy as np
import pytest

import quasistatic as q
from quasistatic.elasticity import elastic_tensor
from quasistatic.lattices import lattice, lattice_constant

D, H = 1e-3, 1e-4
LAW = q.HertzMindlin(70e9, 0.3, 0.3)


def hertz_contact(overlap_rel):
    h = overlap_rel * D
    rstar = D / 4
    a = np.sqrt(rstar * h)
    kn = 2 * LAW.e_star * a
    kt = 8 * LAW.g_star * a
    fn = 4 / 3 * LAW.e_star * np.sqrt(rstar) * h**1.5
    return kn, kt, fn, D - h


def closed_form(kind, kn, kt, a):
    """(C11, C12, C44) of the affine response, derived in docs/theory.md §5."""
    if kind == "fcc":
        return 2 / a * (kn + kt), (kn - kt) / a, (kn + kt) / a
    if kind == "bcc":
        f = 2 / (3 * a)
        return f * (kn + 2 * kt), f * (kn - kt), f * (kn + kt / 2)
    return kn / a, 0.0, kt / (2 * a)


Z = {"fcc": 12, "bcc": 8, "sc": 6}
VG = {"fcc": 0.25, "bcc": 0.5, "sc": 1.0}  # volume per grain / a³


def cubic_voigt(c11, c12, c44):
    c = np.zeros((6, 6))
    c[:3, :3] = c12
    c[np.arange(3), np.arange(3)] = c11
    c[np.arange(3, 6), np.arange(3, 6)] = c44
    return c


@pytest.mark.parametrize("kind", ["fcc", "bcc", "sc"])
@pytest.mark.parametrize("overlap", [1e-5, 1e-3])
def test_closed_form_without_prestress(kind, overlap):
    p = lattice(kind, 3, D, overlap)
    kn, kt, fn, length = hertz_contact(overlap)
    a = lattice_constant(kind, D, overlap)
    expected = cubic_voigt(*closed_form(kind, kn, kt, a))
    r = elastic_tensor(p, prestress=False)
    # affine response is exact by symmetry: agreement to rounding of the sums
    assert np.abs(r.voigt - expected).max() <= 1e-10 * np.abs(expected).max()
    assert np.abs(r.nonaffine).max() <= 1e-10 * np.abs(expected).max()
    assert r.coordination == Z[kind] and r.rattler_fraction == 0


@pytest.mark.parametrize("kind", ["fcc", "bcc", "sc"])
def test_prestress_correction_has_predicted_size(kind):
    """ΔC = C(K_N, K_T − F_N/l) − C(K_N, K_T) plus the stress-measure terms P (C12) and −P/2 (C44)."""
    overlap = 1e-3
    p = lattice(kind, 3, D, overlap)
    kn, kt, fn, length = hertz_contact(overlap)
    a = lattice_constant(kind, D, overlap)
    pressure = Z[kind] * fn * length / (6 * VG[kind] * a**3)
    c0 = np.array(closed_form(kind, kn, kt, a))
    cg = np.array(closed_form(kind, kn, kt - fn / length, a))
    delta = cg - c0 + np.array([0.0, pressure, -pressure / 2])
    r1 = elastic_tensor(p, prestress=True)
    r0 = elastic_tensor(p, prestress=False)
    got = np.array([r1.voigt[0, 0] - r0.voigt[0, 0], r1.voigt[0, 1] - r0.voigt[0, 1], r1.voigt[3, 3] - r0.voigt[3, 3]])
    assert r1.pressure == pytest.approx(pressure, rel=1e-12)
    # the correction is ~1e-3 of C; it must match to 1e-7 of its own size (rounding of C ~ 1e-16 × C)
    assert np.abs(got - delta).max() <= 1e-7 * np.abs(delta).max()
    assert np.abs(delta).max() > 1e-4 * c0[0]  # not a vanishing quantity


def test_isotropic_projection_and_wave_speeds_fcc():
    p = lattice("fcc", 3, D, H)
    r = elastic_tensor(p, prestress=False)
    c11, c12, c44 = r.voigt[0, 0], r.voigt[0, 1], r.voigt[3, 3]
    assert r.bulk_modulus == pytest.approx((c11 + 2 * c12) / 3, rel=1e-12)
    assert r.shear_modulus == pytest.approx((c11 - c12 + 3 * c44) / 5, rel=1e-12)
    # Reuss for cubic symmetry: G_R = 5 (C11 − C12) C44 / (4 C44 + 3 (C11 − C12))
    assert r.shear_reuss == pytest.approx(5 * (c11 - c12) * c44 / (4 * c44 + 3 * (c11 - c12)), rel=1e-10)
    rho = p.packing_fraction * 2500
    assert r.wave_speed_p == pytest.approx(np.sqrt((r.bulk_modulus + 4 * r.shear_modulus / 3) / rho), rel=1e-12)
    # Christoffel along [100]: V_P = √(C11/ρ), V_S = √(C44/ρ)
    vp, vs1, vs2 = r.speeds([1, 0, 0])
    assert vp == pytest.approx(np.sqrt(c11 / rho), rel=1e-12)
    assert vs1 == pytest.approx(np.sqrt(c44 / rho), rel=1e-12) and vs2 == pytest.approx(vs1, rel=1e-12)
    # along [110]: ρV_P² = (C11 + C12 + 2 C44)/2
    vp110 = r.speeds([1, 1, 0])[0]
    assert vp110 == pytest.approx(np.sqrt((c11 + c12 + 2 * c44) / 2 / rho), rel=1e-12)


@pytest.mark.parametrize("kind", ["fcc", "bcc"])
def test_triclinic_primitive_cell_gives_same_tensor(kind):
    a = elastic_tensor(lattice(kind, 2, D, H))
    b = elastic_tensor(lattice(kind, 3, D, H, primitive=True))
    assert not lattice(kind, 3, D, H, primitive=True).box.is_orthorhombic
    assert np.abs(a.voigt - b.voigt).max() <= 1e-10 * np.abs(a.voigt).max()


@pytest.mark.parametrize("kind", ["bcc", "sc"])
def test_bcc_and_sc_unstable_without_tangential_stiffness(kind):
    p = lattice(kind, 3, D, H)
    frictionless = q.HertzMindlin(70e9, 0.3, 0.0)
    # with prestress the floppy directions become negative: unstable; without, singular
    with pytest.raises(q.IndefiniteStiffnessError):
        elastic_tensor(p, law=frictionless)
    with pytest.raises((q.SingularStiffnessError, q.IndefiniteStiffnessError)):
        elastic_tensor(p, law=frictionless, prestress=False)
    # the closed forms say why: SC has C44 = 0, BCC has C11 = C12
    kn, kt, _, _ = hertz_contact(H)
    c11, c12, c44 = closed_form(kind, kn, 0.0, lattice_constant(kind, D, H))
    assert (c44 == 0) if kind == "sc" else (c11 == pytest.approx(c12, rel=1e-14))


def test_fcc_frictionless_is_stable_and_drops_rotations():
    p = lattice("fcc", 3, D, H)
    r = elastic_tensor(p, law=q.HertzMindlin(70e9, 0.3, 0.0), prestress=False)
    kn, _, _, _ = hertz_contact(H)
    expected = closed_form("fcc", kn, 0.0, lattice_constant("fcc", D, H))
    assert r.solver["rotations"] is False and r.solver["n_dof"] == 3 * p.n
    assert r.voigt[0, 0] == pytest.approx(expected[0], rel=1e-10)
    assert r.voigt[3, 3] == pytest.approx(expected[2], rel=1e-10)


def test_rolling_mechanism_of_bipartite_lattice_is_handled():
    """Frictional BCC: the two sublattices counter-rotate without deforming any contact."""
    r = elastic_tensor(lattice("bcc", 2, D, H))
    assert r.solver["mechanism_shift"] > 0
    assert r.solver["relative_residual"] <= 1e-9


def test_triaxial_prediction_on_lattice_and_isotropic():
    from quasistatic.elasticity import triaxial_response
    r = elastic_tensor(lattice("fcc", 3, D, H), prestress=False)
    c11, c12 = r.voigt[0, 0], r.voigt[0, 1]
    dq, dev = triaxial_response(r.voigt)
    assert dq == pytest.approx(c11 - 2 * c12**2 / (c11 + c12), rel=1e-12)
    assert dev == pytest.approx(1 - 2 * c12 / (c11 + c12), rel=1e-12)
    b, g = 2.0e8, 1.1e8  # isotropic: Young modulus and 1 − 2ν
    iso = cubic_voigt(b + 4 * g / 3, b - 2 * g / 3, g)
    dq, dev = triaxial_response(iso)
    nu = (3 * b - 2 * g) / (2 * (3 * b + g))
    assert dq == pytest.approx(9 * b * g / (3 * b + g), rel=1e-12)
    assert dev == pytest.approx(1 - 2 * nu, rel=1e-12)
