"""Sparse symmetric solvers: the ONLY module that imports scikit-sparse (and pyamg).

``factorize(A)`` returns a :class:`Factor` of a symmetric positive definite sparse
matrix.  CHOLMOD (scikit-sparse) is used when installed — both the 0.4 API
(``cholesky(A, ordering_method=...)``) and the 0.5 API (``cho_factor(A, order=...)``) are
handled here and nowhere else.  Without it, SciPy's SuperLU in symmetric mode (no
pivoting, so the diagonal of U gives the inertia) takes over, with a warning.
A matrix that is not positive definite raises :class:`IndefiniteStiffnessError` (a
negative pivot: unstable) or :class:`SingularStiffnessError` (a zero pivot: floppy mode),
with the offending column when the backend reports it.  :class:`Symbolic` keeps CHOLMOD's
symbolic analysis (ordering, supernodes) of a pattern for numeric refactorizations.

``iterative(A, groups)`` wraps conjugate gradients on all right-hand sides at once as a
Factor, preconditioned by smoothed-aggregation algebraic multigrid (:func:`multigrid`:
aggregation and prolongation by pyamg, when installed, the V-cycle here; :func:`rebuild`
for a nearby matrix) or by block Jacobi.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import IndefiniteStiffnessError, SingularStiffnessError, StiffnessError
from .resources import require_memory
from .sparse_kernels import axpy, chebyshev_step, spmm, xpby

try:  # scikit-sparse
    import sksparse.cholmod as _cholmod

    CHOLMOD_API = "0.5" if hasattr(_cholmod, "cho_factor") else "0.4"
except ImportError:  # pragma: no cover - depends on the installation
    _cholmod = None
    CHOLMOD_API = None

try:  # pyamg: the aggregation and Galerkin products of the multigrid setup
    import pyamg as _pyamg
except ImportError:  # pragma: no cover - depends on the installation
    _pyamg = None

ORDERINGS = ("default", "amd", "metis", "nesdis", "natural", "best")


class SolverFallbackWarning(UserWarning):
    """CHOLMOD is not installed: the slower SciPy fallback is used."""


def cholmod_available() -> bool:
    return _cholmod is not None


def amg_available() -> bool:
    return _pyamg is not None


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

    def solve(self, b: np.ndarray, tolerance=None) -> np.ndarray:
        """x with A x = b; ``tolerance`` (scalar or (k,)): relative residual of an iterative
        solve for this call (ignored by direct factors, which are exact)."""
        b = np.asarray(b, dtype=float)
        x = self._solve(b) if tolerance is None or self.method != "cg" else self._solve(b, tolerance)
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


def _cholmod_error(exc: Exception, n: int, scale: float) -> StiffnessError:
    """The typed error for an exception raised by CHOLMOD on an (n, n) matrix."""
    if "positive definite" in str(exc).lower() or type(exc).__name__.endswith("PositiveDefiniteError"):
        # CHOLMOD reports the failing column in its permuted order only: not a grain index
        return _not_pd(str(exc), None, scale, None)
    if "too large" in str(exc).lower() or type(exc).__name__.endswith(("TooLargeError", "OverflowError")):
        return StiffnessError(
            f"the Cholesky factor of this {n}-unknown matrix exceeds CHOLMOD's 32-bit index limit (2^31 "
            "entries, about 80000 grains): use the iterative solver (--solver cg)"
        )
    return StiffnessError(f"CHOLMOD failed: {exc}")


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
        raise _cholmod_error(exc, n, scale) from None
    return Factor(n, "cholmod", ordering, nnz, solve)


class Symbolic:
    """CHOLMOD's symbolic analysis (ordering, elimination tree, supernodes) of one pattern.

    ``Symbolic(pattern, ordering)`` analyzes the pattern of the symmetric sparse ``pattern``
    (n, n) (its values are ignored); :meth:`factorize` then computes the numeric factor of
    any matrix whose stored entries lie in that pattern (:meth:`embed` puts a matrix into
    it, explicit zeros included), skipping the analysis.  The factor is computed in place:
    a new factorization invalidates the Factor returned by the previous one.
    0.4 API: ``analyze`` + ``Factor.cholesky_inplace``; 0.5 API: ``CholeskyFactor(A)`` +
    ``.factorize(A)``.
    """

    def __init__(self, pattern, ordering: str = "default"):
        if not cholmod_available():
            raise StiffnessError("symbolic analysis needs scikit-sparse (CHOLMOD), which is not installed")
        if ordering not in ORDERINGS:
            raise ValueError(f"ordering must be one of {ORDERINGS}, got {ordering!r}")
        a = sp.csc_matrix(pattern, dtype=float, copy=True)  # its values are overwritten below
        if a.shape[0] != a.shape[1]:
            raise ValueError(f"matrix must be square, got {a.shape}")
        a.sum_duplicates()
        a.sort_indices()
        _require_factor_memory(a)
        self.n, self.ordering = a.shape[0], ordering
        self.indptr, self.indices = a.indptr.copy(), a.indices.copy()
        # one int64 key per stored entry, column-major like the CSC arrays (sorted)
        self._keys = np.repeat(np.arange(self.n, dtype=np.int64), np.diff(self.indptr)) * self.n + self.indices
        a.data[:] = 1.0
        try:
            if CHOLMOD_API == "0.4":
                self._f = _cholmod.analyze(a, ordering_method=_cholmod_ordering(ordering), mode="supernodal")
            else:  # 0.5 API
                self._f = _cholmod.CholeskyFactor(sp.csc_array(a), order=_cholmod_ordering(ordering))
        except Exception as exc:
            raise _cholmod_error(exc, self.n, 1.0) from None

    @property
    def nnz(self) -> int:
        return int(self.indices.size)

    def contains(self, a) -> bool:
        """True if every stored entry of ``a`` (n, n) lies in the analyzed pattern."""
        a = sp.csc_matrix(a, copy=True)
        if a.shape != (self.n, self.n):
            return False
        a.sum_duplicates()
        keys = np.repeat(np.arange(self.n, dtype=np.int64), np.diff(a.indptr)) * self.n + a.indices
        pos = np.searchsorted(self._keys, keys)
        return bool(np.all(pos < self._keys.size) and np.all(self._keys[np.minimum(pos, self._keys.size - 1)] == keys))

    def embed(self, a) -> sp.csc_matrix:
        """``a`` (n, n) with the analyzed pattern exactly (zeros where ``a`` stores nothing)."""
        a = sp.csc_matrix(a, dtype=float, copy=True)
        if a.shape != (self.n, self.n):
            raise ValueError(f"matrix shape {a.shape} differs from the analyzed ({self.n}, {self.n})")
        a.sum_duplicates()
        keys = np.repeat(np.arange(self.n, dtype=np.int64), np.diff(a.indptr)) * self.n + a.indices
        pos = np.minimum(np.searchsorted(self._keys, keys), self._keys.size - 1)
        if not np.all(self._keys[pos] == keys):
            raise ValueError("the matrix has entries outside the analyzed pattern: analyze their union")
        data = np.zeros(self._keys.size)
        data[pos] = a.data
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))

    def factorize(self, a) -> Factor:
        """Numeric Cholesky factor of the SPD ``a`` (n, n), whose entries lie in the pattern."""
        a = self.embed(a)
        scale = float(np.abs(a.diagonal()).max()) if self.n else 1.0
        try:
            if CHOLMOD_API == "0.4":
                self._f.cholesky_inplace(a)
                solve = self._f.solve_A
            else:
                self._f.factorize(sp.csc_array(a))
                solve = self._f.solve
        except Exception as exc:
            raise _cholmod_error(exc, self.n, scale) from None
        return Factor(self.n, "cholmod", self.ordering, -1, solve)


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


def _require_factor_memory(a) -> None:
    """Refuse a direct factorization whose factor cannot fit in memory.  Estimate: nnz(L) ≈
    0.1 nnz(A) √n on the benchmark packings (METIS, benchmarks/results/core_scaling.md), taken
    at 0.08 and 8 bytes an entry (the lower side), at most the dense triangle."""
    n, nnz = a.shape[0], a.nnz
    require_memory(8.0 * min(0.08 * nnz * np.sqrt(n), n * (n + 1) / 2.0),
                   f"the direct factorization of a {n}-unknown matrix ({nnz} entries)",
                   "use the iterative solver (--solver cg)")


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
    _require_factor_memory(a)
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


def pcg(a, b: np.ndarray, m, tolerance: float, max_iterations: int, x0: np.ndarray | None = None,
        ) -> tuple[np.ndarray, int]:
    """Preconditioned conjugate gradients on all columns of ``b`` (n, k) at once.

    One sparse product with an (n, k) block per iteration instead of k separate solves
    (several times faster for the six strain right-hand sides); a converged column keeps
    its x and residual (zero step) while the others go on.  ``m``: a :class:`Multigrid`
    or a sparse matrix (block Jacobi), applied to the (n, k) residual.  Stops when every
    column has ‖r‖ ≤ tolerance ‖b‖ (tolerance: scalar or one per column); returns
    (x, iterations), or raises IndefiniteStiffnessError (a direction with pᵀAp ≤ 0) or
    StiffnessError (no convergence).  ``x0`` (n, k): a starting guess (e.g. the solution
    of a nearby matrix).  Every product and update writes into the five (n, k) arrays
    made here (quasistatic.sparse_kernels): nothing of size n is allocated per iteration.
    """
    a = a if sp.issparse(a) and a.format == "csr" else sp.csr_matrix(a)
    b = np.ascontiguousarray(b, dtype=float)
    x = np.zeros_like(b) if x0 is None else np.array(x0, dtype=float).reshape(b.shape)
    r = b.copy() if x0 is None else spmm(a, x, np.empty_like(b), y=b, sign=-1)
    target = np.broadcast_to(tolerance, b.shape[1:]) * _norms(b)  # residual to reach
    live = _norms(r) > target
    if not live.any():
        return x, 0
    z = np.empty_like(b)
    _precondition(m, r, z)
    p = z.copy()
    ap = np.empty_like(b)
    rz = _coldots(r, z)
    for it in range(1, max_iterations + 1):
        spmm(a, p, ap)
        pap = _coldots(p, ap)
        if np.any(pap[live] <= 0):
            raise IndefiniteStiffnessError("conjugate gradients met a direction of non-positive stiffness: the "
                                           "matrix is not positive definite; run `quasistatic stability`")
        alpha = np.where(live, rz / np.where(live, pap, 1.0), 0.0)
        axpy(x, p, alpha)
        axpy(r, ap, -alpha)
        live &= _norms(r) > target
        if not live.any():
            return x, it
        _precondition(m, r, z)
        rz_new = _coldots(r, z)
        beta = np.where(live, rz_new / np.where(rz != 0, rz, 1.0), 0.0)
        rz = np.where(live, rz_new, rz)
        xpby(p, z, beta)
    raise StiffnessError(
        f"conjugate gradients did not reach a relative residual of {np.min(tolerance):g} in {max_iterations} "
        "iterations: "
        "the stiffness matrix is ill-conditioned; use a direct solver (--solver cholmod)"
    )


def _coldots(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Column dot products (k,) of u, v (n, k), without an (n, k) temporary."""
    return np.einsum("ij,ij->j", u, v)


def _norms(u: np.ndarray) -> np.ndarray:
    return np.sqrt(_coldots(u, u))


def _precondition(m, r: np.ndarray, out: np.ndarray) -> None:
    """out = M r for a Multigrid, a sparse matrix or anything with ``@``."""
    if isinstance(m, Multigrid):
        m.apply(r, out)
    elif sp.issparse(m):
        spmm(m if m.format == "csr" else sp.csr_matrix(m), r, out)
    else:
        out[...] = m @ r


# -- algebraic multigrid --------------------------------------------------------------
#: Smoothing: Chebyshev polynomial of degree AMG_DEGREE in D⁻¹A (D: the diagonal blocks of
#: one grain on the finest level, of one aggregate's coarse unknowns below), targeting the
#: eigenvalues in [λmax / AMG_RATIO, λmax]; coarsening by pyamg's smoothed aggregation (the
#: prolongation smoothed with pyamg's AMG_WEIGHTING weights) down to at most AMG_MAX_COARSE
#: unknowns, whose dense inverse is applied without BLAS.  Chosen on the benchmark packings
#: (N = 1000 and 4000, dense and near jamming): degrees 2, 3, 4 cost the same to ±10 % (fewer
#: iterations, dearer cycles), grain blocks take half the iterations of the point diagonal
#: near jamming, rotations added to the translations of the near-null space save no
#: iteration and double the setup, "local" weights give the same iterations as pyamg's
#: spectral estimate at a third of the setup, a coarsest level of ≤ 250 keeps its inverse
#: cheap (a BLAS call in the cycle would wake OpenBLAS's threads, whose spinning doubled the
#: CPU time of the cycle on this 2-core machine).
AMG_DEGREE = 3
AMG_RATIO = 30.0
AMG_MAX_COARSE = 250
AMG_WEIGHTING = "local"
#: λmax is the largest Ritz value of AMG_LANCZOS_STEPS preconditioned Lanczos (CG) steps,
#: a lower bound, times AMG_SAFETY: a Chebyshev smoother amplifies the modes above its
#: interval, so the estimate must not fall short of λmax.
AMG_LANCZOS_STEPS = 12
AMG_SAFETY = 1.1
#: D⁻¹A is stored (one product per smoothing step instead of two) up to this many entries;
#: above it (a million grains: 2.3e8 entries, 2.8 GB) it is applied as D⁻¹(A x), whose
#: block-diagonal D⁻¹ costs a fraction of A's product, and the copy of A is not made.
AMG_STORED_DA_MAX_NNZ = 100_000_000


def _dot(u: np.ndarray, v: np.ndarray) -> float:
    # not BLAS: on this shared machine OpenBLAS threads spin on vector dot products
    return float(np.einsum("i,i->", u, v))


def _lambda_max(a, dinv, steps: int = AMG_LANCZOS_STEPS, seed: int = 0) -> float:
    """Largest eigenvalue of D⁻¹A (a, dinv (n, n) SPD): Ritz value of preconditioned Lanczos."""
    n = a.shape[0]
    r = np.random.default_rng(seed).standard_normal(n)
    z = dinv @ r
    p = z.copy()
    rz = _dot(r, z)
    alphas, betas = [], []
    for _ in range(min(steps, n)):
        ap = a @ p
        pap = _dot(p, ap)
        if not pap > 0:
            break
        alpha = rz / pap
        r -= alpha * ap
        z = dinv @ r
        rz_new = _dot(r, z)
        alphas.append(alpha)
        betas.append(rz_new / rz)
        if not rz_new > 1e-30 * rz:
            break
        p = z + betas[-1] * p
        rz = rz_new
    k = len(alphas)
    if k == 0:
        return 1.0
    # the CG coefficients give the Lanczos tridiagonal matrix of D⁻¹A
    t = np.zeros((k, k))
    for j in range(k):
        t[j, j] = 1.0 / alphas[j] + (betas[j - 1] / alphas[j - 1] if j else 0.0)
        if j + 1 < k:
            t[j, j + 1] = t[j + 1, j] = np.sqrt(betas[j]) / alphas[j]
    return float(np.linalg.eigvalsh(t)[-1])


@dataclass
class _Level:
    a: sp.csr_matrix  # operator of this level
    p: sp.csr_matrix  # prolongation from the next coarser level
    r: sp.csr_matrix  # restriction to it (Pᵀ)
    dinv: sp.csr_matrix  # inverse diagonal blocks D⁻¹
    da: sp.csr_matrix | None  # D⁻¹A (inside A's block pattern: same nnz as A); None: applied as D⁻¹(A x)
    lmax: float  # upper end of the smoothed spectrum of D⁻¹A


class Multigrid:
    """Symmetric V-cycle of smoothed aggregation: ``m @ r`` ≈ A⁻¹ r, r (n,) or (n, k).

    Every operation acts on the k columns at once (sparse × dense-block products).  Pre-
    and post-smoothing are the same Chebyshev polynomial, so the cycle is a symmetric
    positive definite operator: a preconditioner for conjugate gradients.  The smoother
    iterates on the preconditioned residual z = D⁻¹(b − A x) with D⁻¹A formed once: one
    sparse product per degree instead of two (above AMG_STORED_DA_MAX_NNZ, two).  The cycle's
    work arrays are kept in the object and reused: one Multigrid serves one solve at a time
    (not two threads at once).
    """

    def __init__(self, levels: list, coarse: np.ndarray, degree: int = AMG_DEGREE, ratio: float = AMG_RATIO):
        self.levels = levels
        self.coarse = coarse  # dense inverse (or pseudo-inverse) of the coarsest operator
        self.degree = int(degree)
        self.ratio = float(ratio)
        self._buffers: dict = {}  # work arrays of the cycle per (level, column count)

    @property
    def sizes(self) -> list[int]:
        return [lv.a.shape[0] for lv in self.levels] + [int(self.coarse.shape[0])]

    @property
    def nnz(self) -> int:
        """Stored entries of the hierarchy (operators, transfers, smoother blocks, coarse inverse)."""
        n = sum(lv.a.nnz + lv.p.nnz + lv.r.nnz + lv.dinv.nnz + (lv.da.nnz if lv.da is not None else 0)
                for lv in self.levels)
        return int(n + self.coarse.size)

    def _work(self, k: int, ncols: int) -> dict:
        """The arrays (n_k, ncols) of level k's cycle, made once per column count and reused."""
        key = (k, ncols)
        w = self._buffers.get(key)
        if w is None:
            lv = self.levels[k]
            n, nc = lv.a.shape[0], lv.p.shape[1]
            w = {"zb": np.empty((n, ncols)), "z": np.empty((n, ncols)), "d": np.empty((n, ncols)),
                 "t": np.empty((n, ncols)) if lv.da is None else None,
                 "rc": np.empty((nc, ncols)), "ec": np.empty((nc, ncols))}
            self._buffers[key] = w
        return w

    def _da_update(self, lv: _Level, w: dict, v: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
        """out = y − D⁻¹A v (out may be y)."""
        if lv.da is not None:
            spmm(lv.da, v, out, y=y, sign=-1)
        else:
            spmm(lv.a, v, w["t"])
            spmm(lv.dinv, w["t"], out, y=y, sign=-1)

    def _smooth(self, lv: _Level, w: dict, x: np.ndarray, from_zero: bool) -> None:
        """``degree`` Chebyshev steps for lv.a x = b, in place on x (from 0 if ``from_zero``);
        w["zb"] = D⁻¹b."""
        lo = lv.lmax / self.ratio
        theta, delta = 0.5 * (lv.lmax + lo), 0.5 * (lv.lmax - lo)
        sigma = theta / delta
        rho = 1.0 / sigma
        z, d = w["z"], w["d"]
        if from_zero:
            z[...] = w["zb"]
        else:
            self._da_update(lv, w, x, w["zb"], z)
        np.divide(z, theta, out=d)
        if from_zero:
            x[...] = d
        else:
            x += d
        for _ in range(1, self.degree):
            self._da_update(lv, w, d, z, z)
            rho_new = 1.0 / (2.0 * sigma - rho)
            chebyshev_step(d, z, x, rho_new * rho, 2.0 * rho_new / delta)
            rho = rho_new

    def _cycle(self, k: int, b: np.ndarray, out: np.ndarray) -> None:
        """One V-cycle from level k for the (n_k, j) right-hand sides b, into ``out``."""
        if k == len(self.levels):
            # the dense coarse inverse by einsum, not BLAS: a BLAS call here would wake
            # OpenBLAS's threads, whose spinning between calls doubles the CPU time of the cycle
            np.einsum("ij,jk->ik", self.coarse, b, out=out)
            return
        lv = self.levels[k]
        w = self._work(k, b.shape[1])
        spmm(lv.dinv, b, w["zb"])
        self._smooth(lv, w, out, True)
        res = w["z"]  # free between the two smoothings
        spmm(lv.a, out, res, y=b, sign=-1)
        spmm(lv.r, res, w["rc"])
        self._cycle(k + 1, w["rc"], w["ec"])
        spmm(lv.p, w["ec"], out, y=out, sign=1)
        self._smooth(lv, w, out, False)

    def apply(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        """out (n, j) = the cycle applied to r (n, j), both C-contiguous float64."""
        self._cycle(0, r, out)
        return out

    def __matmul__(self, r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        r2 = np.ascontiguousarray(r[:, None] if r.ndim == 1 else r)
        x = self.apply(r2, np.empty_like(r2))
        return x[:, 0] if r.ndim == 1 else x


def multigrid(a, near_null: np.ndarray, groups: np.ndarray | None = None, *, degree: int | None = None,
              ratio: float | None = None, max_coarse: int | None = None) -> Multigrid:
    """Smoothed-aggregation hierarchy of the SPD matrix ``a`` (n, n): a :class:`Multigrid`.

    ``near_null`` (n, m): the vectors of low energy that the coarse spaces must represent —
    for a contact network the rigid translations of the grains (quasistatic.reduction);
    ``groups`` (n,): the grain of each unknown, whose blocks the finest smoother inverts.
    Needs pyamg (aggregation, smoothed prolongation, Galerkin products).
    """
    if _pyamg is None:
        raise StiffnessError("algebraic multigrid needs pyamg (pip install pyamg)")
    a = sp.csr_matrix(a, dtype=float)
    near_null = np.ascontiguousarray(near_null, dtype=float).reshape(a.shape[0], -1)
    m = near_null.shape[1]
    # module constants read at call time (the benchmarks vary them)
    max_coarse = AMG_MAX_COARSE if max_coarse is None else int(max_coarse)
    degree = AMG_DEGREE if degree is None else int(degree)
    ratio = AMG_RATIO if ratio is None else float(ratio)
    # prolongation smoothing with the local (Gershgorin) weight: pyamg's default estimates the
    # spectral radius by Arnoldi in Python on vectors, slower than everything else of the setup
    ml = _pyamg.smoothed_aggregation_solver(a, B=near_null, max_coarse=max_coarse, keep=False,
                                            smooth=("jacobi", {"omega": 4.0 / 3.0, "weighting": AMG_WEIGHTING}))
    transfers = [(sp.csr_matrix(lv.P), sp.csr_matrix(lv.R)) for lv in ml.levels[:-1]]
    return _build(a, transfers, groups, m, degree, ratio, [lv.A for lv in ml.levels[1:]])


def _build(a: sp.csr_matrix, transfers: list, groups, m: int, degree: int, ratio: float,
           coarse_operators: list | None = None) -> Multigrid:
    """The hierarchy of ``a`` on given transfers (P, R) per level: Galerkin operators R A P
    (or the given ``coarse_operators``, pyamg's), smoother blocks, λmax, and the dense
    inverse of the coarsest operator."""
    levels = []
    ak = a
    for k, (p, r) in enumerate(transfers):
        # coarse unknowns come in runs of m per aggregate (one per near-null vector)
        g = groups if (k == 0 and groups is not None) else np.arange(ak.shape[0]) // m
        dinv = block_jacobi(ak, g)
        da = (dinv @ ak).tocsr() if ak.nnz <= AMG_STORED_DA_MAX_NNZ else None
        levels.append(_Level(ak, p, r, dinv, da, AMG_SAFETY * _lambda_max(ak, dinv)))
        ak = sp.csr_matrix(coarse_operators[k]) if coarse_operators is not None else (r @ ak @ p).tocsr()
    ac = ak.toarray()
    try:
        coarse = sla.cho_solve(sla.cho_factor(ac), np.eye(ac.shape[0]))
    except np.linalg.LinAlgError:  # a coarse mechanism (consistent right-hand sides only)
        coarse = sla.pinvh(ac)
    mg = Multigrid(levels, coarse, degree, ratio)
    mg._groups, mg._m = groups, m
    return mg


def rebuild(mg: Multigrid, a, *, prolongation=None, groups=None) -> Multigrid:
    """``mg``'s aggregation and prolongations with the operators of a new matrix ``a``.

    For a sequence of nearby matrices (a compression path, quasistatic.pathsolve): the
    Galerkin operators, smoothers and coarse inverse follow ``a``; pyamg's aggregation,
    candidate fitting and prolongation smoothing are skipped.  ``prolongation`` (n, n1)
    replaces the finest one (e.g. the old one mapped to the unknowns of ``a``, when they
    differ), ``groups`` (n,) the finest smoother's blocks."""
    a = sp.csr_matrix(a, dtype=float)
    transfers = [(lv.p, lv.r) for lv in mg.levels]
    if prolongation is not None:
        p0 = sp.csr_matrix(prolongation)
        transfers[0] = (p0, p0.T.tocsr())
    if transfers[0][0].shape[0] != a.shape[0]:
        raise ValueError(f"matrix shape {a.shape} does not fit the finest prolongation {transfers[0][0].shape}")
    return _build(a, transfers, mg._groups if groups is None else groups, mg._m, mg.degree, mg.ratio)


PRECONDITIONERS = ("auto", "amg", "block-jacobi")


def iterative(a, groups: np.ndarray, tolerance: float = 1e-8, max_iterations: int = 20000, *,
              preconditioner: str = "auto", near_null: np.ndarray | None = None,
              fallback_shift: np.ndarray | None = None) -> Factor:
    """Conjugate gradients on the SPD matrix ``a`` (n, n), wrapped as a :class:`Factor`.

    preconditioner: "amg" (:func:`multigrid` with ``near_null`` (n, m); needs pyamg: without
    it block Jacobi is used, with a SolverFallbackWarning), "block-jacobi" (the inverse
    diagonal blocks of the ``groups`` (n,), e.g. the grain of each unknown), or "auto" (AMG
    when pyamg is installed and ``near_null`` is given, else block Jacobi, silently).
    ``tolerance`` is the relative residual of each solve (``factor.tolerance``, may be
    changed later; ``factor.solve(b, tolerance)`` for one call).  For matrices too large to
    factorize.  CG does not certify positive definiteness (it raises only if it meets a
    non-positive direction): use the stability analysis for that.  If it does and
    ``fallback_shift`` (n,) is given, the solves from then on are on ``a + diag(fallback_shift)``
    (``factor.shift`` = its largest entry; the caller refines against ``a``), as the direct
    path does for rolling mechanisms.  ``factor.stats`` holds the setup CPU time, the
    iterations of each solve and the multigrid level sizes.
    """
    import time

    if preconditioner not in PRECONDITIONERS:
        raise ValueError(f"preconditioner must be one of {PRECONDITIONERS}, got {preconditioner!r}")
    a = sp.csr_matrix(a, dtype=float)
    use_amg = preconditioner in ("auto", "amg") and near_null is not None and _pyamg is not None
    if preconditioner == "amg" and not use_amg:
        warnings.warn("algebraic multigrid asked for but " + ("pyamg is not installed" if _pyamg is None else
                      "no near-null space was given") + ": conjugate gradients use block Jacobi, which needs "
                      "several times more iterations; pip install pyamg", SolverFallbackWarning, stacklevel=2)
    t0 = time.process_time()
    if use_amg:
        m = multigrid(a, near_null, groups)
        name, nnz = "amg", m.nnz
    else:
        m = block_jacobi(a, groups)
        name, nnz = "block-jacobi", int(m.nnz)
    stats = {"iterations": [], "setup_cpu_s": time.process_time() - t0,
             "levels": m.sizes if use_amg else [a.shape[0]]}

    op = {"a": a}

    def solve(b, tol=None):
        b2 = np.asarray(b, dtype=float).reshape(b.shape[0], -1)
        tol = f.tolerance if tol is None else tol
        try:
            x, its = pcg(op["a"], b2, m, tol, max_iterations)
        except IndefiniteStiffnessError:
            if fallback_shift is None or f.shift:
                raise
            # a (rolling) mechanism made the symmetric part semi-definite, rounding made it
            # indefinite: shift it, as the direct path does (the preconditioner still fits)
            op["a"] = (a + sp.diags(np.asarray(fallback_shift, dtype=float))).tocsr()
            f.shift = float(np.max(fallback_shift))
            x, its = pcg(op["a"], b2, m, tol, max_iterations)
        stats["iterations"].append(its)
        return x.reshape(b.shape)

    f = Factor(a.shape[0], "cg", name, nnz, solve)
    f.stats = stats
    f.tolerance = tolerance
    f.preconditioner = m
    f.shift = 0.0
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
    if _pyamg is not None:
        out["pyamg"] = getattr(_pyamg, "__version__", "unknown")
    return out
