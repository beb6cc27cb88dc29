"""Linear algebra: CHOLMOD against the fallback, typed errors, sliding options."""

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import disordered_fcc

import quasistatic as q
from quasistatic import linalg
from quasistatic.elasticity import elastic_tensor


def test_fallback_warns_and_agrees(monkeypatch):
    p = disordered_fcc(seed=8)
    a = elastic_tensor(p, method="cholmod" if linalg.cholmod_available() else "splu")
    monkeypatch.setattr(linalg, "_cholmod", None)
    with pytest.warns(linalg.SolverFallbackWarning, match="scikit-sparse"):
        b = elastic_tensor(p)
    assert b.solver["method"] == "splu"
    assert np.abs(a.voigt - b.voigt).max() <= 1e-10 * np.abs(a.voigt).max()


@pytest.mark.parametrize("method", ["splu", "cholmod"])
def test_typed_errors(method):
    if method == "cholmod" and not linalg.cholmod_available():
        pytest.skip("scikit-sparse not installed in this environment")
    spd = sp.csc_matrix(np.array([[2.0, -1, 0], [-1, 2, -1], [0, -1, 2]]))
    f = linalg.factorize(spd, method=method)
    b = np.array([1.0, 2.0, 3.0])
    assert np.allclose(spd @ f.solve(b), b)
    assert f.solve(np.eye(3)).shape == (3, 3)
    with pytest.raises(q.IndefiniteStiffnessError):
        linalg.factorize(sp.csc_matrix(np.diag([1.0, -1.0, 1.0])), method=method)
    with pytest.raises(q.StiffnessError):
        linalg.factorize(sp.csc_matrix(np.diag([1.0, 0.0, 1.0])), method=method)


@pytest.mark.parametrize("ordering", ["default", "amd", "metis", "natural"])
def test_orderings_agree(ordering):
    p = disordered_fcc(seed=9)
    ref = elastic_tensor(p)
    r = elastic_tensor(p, ordering=ordering)
    assert r.solver["ordering"] == ordering
    assert np.abs(r.voigt - ref.voigt).max() <= 1e-10 * np.abs(ref.voigt).max()


def test_sliding_free_softens_only_sliding_contacts():
    p = disordered_fcc(seed=10, tangential=0.5)
    c = q.find_contacts(p)
    assert not c.sliding.any()
    assert np.array_equal(elastic_tensor(p, sliding="free").voigt, elastic_tensor(p).voigt)
    # put every contact at the Coulomb limit: free sliding must soften the shear response
    cf = p.contact_forces
    t = cf.tangential_force * (p.material.law.mu * cf.normal_force / np.linalg.norm(cf.tangential_force, axis=1))[:, None]
    ps = p.with_forces(q.ContactForces(cf.i, cf.j, cf.image, cf.normal_force, t))
    assert q.find_contacts(ps).sliding.all()
    free, elastic = elastic_tensor(ps, sliding="free", prestress=False), elastic_tensor(ps, prestress=False)
    assert free.shear_modulus < 0.8 * elastic.shear_modulus
    with pytest.raises(q.InputError, match="sliding"):
        elastic_tensor(p, sliding="maybe")


def test_nonsymmetric_solve_is_exact():
    """Tangential prestress makes K non-symmetric: the refined solution satisfies K x = Ξ."""
    from quasistatic.assembly import assemble
    from quasistatic.reduction import reduce_dofs, reduced_solver
    p = disordered_fcc(seed=11, overlap=5e-3, noise=2e-4, poly=2e-4, tangential=1.0)
    c = q.find_contacts(p)
    s = assemble(p, c)
    assert s.asymmetry() > 1e-6
    red = reduce_dofs(p, c, s, False)
    solver = reduced_solver(s, red, packing=p)
    x = solver.solve(s.xi, s.xi_scale)
    assert solver.iterations >= 1
    r = red.Q.T @ (s.xi - s.K @ x)  # the reduced equations hold
    assert np.max(np.linalg.norm(r, axis=0) / s.xi_scale) <= 1e-9
    # and a single symmetric solve would not have been enough
    y0 = solver.factor.solve(red.Q.T @ s.xi)
    r0 = red.Q.T @ s.xi - solver.matrix @ y0
    assert np.max(np.linalg.norm(r0, axis=0) / s.xi_scale) > 1e-8


@pytest.mark.parametrize("tangential", [0.0, 0.5])
def test_iterative_solver_agrees_with_direct(tangential):
    """Block-Jacobi CG at relative residual 1e-8: moduli to ~1e-12 (quadratic in the residual)."""
    p = disordered_fcc(seed=12, tangential=tangential)
    direct = elastic_tensor(p)
    cg = elastic_tensor(p, method="cg")
    assert cg.solver["method"] == "cg"
    assert abs(cg.bulk_modulus / direct.bulk_modulus - 1) < 1e-10
    assert abs(cg.shear_modulus / direct.shear_modulus - 1) < 1e-10
    assert np.abs(cg.voigt - direct.voigt).max() < 1e-8 * np.abs(direct.voigt).max()


def test_block_jacobi_inverts_blocks():
    rng = np.random.default_rng(0)
    groups = np.array([0, 0, 0, 1, 1, 2, 2, 2, 2])
    a = np.zeros((9, 9))
    for g in range(3):
        idx = np.flatnonzero(groups == g)
        m = rng.standard_normal((idx.size, idx.size))
        a[np.ix_(idx, idx)] = m @ m.T + idx.size * np.eye(idx.size)
    perm = rng.permutation(9)
    ap, gp = a[np.ix_(perm, perm)], groups[perm]
    inv = linalg.block_jacobi(sp.csr_matrix(ap + 1e-3 * np.ones((9, 9))), gp).toarray()
    for g in range(3):
        idx = np.flatnonzero(gp == g)
        blk = ap[np.ix_(idx, idx)] + 1e-3
        assert np.allclose(inv[np.ix_(idx, idx)] @ blk, np.eye(idx.size), atol=1e-12)
    assert np.count_nonzero(inv) == 9 + 4 + 16


def test_cholmod_05_api_dispatch(monkeypatch):
    """The 0.5 API (cho_factor(A, order=...) → factor.solve) is driven the same way.

    scikit-sparse 0.5 does not build against Debian 12's SuiteSparse, so a stand-in with
    that documented interface (backed by SciPy) checks our dispatch, orderings and errors."""
    import types

    calls = {}

    class NotPD(Exception):
        pass

    NotPD.__name__ = "CholmodNotPositiveDefiniteError"

    def cho_factor(a, order="default"):
        assert isinstance(a, sp.csc_array)
        calls["order"] = order
        if np.any(a.diagonal() <= 0):
            raise NotPD("matrix not positive definite")
        lu = sp.linalg.splu(sp.csc_matrix(a))
        return types.SimpleNamespace(solve=lu.solve, nnz=lu.L.nnz)

    monkeypatch.setattr(linalg, "_cholmod", types.SimpleNamespace(cho_factor=cho_factor))
    monkeypatch.setattr(linalg, "CHOLMOD_API", "0.5")
    a = sp.csc_matrix(np.array([[2.0, -1, 0], [-1, 2, -1], [0, -1, 2]]))
    f = linalg.factorize(a, method="cholmod")
    assert calls["order"] == "nesdis" and f.method == "cholmod"
    assert np.allclose(a @ f.solve(np.ones(3)), 1.0)
    linalg.factorize(a, method="cholmod", ordering="amd")
    assert calls["order"] == "amd"
    with pytest.raises(q.IndefiniteStiffnessError):
        linalg.factorize(sp.csc_matrix(np.diag([1.0, -1.0, 1.0])), method="cholmod")
