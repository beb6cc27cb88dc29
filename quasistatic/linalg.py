"""Sparse symmetric factorization: the ONLY module that imports scikit-sparse.

``factorize(A)`` returns a :class:`Factor` of a symmetric positive definite sparse
matrix.  CHOLMOD (scikit-sparse) is used when installed — both the 0.4 API
(``cholesky(A, ordering_method=...)``) and the 0.5 API (``cho_factor(A, order=...)``) are
handled here and nowhere else.  Without it, SciPy's SuperLU in symmetric mode (no
pivoting, so the diagonal of U gives the inertia) takes over, with a warning.
A matrix that is not positive definite raises :class:`IndefiniteStiffnessError` (a
negative pivot: unstable) or :class:`SingularStiffnessError` (a zero pivot: floppy mode),
with the offending column when the backend reports it.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import IndefiniteStiffnessError, SingularStiffnessError, StiffnessError

try:  # scikit-sparse
    import sksparse.cholmod as _cholmod

    CHOLMOD_API = "0.5" if hasattr(_cholmod, "cho_factor") else "0.4"
except ImportError:  # pragma: no cover - depends on the installation
    _cholmod = None
    CHOLMOD_API = None

ORDERINGS = ("default", "amd", "metis", "nesdis", "natural", "best")


class SolverFallbackWarning(UserWarning):
    """CHOLMOD is not installed: the slower SciPy fallback is used."""


def cholmod_available() -> bool:
    return _cholmod is not None


@dataclass
class Factor:
    """A factorization of a symmetric positive definite matrix (n, n).

    ``solve(b)`` takes (n,) or (n, k) and returns the same shape.  ``method`` is
    "cholmod" or "splu"; ``ordering`` the fill-reducing ordering asked for;
    ``nnz_factor`` the number of non-zeros of the factor L (or L + U).
    """

    n: int
    method: str
    ordering: str
    nnz_factor: int
    _solve: object = field(repr=False)

    def solve(self, b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, dtype=float)
        x = self._solve(b)
        return np.asarray(x).reshape(b.shape)


def _not_pd(message: str, column: int | None, diag_scale: float, pivot: float | None):
    where = f" at column {column}" if column is not None else ""
    if pivot is not None and abs(pivot) <= 1e-10 * diag_scale:
        return SingularStiffnessError(f"stiffness matrix is singular{where}: {message}", [])
    return IndefiniteStiffnessError(f"stiffness matrix is not positive definite{where}: {message}", [])


#: Largest matrix for which nnz(L) is recorded (it costs a copy of the factor).
NNZ_REPORT_MAX = 60_000


def _cholmod_ordering(ordering: str) -> str:
    """Our "default" is nested dissection: 0–10 % fewer flops than CHOLMOD's own default
    (AMD or METIS, whichever is better) on contact networks, and no AMD trial, whose
    factor overflows at large sizes (benchmarks/results/core_scaling.md)."""
    return "nesdis" if ordering == "default" else ordering


def _cholmod_factor(a: sp.csc_matrix, ordering: str) -> Factor:
    n = a.shape[0]
    scale = float(np.abs(a.diagonal()).max()) if n else 1.0
    try:
        if CHOLMOD_API == "0.4":
            f = _cholmod.cholesky(a, ordering_method=_cholmod_ordering(ordering), mode="supernodal")
            # nnz(L) needs a copy of the factor in SciPy form: only for moderate sizes
            nnz = int(f.L().nnz) if n <= NNZ_REPORT_MAX else -1
            solve = f.solve_A
        else:  # 0.5 API
            f = _cholmod.cho_factor(sp.csc_array(a), order=_cholmod_ordering(ordering))
            nnz = int(getattr(f, "nnz", 0) or 0)
            solve = f.solve
    except Exception as exc:  # CholmodNotPositiveDefiniteError and friends
        if "positive definite" in str(exc).lower() or type(exc).__name__.endswith("PositiveDefiniteError"):
            # CHOLMOD reports the failing column in its permuted order only: not a grain index
            raise _not_pd(str(exc), None, scale, None) from None
        if "too large" in str(exc).lower() or type(exc).__name__.endswith("TooLargeError"):
            raise StiffnessError(
                f"the Cholesky factor of this {n}-unknown matrix exceeds CHOLMOD's 32-bit index limit (2^31 "
                "entries, about 80000 grains): use the iterative solver (--solver cg)"
            ) from None
        raise StiffnessError(f"CHOLMOD failed: {exc}") from None
    return Factor(n, "cholmod", ordering, nnz, solve)


def _splu_factor(a: sp.csc_matrix, ordering: str) -> Factor:
    n = a.shape[0]
    permc = {"natural": "NATURAL"}.get(ordering, "MMD_AT_PLUS_A")
    try:
        lu = spla.splu(a, permc_spec=permc, diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError as exc:  # "Factor is exactly singular"
        raise SingularStiffnessError(f"stiffness matrix is singular: {exc}") from None
    d = lu.U.diagonal()
    scale = float(np.abs(a.diagonal()).max()) if n else 1.0
    bad = np.nonzero(d <= 1e-13 * scale)[0]
    if bad.size:
        k = int(bad[0])
        col = int(lu.perm_c[k])
        raise _not_pd(f"pivot {d[k]:.3g} ({bad.size} non-positive pivot(s))", col, scale, float(d[k]))
    return Factor(n, "splu", ordering, int(lu.L.nnz + lu.U.nnz), lu.solve)


def factorize(a, method: str = "auto", ordering: str = "default") -> Factor:
    """Factorize the symmetric positive definite sparse matrix ``a`` (n, n).

    method: "auto" (CHOLMOD if installed, else SuperLU with a warning), "cholmod", "splu".
    (Iterative solves: :func:`iterative`, chosen by quasistatic.reduction.reduced_solver.)
    ordering: fill-reducing ordering ("default" lets CHOLMOD try AMD and METIS).
    """
    if ordering not in ORDERINGS:
        raise ValueError(f"ordering must be one of {ORDERINGS}, got {ordering!r}")
    a = sp.csc_matrix(a, dtype=float)
    if a.shape[0] != a.shape[1]:
        raise ValueError(f"matrix must be square, got {a.shape}")
    if method == "auto":
        if cholmod_available():
            method = "cholmod"
        else:
            warnings.warn(
                "scikit-sparse (CHOLMOD) is not installed: using SciPy's SuperLU, which is slower "
                "and uses more memory; install scikit-sparse for large packings",
                SolverFallbackWarning, stacklevel=2,
            )
            method = "splu"
    if method == "cholmod":
        if not cholmod_available():
            raise StiffnessError("method='cholmod' asked for but scikit-sparse is not installed")
        return _cholmod_factor(a, ordering)
    if method == "splu":
        return _splu_factor(a, ordering)
    raise ValueError(f"unknown method {method!r}; use 'auto', 'cholmod' or 'splu'")


def block_jacobi(a, groups: np.ndarray) -> sp.csr_matrix:
    """Inverse of the diagonal blocks of ``a`` (n, n) formed by the unknowns sharing a group id.

    ``groups`` (n,) int: e.g. the grain of each unknown (blocks of 3 to 6).  Blocks of equal
    size are inverted together (batched), so the cost is linear in n.
    """
    a = sp.csr_matrix(a)
    groups = np.asarray(groups)
    order = np.argsort(groups, kind="stable")
    g_sorted = groups[order]
    starts = np.flatnonzero(np.r_[True, g_sorted[1:] != g_sorted[:-1]])
    sizes = np.diff(np.r_[starts, len(groups)])
    rows, cols, vals = [], [], []
    for size in np.unique(sizes):
        first = starts[sizes == size]
        idx = order[first[:, None] + np.arange(size)[None, :]]  # (nb, size)
        r = np.broadcast_to(idx[:, :, None], (len(idx), size, size))
        c = np.broadcast_to(idx[:, None, :], (len(idx), size, size))
        blocks = np.asarray(a[r.ravel(), c.ravel()]).reshape(len(idx), size, size)
        try:
            inv = np.linalg.inv(blocks)
        except np.linalg.LinAlgError:  # a singular block (rolling grain): pseudo-inverse
            inv = np.linalg.pinv(blocks)
        rows.append(r.ravel())
        cols.append(c.ravel())
        vals.append(inv.ravel())
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=a.shape)


def pcg(a, b: np.ndarray, m, tolerance: float, max_iterations: int) -> tuple[np.ndarray, int]:
    """Preconditioned conjugate gradients on all columns of ``b`` (n, k) at once.

    One sparse product with an (n, k) block per iteration instead of k separate solves
    (several times faster for the six strain right-hand sides).  Stops when every column
    has ‖r‖ ≤ tolerance ‖b‖; returns (x, iterations) or raises StiffnessError.
    """
    x = np.zeros_like(b)
    r = b.copy()
    bnorm = np.linalg.norm(b, axis=0)
    live = bnorm > 0
    z = m @ r
    p = z.copy()
    rz = np.einsum("ij,ij->j", r, z)
    for it in range(1, max_iterations + 1):
        ap = a @ p
        pap = np.einsum("ij,ij->j", p, ap)
        if np.any(pap[live] <= 0):
            raise StiffnessError("conjugate gradients met a direction of non-positive stiffness: the matrix is "
                                 "not positive definite; run `quasistatic stability`")
        alpha = np.where(live, rz / np.where(live, pap, 1.0), 0.0)
        x += p * alpha
        r -= ap * alpha
        live &= np.linalg.norm(r, axis=0) > tolerance * bnorm
        if not live.any():
            return x, it
        z = m @ r
        rz_new = np.einsum("ij,ij->j", r, z)
        beta = np.where(live, rz_new / np.where(rz != 0, rz, 1.0), 0.0)
        rz = rz_new
        p = z + p * beta
    raise StiffnessError(
        f"conjugate gradients did not reach a relative residual of {tolerance:g} in {max_iterations} iterations: "
        "the stiffness matrix is ill-conditioned; use a direct solver (--solver cholmod)"
    )


def iterative(a, groups: np.ndarray, tolerance: float = 1e-8, max_iterations: int = 20000) -> Factor:
    """Conjugate gradients preconditioned by block Jacobi, wrapped as a :class:`Factor`.

    For matrices too large to factorize.  ``tolerance`` is the relative residual of each
    solve; moduli, being quadratic forms of the solution, converge about as its square
    (benchmarks/results/solvers.md).  CG does not certify positive definiteness (it raises
    only if it meets a non-positive direction): use the stability analysis for that.
    """
    a = sp.csr_matrix(a, dtype=float)
    m = block_jacobi(a, groups)
    stats = {"iterations": []}

    def solve(b):
        b2 = np.asarray(b, dtype=float).reshape(b.shape[0], -1)
        x, its = pcg(a, b2, m, tolerance, max_iterations)
        stats["iterations"].append(its)
        return x.reshape(b.shape)

    f = Factor(a.shape[0], "cg", "block-jacobi", int(m.nnz), solve)
    f.stats = stats
    f.tolerance = tolerance
    return f


def backend_versions() -> dict:
    """Versions of the linear-algebra backends, for provenance."""
    import scipy

    out = {"scipy": scipy.__version__, "cholmod_api": CHOLMOD_API}
    if _cholmod is not None:
        try:
            from importlib.metadata import version

            out["scikit-sparse"] = version("scikit-sparse")
        except Exception:  # pragma: no cover
            out["scikit-sparse"] = "unknown"
    return out
