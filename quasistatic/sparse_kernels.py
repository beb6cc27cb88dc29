"""Row-parallel kernels of the iterative solvers: sparse (CSR) times a block of columns, and
the column-scaled vector updates of conjugate gradients and the multigrid smoother, all
writing into arrays the caller keeps.

Why: the solves work on (n, k) blocks (k = 6 strain right-hand sides).  SciPy's product
and NumPy's arithmetic allocate a new (n, k) array for every result; at a million grains
each is 280 MB, whose first touch (the kernel zeroing fresh pages) was 41 % of the solve's
CPU time.  Here every result goes into a buffer reused from call to call, the product with
k = 6 columns keeps its six sums in registers (1.35 × SciPy's loop on one thread), and the
rows are split between numba's threads.

Deterministic: each row is computed by one thread, with the same operations in the same
order as SciPy's ``csr_matvecs`` (each row's products summed in stored order), so the
results are identical bit for bit for any thread count, and identical to the NumPy/SciPy
path taken by arrays below NUMBA_MIN_SIZE entries in a process without numba loaded, and
when numba (extra ``md``) is not installed.  Arrays: float64, C-contiguous;
``a`` a ``scipy.sparse.csr_matrix`` with sorted or unsorted indices (order as stored).
"""

from __future__ import annotations

import importlib.util
import sys

import numpy as np

__all__ = ["HAVE_NUMBA", "NUMBA_MIN_SIZE", "axpy", "chebyshev_step", "spmm", "xpby"]

HAVE_NUMBA = importlib.util.find_spec("numba") is not None
#: Arrays (n, k) with fewer entries than this go through NumPy/SciPy (the same results) unless
#: numba is imported already (by the MD engine, a study, a report): for a small solve in a
#: fresh process numba's import and the kernels' cache load (about 1.4 s) cost more than the
#: kernels save (N = 4000, benchmarks/results/solve_stages.md: 0.59 → 0.42 CPU s for a state
#: A, 1.44 → 1.07 for a D).
NUMBA_MIN_SIZE = 1_000_000

_K = None  # the compiled kernels, loaded at the first large call


def _kernels():
    global _K
    if _K is None:
        _K = importlib.import_module("._sparse_kernels_numba", __package__)
    return _K


def _fast(size: int) -> bool:
    return HAVE_NUMBA and (size >= NUMBA_MIN_SIZE or "numba" in sys.modules)


def spmm(a, x: np.ndarray, out: np.ndarray, y: np.ndarray | None = None, sign: int = 0) -> np.ndarray:
    """``out`` (n, k) = A x (``sign`` 0), y + A x (1) or y − A x (−1); x (m, k), y (n, k).

    ``out`` may be ``y`` (an in-place update), never ``x``.  Returns ``out``."""
    if sign != 0 and y is None:
        raise ValueError("spmm: sign ±1 needs y")
    if _fast(out.size):
        k = _kernels()
        fn = k.spmm6 if out.shape[1] == 6 else k.spmmk
        fn(a.indptr, a.indices, a.data, x, out if y is None else y, int(sign), out)
        return out
    ax = a @ x
    if sign == 0:
        out[...] = ax
    elif sign > 0:
        np.add(y, ax, out=out)
    else:
        np.subtract(y, ax, out=out)
    return out


def axpy(y: np.ndarray, x: np.ndarray, alpha: np.ndarray) -> None:
    """y[:, c] += alpha[c] x[:, c], in place; y, x (n, k), alpha (k,)."""
    alpha = np.ascontiguousarray(alpha, dtype=float)
    if _fast(y.size):
        _kernels().axpy(y, x, alpha)
    else:
        y += x * alpha


def xpby(p: np.ndarray, z: np.ndarray, beta: np.ndarray) -> None:
    """p[:, c] = z[:, c] + beta[c] p[:, c], in place; p, z (n, k), beta (k,)."""
    beta = np.ascontiguousarray(beta, dtype=float)
    if _fast(p.size):
        _kernels().xpby(p, z, beta)
    else:
        np.add(z, p * beta, out=p)


def chebyshev_step(d: np.ndarray, z: np.ndarray, x: np.ndarray, c1: float, c2: float) -> None:
    """d = c1 d + c2 z, then x += d, in place; d, z, x (n, k)."""
    if _fast(d.size):
        _kernels().chebyshev_step(d, z, x, float(c1), float(c2))
    else:
        d *= c1
        d += z * c2
        x += d
