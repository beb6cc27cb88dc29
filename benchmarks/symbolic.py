"""Exact size and flop count of a Cholesky factor from the symbolic analysis alone.

CHOLMOD's analysis (``quasistatic.linalg``'s backend, through scikit-sparse) gives the
fill-reducing permutation P; the elimination tree of P A Pᵀ and the row subtrees then give
the column counts c_j of L exactly (Liu's algorithm, O(nnz(L)) time, O(n) memory, compiled
with numba).  nnz(L) = Σ c_j and the factorization costs Σ c_j² flops (the count CHOLMOD
reports as ``fl``; the supernodal factor may store a few explicit zeros more).  This lets the
benchmark state the work of factorizations too large to run on the machine.
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp


@numba.njit(cache=True)
def _column_counts(indptr, indices, n):
    parent = -np.ones(n, np.int64)
    ancestor = -np.ones(n, np.int64)
    for j in range(n):  # elimination tree (upper triangle by columns: rows i < j)
        for p in range(indptr[j], indptr[j + 1]):
            i = indices[p]
            while i != -1 and i < j:
                inext = ancestor[i]
                ancestor[i] = j
                if inext == -1:
                    parent[i] = j
                i = inext
    count = np.ones(n, np.int64)
    mark = -np.ones(n, np.int64)
    for k in range(n):  # row k of L: the row subtree reached from the entries of A(:k, k)
        mark[k] = k
        for p in range(indptr[k], indptr[k + 1]):
            i = indices[p]
            if i >= k:
                continue
            while mark[i] != k:
                count[i] += 1
                mark[i] = k
                i = parent[i]
    return count


def column_counts(a, perm) -> np.ndarray:
    """Column counts (n,) of the Cholesky factor of a[perm][:, perm] (a symmetric)."""
    a = sp.csc_matrix(a)
    b = sp.triu(a[perm][:, perm], format="csc")
    b.sort_indices()
    return _column_counts(b.indptr.astype(np.int64), b.indices.astype(np.int64), b.shape[0])


def factor_size(a, perm) -> dict:
    c = column_counts(a, perm).astype(float)
    return {"nnz_factor_exact": int(c.sum()), "flops": float(np.sum(c**2)), "max_column": int(c.max())}
