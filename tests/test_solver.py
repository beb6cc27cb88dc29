"""Linear algebra: CHOLMOD against the fallback, typed errors, sliding options."""

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from builders import disordered_fcc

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


def _reduced(p):
    from quasistatic.assembly import assemble
    from quasistatic.reduction import reduce_dofs
    c = q.find_contacts(p)
    s = assemble(p, c)
    red = reduce_dofs(p, c, s, False)
    kr = (red.Q.T @ s.K @ red.Q).tocsr()
    return s, red, kr


needs_amg = pytest.mark.skipif(not linalg.amg_available(), reason="pyamg not installed in this environment")


@pytest.mark.parametrize("method", ["cg-amg", "cg-jacobi"])
@pytest.mark.parametrize("tangential", [0.0, 0.5])
def test_iterative_solver_agrees_with_direct(method, tangential):
    """CG (AMG or block Jacobi) against CHOLMOD/SuperLU, refinement for the prestress part included.

    A posteriori bound: the reduced solutions differ by e = K⁻¹ r (r = Qᵀξ − K y, K the
    non-symmetric reduced matrix), so each entry of C differs by at most ‖row_i(D Q)‖ ‖r_j‖ /
    (σ_min(K) V); and B, G within 1e-6, the accuracy quasistatic.reduction.ITERATIVE_TOLERANCE
    promises (benchmarks/results/solvers.md)."""
    from quasistatic.reduction import ITERATIVE_TOLERANCE, reduced_solver
    if method == "cg-amg" and not linalg.amg_available():
        pytest.skip("pyamg not installed in this environment")
    p = disordered_fcc(seed=12, tangential=tangential)
    direct = elastic_tensor(p)
    cg = elastic_tensor(p, method=method)
    assert cg.solver["method"] == "cg" and cg.solver["ordering"] == method.split("-")[1].replace("jacobi", "block-jacobi")
    assert abs(cg.bulk_modulus / direct.bulk_modulus - 1) < 1e-6
    assert abs(cg.shear_modulus / direct.shear_modulus - 1) < 1e-6
    s, red, kr = _reduced(p)
    solver = reduced_solver(s, red, method=method, packing=p)
    x = solver.solve(s.xi, s.xi_scale)
    y = red.Q.T @ x  # the reduced unknowns (Q has orthogonal columns: Qᵀ Q is diagonal)
    y = y / np.asarray(red.Q.multiply(red.Q).sum(axis=0)).ravel()[:, None]
    r = red.Q.T @ s.xi - kr @ y
    assert np.max(np.linalg.norm(r, axis=0) / s.xi_scale) <= 10 * ITERATIVE_TOLERANCE  # its claim (or `accept`)
    sigma_min = np.linalg.svd(kr.toarray(), compute_uv=False)[-1]
    dq = (s.stress_coupling @ red.Q).toarray() if sp.issparse(s.stress_coupling) else s.stress_coupling @ red.Q
    bound = np.outer(np.linalg.norm(dq, axis=1), np.linalg.norm(r, axis=0)) / sigma_min / s.volume
    assert np.all(np.abs(cg.voigt - direct.voigt) <= bound * (1 + 1e-6) + 1e-12 * np.abs(direct.voigt).max())


@needs_amg
def test_cg_energy_error_bound_with_amg():
    """CG from zero on SPD K: bᵀ(y* − y) = ‖y* − y‖²_K = rᵀK⁻¹r ∈ [0, ‖r‖²/λ_min] for each column,
    the rigorous error of the moduli's quadratic forms (here at a loose 1e-4, so it is not 0)."""
    from quasistatic.reduction import near_null_space
    p = disordered_fcc(seed=13, tangential=0.0)
    s, red, kr = _reduced(p)
    ks = (0.5 * (kr + kr.T)).tocsr()
    b = red.Q.T @ s.xi
    m = linalg.multigrid(ks, near_null_space(red), red.particle_of_column())
    y, its = linalg.pcg(ks, b, m, 1e-4, 500)
    exact = np.linalg.solve(ks.toarray(), b)
    r = b - ks @ y
    lam_min = np.linalg.eigvalsh(ks.toarray())[0]
    err = np.einsum("ij,ij->j", b, exact - y)
    scale = np.einsum("ij,ij->j", b, exact)
    assert its >= 1
    assert np.all(err >= -1e-12 * scale)
    assert np.all(err <= np.linalg.norm(r, axis=0) ** 2 / lam_min * (1 + 1e-8) + 1e-12 * scale)
    assert np.all(np.linalg.norm(r, axis=0) <= 1e-4 * np.linalg.norm(b, axis=0))


@needs_amg
def test_multigrid_is_a_symmetric_positive_block_operator():
    from quasistatic.reduction import near_null_space
    p = disordered_fcc(seed=14)
    s, red, kr = _reduced(p)
    ks = (0.5 * (kr + kr.T)).tocsr()
    m = linalg.multigrid(ks, near_null_space(red), red.particle_of_column(), max_coarse=50)
    assert len(m.sizes) >= 2 and m.sizes[-1] <= 50
    rng = np.random.default_rng(0)
    u = rng.standard_normal((ks.shape[0], 3))
    mu = m @ u
    # the six strains at once = one at a time
    assert np.allclose(mu[:, 1], m @ u[:, 1], rtol=0, atol=1e-12 * np.abs(mu).max())
    gram = u.T @ mu  # uᵀ M u: symmetric positive definite
    assert np.allclose(gram, gram.T, rtol=1e-10, atol=0)
    assert np.linalg.eigvalsh(0.5 * (gram + gram.T))[0] > 0
    # rebuilt on the same matrix: the same operator
    assert np.allclose(linalg.rebuild(m, ks) @ u, mu, rtol=0, atol=1e-12 * np.abs(mu).max())
    # D⁻¹A applied as two products (the memory-saving path of very large matrices): the same
    # operator to rounding
    assert all(lv.da is not None for lv in m.levels)
    original = linalg.AMG_STORED_DA_MAX_NNZ
    try:
        linalg.AMG_STORED_DA_MAX_NNZ = 0
        lean = linalg.rebuild(m, ks)
    finally:
        linalg.AMG_STORED_DA_MAX_NNZ = original
    assert all(lv.da is None for lv in lean.levels) and lean.nnz < m.nnz
    assert np.allclose(lean @ u, mu, rtol=0, atol=1e-12 * np.abs(mu).max())


def test_cg_without_pyamg_falls_back_to_block_jacobi(monkeypatch):
    p = disordered_fcc(seed=15)
    direct = elastic_tensor(p)
    monkeypatch.setattr(linalg, "_pyamg", None)
    with warnings.catch_warnings():
        warnings.simplefilter("error", linalg.SolverFallbackWarning)  # "cg": no warning
        r = elastic_tensor(p, method="cg")
    assert r.solver["ordering"] == "block-jacobi"
    with pytest.warns(linalg.SolverFallbackWarning, match="pyamg"):
        r2 = elastic_tensor(p, method="cg-amg")  # asked for explicitly: warned
    assert r2.solver["ordering"] == "block-jacobi"
    for res in (r, r2):
        assert abs(res.bulk_modulus / direct.bulk_modulus - 1) < 1e-6
        assert abs(res.shear_modulus / direct.shear_modulus - 1) < 1e-6
    with pytest.raises(q.StiffnessError, match="pyamg"):
        linalg.multigrid(sp.identity(3, format="csr"), np.ones((3, 1)))


def test_auto_switches_by_size(monkeypatch):
    from quasistatic import reduction
    p = disordered_fcc(seed=16)
    n_red = elastic_tensor(p).solver["n_reduced"]
    assert elastic_tensor(p).solver["method"] == "cholmod"  # small: direct
    monkeypatch.setattr(reduction, "AMG_ABOVE", n_red - 1)
    monkeypatch.setattr(reduction, "JACOBI_ABOVE", n_red + 1)
    r = elastic_tensor(p)
    assert (r.solver["method"], r.solver["ordering"]) == (("cg", "amg") if linalg.amg_available() else ("cholmod", "default"))
    monkeypatch.setattr(linalg, "_pyamg", None)  # without pyamg the block-Jacobi threshold applies
    assert elastic_tensor(p).solver["method"] == "cholmod"
    monkeypatch.setattr(reduction, "JACOBI_ABOVE", n_red - 1)
    assert elastic_tensor(p).solver["ordering"] == "block-jacobi"
    with pytest.raises(ValueError, match="unknown method"):
        elastic_tensor(p, method="multigrid")


def test_iterative_shifts_an_indefinite_mechanism():
    """A symmetric matrix with one direction of (rounding-level) negative stiffness: CG meets
    it and raises, unless a fallback shift is given, with which it solves the shifted system."""
    rng = np.random.default_rng(1)
    n = 40
    u, _ = np.linalg.qr(rng.standard_normal((n, n)))
    lam = np.linspace(1.0, 10.0, n)
    lam[0] = -1e-9  # the mechanism
    a = sp.csr_matrix(u @ np.diag(lam) @ u.T)
    b = rng.standard_normal((n, 2))
    groups = np.arange(n) // 4
    with pytest.raises(q.IndefiniteStiffnessError):
        linalg.iterative(a, groups, 1e-10, preconditioner="block-jacobi").solve(b)
    shift = np.full(n, 1e-3)
    f = linalg.iterative(a, groups, 1e-10, preconditioner="block-jacobi", fallback_shift=shift)
    x = f.solve(b)
    assert f.shift == pytest.approx(1e-3)
    r = b - (a + sp.diags(shift)) @ x
    assert np.all(np.linalg.norm(r, axis=0) <= 1e-10 * np.linalg.norm(b, axis=0))


@needs_amg
def test_cg_handles_the_rolling_mechanism_of_bcc():
    from quasistatic.lattices import lattice
    p = lattice("bcc", 2, 1e-3, 1e-4)
    direct = elastic_tensor(p)
    assert direct.solver["mechanism_shift"] > 0
    cg = elastic_tensor(p, method="cg-amg")
    assert abs(cg.bulk_modulus / direct.bulk_modulus - 1) < 1e-6
    assert abs(cg.shear_modulus / direct.shear_modulus - 1) < 1e-6


def test_symbolic_analysis_refactorizes_a_pattern():
    if not linalg.cholmod_available():
        pytest.skip("scikit-sparse not installed in this environment")
    rng = np.random.default_rng(2)
    n = 30
    pattern = sp.random(n, n, density=0.2, random_state=3)
    pattern = sp.csc_matrix(pattern + pattern.T + sp.identity(n))
    sym = linalg.Symbolic(pattern)
    b = rng.standard_normal(n)
    for _ in range(2):  # two matrices: the full pattern, then a part of it (explicit zeros)
        m = pattern.copy()
        m.data = rng.uniform(-1, 1, m.nnz)
        m = sp.csc_matrix(m + m.T)
        if _:
            m = sp.csc_matrix(sp.triu(m, 1) + sp.triu(m, 1).T)
        m = m + sp.diags(np.abs(m).sum(axis=1).A.ravel() + 1.0)  # diagonally dominant: SPD
        assert sym.contains(m)
        x = sym.factorize(m).solve(b)
        assert np.allclose(m @ x, b, rtol=0, atol=1e-12 * np.abs(b).max())
    outside = sp.csc_matrix(np.ones((n, n)))
    assert not sym.contains(outside)
    with pytest.raises(ValueError, match="outside the analyzed pattern"):
        sym.factorize(outside)
    with pytest.raises(q.IndefiniteStiffnessError):
        sym.factorize(sp.csc_matrix(pattern - 10 * sp.identity(n)))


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

    class CholeskyFactor:  # 0.5: the constructor analyzes, factorize(A) is numeric, in place
        def __init__(self, a, order=None):
            assert isinstance(a, sp.csc_array)
            calls["analyze"] = order
            self.pattern = (a.indptr.copy(), a.indices.copy())

        def factorize(self, a):
            assert np.array_equal(a.indptr, self.pattern[0]) and np.array_equal(a.indices, self.pattern[1])
            if np.any(a.diagonal() <= 0):
                raise NotPD("matrix not positive definite")
            self.lu = sp.linalg.splu(sp.csc_matrix(a))
            return self

        def solve(self, b):
            return self.lu.solve(b)

    monkeypatch.setattr(linalg._cholmod, "CholeskyFactor", CholeskyFactor, raising=False)
    sym = linalg.Symbolic(sp.csc_matrix(np.ones((3, 3))), ordering="metis")
    assert calls["analyze"] == "metis"
    assert np.allclose(a @ sym.factorize(a).solve(np.ones(3)), 1.0)  # a's zeros embedded in the full pattern
    with pytest.raises(q.IndefiniteStiffnessError):
        sym.factorize(sp.csc_matrix(np.diag([1.0, -1.0, 1.0])))
