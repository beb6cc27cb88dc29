"""quasistatic.sparse_kernels: the in-place products and updates of the iterative solvers
equal SciPy's and NumPy's results bit for bit (same operations, same order), for any
numba thread count, with or without numba."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from quasistatic import linalg
from quasistatic import sparse_kernels as sk


@pytest.fixture(autouse=True)
def _kernels_on_small_arrays(monkeypatch):
    """The numba kernels also for these small arrays (when numba is installed)."""
    monkeypatch.setattr(sk, "NUMBA_MIN_SIZE", 0)


def _matrix(n=300, m=250, density=0.05, seed=0):
    a = sp.random(n, m, density=density, random_state=seed, format="csr")
    a.data = np.random.default_rng(seed).standard_normal(a.nnz)
    return a


@pytest.mark.parametrize("k", [1, 3, 6])
@pytest.mark.parametrize("sign", [0, 1, -1])
def test_spmm_equals_scipy_bit_for_bit(k, sign):
    a = _matrix()
    rng = np.random.default_rng(1)
    x, y = rng.standard_normal((250, k)), rng.standard_normal((300, k))
    want = a @ x if sign == 0 else (y + a @ x if sign > 0 else y - a @ x)
    out = np.full((300, k), np.nan)
    assert sk.spmm(a, x, out, y=None if sign == 0 else y, sign=sign) is out
    assert np.array_equal(out, want)
    # in place: out is y
    if sign:
        y2 = y.copy()
        sk.spmm(a, x, y2, y=y2, sign=sign)
        assert np.array_equal(y2, want)


def test_spmm_sign_without_y_is_refused():
    a = _matrix()
    with pytest.raises(ValueError, match="needs y"):
        sk.spmm(a, np.ones((250, 6)), np.empty((300, 6)), sign=1)


def test_updates_equal_numpy_bit_for_bit():
    rng = np.random.default_rng(2)
    y, x, z = (rng.standard_normal((400, 6)) for _ in range(3))
    alpha, beta = rng.standard_normal(6), rng.standard_normal(6)
    y1 = y.copy()
    sk.axpy(y1, x, alpha)
    assert np.array_equal(y1, y + x * alpha)
    p = y.copy()
    sk.xpby(p, z, beta)
    assert np.array_equal(p, z + y * beta)
    d, xx = y.copy(), x.copy()
    sk.chebyshev_step(d, z, xx, 0.7, -1.3)
    want_d = y * 0.7 + z * -1.3
    assert np.array_equal(d, want_d) and np.array_equal(xx, x + want_d)


@pytest.mark.skipif(not sk.HAVE_NUMBA, reason="numba (extra md) not installed: the kernels are NumPy's then")
def test_thread_count_does_not_change_a_bit():
    import numba

    a = _matrix(3000, 3000, 0.01, seed=3)
    x = np.random.default_rng(4).standard_normal((3000, 6))
    outs = []
    old = numba.get_num_threads()
    try:
        for t in sorted({1, numba.config.NUMBA_NUM_THREADS}):
            numba.set_num_threads(t)
            outs.append(sk.spmm(a, x, np.empty((3000, 6))))
    finally:
        numba.set_num_threads(old)
    assert all(np.array_equal(o, outs[0]) for o in outs)


def test_the_fallback_without_numba_gives_the_same_solve(monkeypatch):
    """CG with multigrid on an SPD matrix: the NumPy/SciPy path gives the same x bit for bit."""
    pytest.importorskip("pyamg")
    n = 600
    rng = np.random.default_rng(5)
    lap = sp.diags([-np.ones(n - 1), 2.05 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1], format="csr")
    b = rng.standard_normal((n, 6))
    m = linalg.multigrid(lap, np.ones((n, 1)), max_coarse=20)
    x1, it1 = linalg.pcg(lap, b, m, 1e-10, 500)
    monkeypatch.setattr(sk, "HAVE_NUMBA", False)
    m2 = linalg.multigrid(lap, np.ones((n, 1)), max_coarse=20)
    x2, it2 = linalg.pcg(lap, b, m2, 1e-10, 500)
    assert it1 == it2 and np.array_equal(x1, x2)
    assert np.linalg.norm(lap @ x1 - b) <= 1e-10 * np.linalg.norm(b) * 1.0001


def test_small_arrays_use_the_kernels_only_once_numba_is_loaded(monkeypatch):
    """Below NUMBA_MIN_SIZE the kernels run only in a process that has numba already (the
    choice never changes a result, only what a small solve pays for the import)."""
    import sys

    calls = []

    class Spy:
        def spmmk(self, *args):
            calls.append(args)

    monkeypatch.setattr(sk, "NUMBA_MIN_SIZE", 10**9)
    monkeypatch.setattr(sk, "HAVE_NUMBA", True)
    monkeypatch.setattr(sk, "_kernels", Spy)
    a, x, out = _matrix(), np.ones((250, 2)), np.empty((300, 2))
    monkeypatch.delitem(sys.modules, "numba", raising=False)
    sk.spmm(a, x, out)
    assert calls == [] and np.array_equal(out, a @ x)
    monkeypatch.setitem(sys.modules, "numba", object())
    sk.spmm(a, x, out)
    assert len(calls) == 1
