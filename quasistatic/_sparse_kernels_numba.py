"""The numba kernels of quasistatic.sparse_kernels (imported by it at the first large call,
so that small solves do not load numba).  Each row is computed by one thread, in the order
of SciPy's ``csr_matvecs``: results independent of the thread count."""

import numba as _nb
import numpy as np

_jit = _nb.njit(parallel=True, cache=True, boundscheck=False)


@_jit
def spmm6(indptr, indices, data, x, y, sign, out):  # pragma: no cover - compiled
    for i in _nb.prange(out.shape[0]):
        a0 = a1 = a2 = a3 = a4 = a5 = 0.0
        for jj in range(indptr[i], indptr[i + 1]):
            v = data[jj]
            j = indices[jj]
            a0 += v * x[j, 0]
            a1 += v * x[j, 1]
            a2 += v * x[j, 2]
            a3 += v * x[j, 3]
            a4 += v * x[j, 4]
            a5 += v * x[j, 5]
        if sign == 0:
            out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4], out[i, 5] = a0, a1, a2, a3, a4, a5
        elif sign > 0:
            out[i, 0] = y[i, 0] + a0
            out[i, 1] = y[i, 1] + a1
            out[i, 2] = y[i, 2] + a2
            out[i, 3] = y[i, 3] + a3
            out[i, 4] = y[i, 4] + a4
            out[i, 5] = y[i, 5] + a5
        else:
            out[i, 0] = y[i, 0] - a0
            out[i, 1] = y[i, 1] - a1
            out[i, 2] = y[i, 2] - a2
            out[i, 3] = y[i, 3] - a3
            out[i, 4] = y[i, 4] - a4
            out[i, 5] = y[i, 5] - a5


@_jit
def spmmk(indptr, indices, data, x, y, sign, out):  # pragma: no cover - compiled
    k = out.shape[1]
    for i in _nb.prange(out.shape[0]):
        acc = np.zeros(k)
        for jj in range(indptr[i], indptr[i + 1]):
            v = data[jj]
            j = indices[jj]
            for c in range(k):
                acc[c] += v * x[j, c]
        for c in range(k):
            if sign == 0:
                out[i, c] = acc[c]
            elif sign > 0:
                out[i, c] = y[i, c] + acc[c]
            else:
                out[i, c] = y[i, c] - acc[c]


@_jit
def axpy(y, x, alpha):  # pragma: no cover - compiled
    for i in _nb.prange(y.shape[0]):
        for c in range(y.shape[1]):
            y[i, c] = y[i, c] + x[i, c] * alpha[c]


@_jit
def chebyshev_step(d, z, x, c1, c2):  # pragma: no cover - compiled
    for i in _nb.prange(d.shape[0]):
        for c in range(d.shape[1]):
            v = d[i, c] * c1 + z[i, c] * c2
            d[i, c] = v
            x[i, c] = x[i, c] + v


@_jit
def xpby(p, z, beta):  # pragma: no cover - compiled
    for i in _nb.prange(p.shape[0]):
        for c in range(p.shape[1]):
            p[i, c] = z[i, c] + p[i, c] * beta[c]
