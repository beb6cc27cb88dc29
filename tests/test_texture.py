"""Texture: histogram of cos θ, ⟨n²⟩, ⟨n⁴⟩, Legendre reconstruction, fabric tensors, harmonics."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from builders import relaxed_packing  # noqa: E402
from scipy.integrate import quad
from scipy.spatial.transform import Rotation
from scipy.special import eval_legendre

from quasistatic import Box, InputError, Linear, Material, Packing, find_contacts
from quasistatic.cli import main
from quasistatic.io import save
from quasistatic.network import network_summary
from quasistatic.texture import (
    deviatoric_fabric,
    fabric_tensors,
    legendre_density,
    real_sph_harm,
    texture,
    texture_from_normals,
)

D = 1e-3


def fcc(m: int = 2, a: float = 1.0e-3, squeeze: float = 1e-3) -> Packing:
    """FCC crystal of m³ cubic cells (side a, 4 grains each); diameter (a/√2)(1 + squeeze) so
    that exactly the 12 nearest neighbours, along (±1, ±1, 0)/√2 and permutations, overlap."""
    base = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    cells = np.array([[x, y, z] for x in range(m) for y in range(m) for z in range(m)])
    pos = ((cells[:, None, :] + base[None]).reshape(-1, 3) + 0.25) * a
    d = a / np.sqrt(2.0) * (1.0 + squeeze)
    return Packing(pos, np.full(len(pos), d / 2), Box.cubic(m * a), Material(Linear(1e5, mu=0.3)))


def isotropic_normals(n: int, rng) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1)[:, None]


def normals_with_density(a: float, b: float, n: int, rng) -> np.ndarray:
    """Unit vectors with x = n3 distributed as 1/2 + (5/2) a P2(x) + (9/2) b P4(x) on [−1, 1]
    (rejection sampling) and uniform azimuth."""
    fmax = legendre_density(np.linspace(-1, 1, 2001), a, b).max() * 1.01
    xs = np.empty(0)
    while xs.size < n:
        x = rng.uniform(-1, 1, 2 * n)
        keep = rng.uniform(0, fmax, 2 * n) < legendre_density(x, a, b)
        xs = np.concatenate([xs, x[keep]])
    x = xs[:n]
    phi = rng.uniform(0, 2 * np.pi, n)
    s = np.sqrt(1 - x**2)
    return np.column_stack([s * np.cos(phi), s * np.sin(phi), x])


# ----------------------------------------------------------------------------- FCC
@pytest.mark.parametrize("axis", [1, 2, 3])
def test_fcc_exact_moments(axis):
    """Nearest-neighbour directions (±1, ±1, 0)/√2 and permutations: along a cube axis, 4 of
    12 have n_a = 0 and 8 have n_a² = 1/2, so ⟨n_a²⟩ = 8·(1/2)/12 = 1/3, ⟨n_a⁴⟩ = 8·(1/4)/12 = 1/6."""
    p = fcc(3)
    t = texture(p, axis=axis)
    assert t.n_contacts == 6 * p.n and t.coordination == 12.0
    assert t.n2 == pytest.approx(1 / 3, abs=1e-14)
    assert t.n4 == pytest.approx(1 / 6, abs=1e-14)
    assert t.p2 == pytest.approx(0.0, abs=1e-13)
    assert t.p4 == pytest.approx((35 / 6 - 10 + 3) / 8, abs=1e-13)
    # |cos θ| = 0 for 4 contacts per grain, 1/√2 (bin [0.7, 0.8)) for 8
    expected = np.zeros(10)
    expected[0], expected[7] = 4.0, 8.0
    assert np.allclose(t.histogram, expected, rtol=0, atol=1e-12)
    # cubic symmetry: F2 isotropic, F4 not (F_1111 = 1/6, F_1122 = ⟨n1²n2²⟩ = 4·(1/4)/12 = 1/12)
    assert np.allclose(t.fabric2, np.eye(3) / 3, atol=1e-15)
    assert t.fabric4[0, 0, 0, 0] == pytest.approx(1 / 6, abs=1e-15)
    assert t.fabric4[0, 0, 1, 1] == pytest.approx(1 / 12, abs=1e-15)
    assert t.deviator2_norm == pytest.approx(0.0, abs=1e-14) and t.deviator4_norm > 0.05
    # l = 4 part is the cubic harmonic Y40 + √(5/7) Y44 (x, y along cube axes): no l = 2
    c2, c4 = t.sh_coefficients[2], t.sh_coefficients[4]
    assert np.allclose(c2, 0, atol=1e-14)
    assert c4[8] / c4[4] == pytest.approx(math.sqrt(5 / 7), rel=1e-12)
    assert np.allclose(np.delete(c4, [4, 8]), 0, atol=1e-14)
    assert not t.axisymmetric


def test_fcc_body_diagonal():
    """Along (1,1,1)/√3: 6 of the 12 directions have n·e = ±2/√6 and 6 are perpendicular,
    so ⟨n²⟩ = 6·(2/3)/12 = 1/3 and ⟨n⁴⟩ = 6·(4/9)/12 = 2/9."""
    t = texture(fcc(2), axis=[1, 1, 1])
    assert t.n2 == pytest.approx(1 / 3, abs=1e-14) and t.n4 == pytest.approx(2 / 9, abs=1e-14)
    assert t.histogram[0] == pytest.approx(6.0) and t.histogram[8] == pytest.approx(6.0)  # 0.816 in [0.8, 0.9)


# ----------------------------------------------------------------------------- isotropic limit
def test_isotropic_normals_converge_as_inverse_sqrt_n():
    """⟨n3²⟩ → 1/3 and ⟨n3⁴⟩ → 1/5 with rms error σ/√n, σ² = Var(n3²) = 1/5 − 1/9 = 4/45 and
    Var(n3⁴) = 1/9 − 1/25 = 16/225 (E[n3^{2k}] = 1/(2k+1)).  The rms over R = 200 replicas
    estimates σ/√n to a relative 1/√(2R) = 5 %: tolerance 20 % (4 standard errors).  The
    log–log slope over two decades then has a standard error ≈ √2·5 %/ln 100 ≈ 0.015: it must
    be −1/2 within 0.08."""
    rng = np.random.default_rng(2026)
    sizes = np.array([100, 1000, 10000])
    reps = 200
    rms2, rms4 = [], []
    for n in sizes:
        e2, e4 = [], []
        for _ in range(reps):
            t = texture_from_normals(isotropic_normals(int(n), rng), 6.0)
            e2.append(t.n2 - 1 / 3)
            e4.append(t.n4 - 1 / 5)
        rms2.append(np.sqrt(np.mean(np.square(e2))))
        rms4.append(np.sqrt(np.mean(np.square(e4))))
    rms2, rms4 = np.array(rms2), np.array(rms4)
    assert np.allclose(rms2 * np.sqrt(sizes), math.sqrt(4 / 45), rtol=0.20)
    assert np.allclose(rms4 * np.sqrt(sizes), math.sqrt(16 / 225), rtol=0.20)
    for rms in (rms2, rms4):
        slope = np.polyfit(np.log(sizes), np.log(rms), 1)[0]
        assert slope == pytest.approx(-0.5, abs=0.08)
    # one large sample: within 5 σ/√n
    n = 400_000
    t = texture_from_normals(isotropic_normals(n, rng), 6.0)
    assert abs(t.n2 - 1 / 3) < 5 * math.sqrt(4 / 45 / n)
    assert abs(t.n4 - 1 / 5) < 5 * math.sqrt(16 / 225 / n)
    assert np.allclose(t.fabric2, np.eye(3) / 3, atol=5 * math.sqrt(4 / 45 / n))
    assert t.axisymmetric


# ----------------------------------------------------------------------------- normalisation
def test_histogram_sums_to_coordination():
    p = relaxed_packing(150, 0.58, seed=3, steps=400)
    c = find_contacts(p)
    s = network_summary(p, c)
    assert s.n_rattlers > 0  # so that z* ≠ z and the choice matters
    tb = texture(p, c, bins=7)
    ta = texture(p, c, bins=7, which="all")
    assert tb.coordination == s.coordination_backbone and ta.coordination == s.coordination
    assert tb.histogram.sum() == pytest.approx(s.coordination_backbone, rel=1e-14)
    assert ta.histogram.sum() == pytest.approx(s.coordination, rel=1e-14)
    assert tb.n_contacts == s.n_backbone_contacts and ta.n_contacts == s.n_contacts
    assert tb.expected_histogram().sum() == pytest.approx(s.coordination_backbone, rel=1e-12)


# ----------------------------------------------------------------------------- rotation
def test_rotating_the_packing_rotates_the_fabric():
    p = relaxed_packing(120, 0.62, seed=5, steps=400)
    r = Rotation.random(random_state=11).as_matrix()
    q = p.deformed(r)
    t, tq = texture(p), texture(q)
    assert tq.n_contacts == t.n_contacts
    assert np.allclose(tq.fabric2, r @ t.fabric2 @ r.T, rtol=0, atol=1e-12)
    assert np.allclose(tq.fabric4, np.einsum("ai,bj,ck,dl,ijkl->abcd", r, r, r, r, t.fabric4), rtol=0, atol=1e-12)
    assert tq.deviator2_norm == pytest.approx(t.deviator2_norm, abs=1e-12)
    assert tq.deviator4_norm == pytest.approx(t.deviator4_norm, abs=1e-12)
    # the moments about the rotated axis are those about the original one
    tr = texture(q, axis=r[:, 2])
    assert tr.n2 == pytest.approx(t.n2, abs=1e-12) and tr.n4 == pytest.approx(t.n4, abs=1e-12)


# ----------------------------------------------------------------------------- Legendre
@pytest.mark.parametrize("p2,p4", [(0.0, 0.0), (0.2, 0.05), (-0.15, 0.1)])
def test_legendre_reconstruction_integrals(p2, p4):
    f = lambda x: legendre_density(x, p2, p4)  # noqa: E731
    assert quad(f, -1, 1)[0] == pytest.approx(1.0, abs=1e-13)
    assert quad(lambda x: f(x) * eval_legendre(2, x), -1, 1)[0] == pytest.approx(p2, abs=1e-13)
    assert quad(lambda x: f(x) * eval_legendre(4, x), -1, 1)[0] == pytest.approx(p4, abs=1e-13)


def test_legendre_matches_histogram_of_known_distribution():
    """Normals drawn with cos θ distributed exactly as the reconstruction with ⟨P2⟩ = 0.2,
    ⟨P4⟩ = 0.05: the measured ⟨P_l⟩ agree within 5 standard errors, and every bar agrees
    with z ∫ 2 f over the bin within 5 binomial standard deviations."""
    a, b = 0.2, 0.05
    n = 200_000
    rng = np.random.default_rng(7)
    t = texture_from_normals(normals_with_density(a, b, n, rng), 5.0, bins=10)
    x = normals_with_density(a, b, n, rng)[:, 2]  # independent sample for the spread of P_l
    assert t.p2 == pytest.approx(a, abs=5 * eval_legendre(2, x).std() / math.sqrt(n))
    assert t.p4 == pytest.approx(b, abs=5 * eval_legendre(4, x).std() / math.sqrt(n))
    exact = t.coordination * 2 * np.diff([quad(lambda y: legendre_density(y, a, b), 0, e)[0] for e in t.bin_edges])
    prob = exact / t.coordination
    sigma = t.coordination * np.sqrt(prob * (1 - prob) / n)
    assert np.all(np.abs(t.histogram - exact) < 5 * sigma)
    # the curve from the measured moments matches the bars as well (its own error is smaller)
    assert np.all(np.abs(t.histogram - t.expected_histogram()) < 6 * sigma)


# ----------------------------------------------------------------------------- harmonics
def test_real_spherical_harmonics_orthonormal():
    """Gram matrix of all Y_lm, l ≤ 4, by a product rule exact for these polynomials
    (Gauss–Legendre in cos θ with 10 nodes: degree ≤ 19; 24 equal azimuths: trig degree < 24)."""
    xg, wg = np.polynomial.legendre.leggauss(10)
    ph = 2 * np.pi * np.arange(24) / 24
    x, p = np.meshgrid(xg, ph, indexing="ij")
    w = (wg[:, None] * np.full(24, 2 * np.pi / 24)[None]).ravel()
    s = np.sqrt(1 - x**2)
    pts = np.column_stack([(s * np.cos(p)).ravel(), (s * np.sin(p)).ravel(), x.ravel()])
    basis = np.array([real_sph_harm(l, m, pts) for l in range(5) for m in range(-l, l + 1)])
    gram = (basis * w) @ basis.T
    assert np.allclose(gram, np.eye(25), rtol=0, atol=1e-13)
    for l in range(5):  # m = 0 is the Legendre polynomial
        assert np.allclose(real_sph_harm(l, 0, pts), math.sqrt((2 * l + 1) / (4 * np.pi)) * eval_legendre(l, pts[:, 2]))
    with pytest.raises(InputError):
        real_sph_harm(5, 0, pts)


def test_deviators_and_harmonic_invariants():
    """Traceless parts and the tie |D_l|² = (l!/(2l−1)!!)(4π/(2l+1)) Σ_m c_lm² on a texture
    with no symmetry (normals of an anisotropic Gaussian, then a rotation)."""
    rng = np.random.default_rng(3)
    v = rng.normal(size=(5000, 3)) * [1.0, 1.6, 2.5] @ Rotation.random(random_state=2).as_matrix().T
    v /= np.linalg.norm(v, axis=1)[:, None]
    t = texture_from_normals(v, 4.0)
    d2, d4 = deviatoric_fabric(t.fabric2, t.fabric4)
    # entries are O(0.1) sums of a few terms: rounding leaves ~1e-16 each
    assert np.trace(d2) == pytest.approx(0, abs=1e-14)
    assert np.allclose(np.einsum("iikl->kl", d4), 0, atol=1e-14)
    assert np.allclose(np.einsum("ijil->jl", d4), 0, atol=1e-14)
    assert d2[2, 2] == pytest.approx(2 / 3 * t.p2, abs=1e-14)  # traceless part of e⊗e·P_l
    assert d4[2, 2, 2, 2] == pytest.approx(8 / 35 * t.p4, abs=1e-14)
    for l, k, dn in ((2, 2 / 3, t.deviator2_norm), (4, 8 / 35, t.deviator4_norm)):
        assert dn**2 == pytest.approx(k * 4 * np.pi / (2 * l + 1) * np.sum(t.sh_coefficients[l] ** 2), rel=1e-12)
    assert t.sh_coefficients[0][0] == pytest.approx(1 / math.sqrt(4 * np.pi), rel=1e-15)
    assert not t.axisymmetric and min(t.axisymmetry_pvalue.values()) < 1e-10
    # an axisymmetric anisotropic texture about axis 3 is recognised as such (and not about axis 1)
    v = rng.normal(size=(5000, 3)) * [1.0, 1.0, 2.0]
    v /= np.linalg.norm(v, axis=1)[:, None]
    assert texture_from_normals(v, 4.0).axisymmetric
    assert not texture_from_normals(v, 4.0, axis=1).axisymmetric


def test_fabric_tensors_of_given_normals():
    f2, f4 = fabric_tensors(np.array([[0, 0, 1.0], [0, 0, -1.0]]))
    assert np.array_equal(f2, np.diag([0, 0, 1.0])) and f4[2, 2, 2, 2] == 1.0 and f4.sum() == 1.0


# ----------------------------------------------------------------------------- errors, output
def test_bad_input():
    p = fcc(1)
    for axis in (0, 4, -1):
        with pytest.raises(InputError, match="axis must be 1, 2 or 3"):
            texture(p, axis=axis)
    with pytest.raises(InputError, match="non-zero"):
        texture(p, axis=[0, 0, 0])
    with pytest.raises(InputError, match="bins"):
        texture(p, bins=0)
    with pytest.raises(InputError, match="which"):
        texture(p, which="strong")
    with pytest.raises(InputError, match="unit vectors"):
        texture_from_normals([[1.0, 1.0, 0.0]], 1.0)
    sparse = Packing([[0, 0, 0], [5e-3, 5e-3, 5e-3]], [D / 2, D / 2], Box.cubic(1e-2))
    with pytest.raises(InputError, match="no contacts"):
        texture(sparse)
    pair = Packing([[0, 0, 0], [0.999 * D, 0, 0]], [D / 2, D / 2], Box.cubic(1e-2))
    with pytest.raises(InputError, match="no backbone contacts"):
        texture(pair)
    assert texture(pair, which="all").histogram.sum() == pytest.approx(1.0)  # z = 2·1/2
    with pytest.raises(InputError, match="another packing"):
        texture(pair, find_contacts(fcc(2)))


def test_repr_and_dict():
    t = texture(fcc(1))
    assert repr(t).startswith("Texture(axis=3") and "<n^2>=0.3333" in repr(t)
    d = json.loads(json.dumps(t.to_dict()))
    assert d["n4"] == pytest.approx(1 / 6) and len(d["sh_coefficients"]["4"]) == 9


def test_cli_texture(tmp_path, capsys):
    f = tmp_path / "fcc.h5"
    save(f, fcc(2))
    assert main(["texture", str(f), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["n2"] == pytest.approx(1 / 3) and sum(d["histogram"]) == pytest.approx(12.0)
    png = tmp_path / "t.png"
    assert main(["texture", str(f), "--axis", "1", "--bins", "5", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "0.33333" in out and "0.16667" in out and "sum" in out and png.stat().st_size > 1000
    assert main(["texture", str(f), "--axis", "4"]) == 2
    err = capsys.readouterr().err
    assert "axis must be 1, 2 or 3" in err and len(err.strip().splitlines()) == 1
