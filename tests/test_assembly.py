"""Stiffness matrix: finite differences, symmetry, null space, invariances."""

from dataclasses import replace

import numpy as np
import pytest
from builders import disordered_fcc

import quasistatic as q
from quasistatic.assembly import assemble
from quasistatic.elasticity import elastic_tensor, rotate_voigt
from quasistatic.testing import finite_difference_system


def _scaled(k, radii):
    """S K S with S = diag(1, 1, 1, 1/R, 1/R, 1/R) per grain: every entry in N/m, so that
    the rotational blocks weigh as much as the translational ones in a max-norm."""
    s = np.ones((len(radii), 6))
    s[:, 3:] = 1.0 / radii[:, None]
    s = s.ravel()
    return k * s[:, None] * s[None, :]


def _rel(a, b, scale=None):
    scale = np.abs(b).max() if scale is None else scale
    return np.abs(a - b).max() / scale


@pytest.mark.parametrize("prestress", [False, True])
@pytest.mark.parametrize("primitive", [False, True])
def test_stiffness_against_finite_differences(prestress, primitive):
    """K, Ξ, D, C_aff against central differences of the incremental contact law.

    Step = 1e-4 × the smallest overlap: truncation error (step/h)² ~ 1e-8, rounding
    ~1e-16 × F/(step K) ~ 1e-12; we allow 1e-6 of each matrix's scale.
    """
    p = disordered_fcc(seed=3, overlap=5e-3, noise=2e-4, poly=2e-4)
    if primitive:
        from quasistatic.lattices import lattice
        base = lattice("fcc", 2, 1e-3, 5e-3, primitive=True)
        rng = np.random.default_rng(1)
        base = replace(base, positions=base.positions + 2e-7 * rng.standard_normal(base.positions.shape)).wrapped()
        c = q.find_contacts(base)
        t = rng.standard_normal((len(c), 3))
        t -= np.einsum("ca,ca->c", t, c.normal)[:, None] * c.normal
        t *= (0.2 * c.normal_force / np.linalg.norm(t, axis=1))[:, None]
        p = base.with_forces(q.ContactForces(c.i, c.j, c.image, c.normal_force, t))
    c = q.find_contacts(p)
    s = assemble(p, c, prestress=prestress)
    k, xi, d, caff = finite_difference_system(p, c, prestress=prestress)
    kk = _scaled(s.K.toarray(), p.radii)
    k = _scaled(k, p.radii)
    assert _rel(kk, k) < 1e-6
    assert _rel(s.xi, xi, s.xi_scale.max()) < 1e-6
    assert _rel(s.stress_coupling, d) < 1e-6
    assert _rel(s.affine, caff) < 1e-6
    if prestress:
        # the prestress terms alone (≈ F_N/(l K_N) ~ 3e-3 of K) match to 1e-3 of their size
        s0 = assemble(p, c, prestress=False)
        k0, *_ = finite_difference_system(p, c, prestress=False)
        k0 = _scaled(k0, p.radii)
        dk = kk - _scaled(s0.K.toarray(), p.radii)
        assert _rel(dk, k - k0) < 1e-3
        assert np.abs(dk).max() > 1e-4 * np.abs(kk).max()


def test_symmetry_and_semidefiniteness():
    p = disordered_fcc(seed=1)
    c = q.find_contacts(p)
    k0 = assemble(p, c, prestress=False).K.toarray()
    assert np.abs(k0 - k0.T).max() <= 1e-14 * np.abs(k0).max()
    w = np.linalg.eigvalsh(k0)
    assert w.min() >= -1e-12 * w.max()
    # normal prestress only: still symmetric; tangential prestress: not symmetric
    nt = q.ContactForces(c.i, c.j, c.image, c.normal_force, np.zeros((len(c), 3)))
    kn = assemble(p.with_forces(nt)).K.toarray()
    assert np.abs(kn - kn.T).max() <= 1e-14 * np.abs(kn).max()
    kt = assemble(p, c).K.toarray()
    assert np.abs(kt - kt.T).max() > 1e-9 * np.abs(kt).max()


@pytest.mark.parametrize("prestress", [False, True])
def test_rigid_translations_in_null_space(prestress):
    p = disordered_fcc(seed=2)
    s = assemble(p, prestress=prestress)
    k = s.K.toarray()
    for a in range(3):
        t = np.zeros((p.n, 6))
        t[:, a] = 1.0
        assert np.abs(k @ t.ravel()).max() <= 1e-12 * np.abs(k).max()
        assert np.abs(t.ravel() @ k).max() <= 1e-12 * np.abs(k).max()


def test_relabelling_leaves_tensor_unchanged():
    p = disordered_fcc(seed=4)
    perm = np.random.default_rng(0).permutation(p.n)
    inv = np.argsort(perm)
    cf = p.contact_forces
    q_ = replace(p, positions=p.positions[perm], radii=p.radii[perm],
                 contact_forces=q.ContactForces(inv[cf.i], inv[cf.j], cf.image, cf.normal_force, cf.tangential_force))
    a, b = elastic_tensor(p), elastic_tensor(q_)
    assert np.abs(a.voigt - b.voigt).max() <= 1e-10 * np.abs(a.voigt).max()


def test_rotating_packing_rotates_tensor():
    p = disordered_fcc(seed=5)
    rng = np.random.default_rng(7)
    rot, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    if np.linalg.det(rot) < 0:
        rot[:, 0] *= -1
    cf = p.contact_forces
    pr = replace(p, positions=p.positions @ rot.T, box=q.Box(rot @ p.box.matrix),
                 contact_forces=replace(cf, tangential_force=cf.tangential_force @ rot.T))
    a, b = elastic_tensor(p), elastic_tensor(pr)
    assert np.abs(rotate_voigt(a.voigt, rot) - b.voigt).max() <= 1e-10 * np.abs(a.voigt).max()
    assert np.abs(a.nonaffine).max() > 1e-3 * np.abs(a.voigt).max()  # the relaxation is exercised


def test_two_contact_grain_spin_is_removed_exactly():
    """A frictional grain with two contacts: its spin about the contact line is a zero mode."""
    from quasistatic.lattices import lattice
    p = lattice("fcc", 3, 1e-3, 1e-4)
    c = q.find_contacts(p)
    g = 0
    neighbours = np.concatenate([c.j[c.i == g], c.i[c.j == g]])
    keep = np.ones(p.n, bool)
    keep[neighbours[2:]] = False  # leave grain 0 two (non-opposite) neighbours
    p2 = replace(p, positions=p.positions[keep], radii=p.radii[keep], metadata={})
    r = elastic_tensor(p2, prestress=False)
    assert r.solver["two_contact_spins_removed"] >= 1
    from quasistatic.backbone import backbone_contacts
    from quasistatic.reduction import _spin_axis_blocks, reduce_dofs
    c2 = q.find_contacts(p2)
    s = assemble(p2, c2, prestress=False)
    red = reduce_dofs(p2, c2, s, False)
    k = s.K.toarray()
    for gg in red.spin_modes:
        x = np.zeros(p2.n * 6)
        blk = _spin_axis_blocks(p2, c2, np.array([gg]), backbone_contacts(c2, red.rattlers))[0]
        u, _, _ = np.linalg.svd(blk)  # complement of the 5 kept directions = the mode
        mode = u[:, 5]
        mode[3:] /= p2.radii[gg]
        x[6 * gg: 6 * gg + 6] = mode
        assert np.abs(k @ x).max() <= 1e-10 * np.abs(k).max()


@pytest.mark.parametrize("tangential", [0.0, 1.0])
def test_asymmetry_from_blocks_equals_the_dense_formula(tangential):
    """K's asymmetry is computed from its blocks without a transposed copy: it must equal
    ‖K − Kᵀ‖_F / ‖K + Kᵀ‖_F of the dense matrix (to rounding: both are sums of squares of the
    same ~1e4 terms, 1e-12 relative is loose), and vanish to rounding without tangential force."""
    p = disordered_fcc(seed=11, overlap=5e-3, noise=2e-4, poly=2e-4, tangential=tangential)
    s = assemble(p, q.find_contacts(p))
    k = s.K.toarray()
    dense = np.linalg.norm(k - k.T) / np.linalg.norm(k + k.T)
    if tangential:
        assert dense > 1e-6
        assert s.asymmetry() == pytest.approx(dense, rel=1e-12)
    else:
        assert s.asymmetry() <= 1e-15 and dense <= 1e-15
