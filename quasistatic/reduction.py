"""Removal of the trivial modes of the stiffness matrix, and the solve.

The reduced unknowns are ``y`` with ``x = Q y`` (x the full grain-major DOF vector).
``Q`` (ndof, nred) drops, explicitly:

* rattlers (backbone.rattlers: iterative removal of grains with < 2 contacts with
  friction, < 4 without): all their DOFs;
* the global translations: the three translations of one backbone grain are fixed (the
  periodic cell then has no rigid-body translation left; forces are internal, so the
  dropped equations are implied by the kept ones and the solution is exact);
* rotations when the contacts are frictionless (assembly then has p = 3 DOFs per grain);
* for a frictional grain with exactly two contacts, its rotation about the line through the
  two contact points (it moves neither contact point, so it has no elastic stiffness).

Rotational unknowns are scaled by the grain radius (y_rot = R θ), so that every entry of
the reduced matrix is a stiffness in N/m and the factorization is well scaled.

The reduced matrix Q^T K Q is factorized through its symmetric part with CHOLMOD; the
small antisymmetric part that tangential prestress brings is handled by iterative
refinement (a few extra solves), so the result is the exact solution of the non-symmetric
system.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .assembly import StiffnessSystem
from .backbone import backbone_contacts
from .backbone import rattlers as find_rattlers
from .contacts import Contacts
from .errors import ConvergenceError, IndefiniteStiffnessError, SingularStiffnessError
from .linalg import Factor, amg_available, factorize, iterative
from .packing import Packing


@dataclass(frozen=True, eq=False)
class Reduction:
    """DOF reduction ``x = Q y`` (see module docstring)."""

    Q: sp.csr_matrix
    rattlers: np.ndarray  # (N,) bool
    pinned: int  # grain whose translations are fixed (-1 if none)
    spin_modes: np.ndarray  # grains with two contacts whose free spin was removed
    dofs_per_particle: int

    @property
    def size(self) -> int:
        return int(self.Q.shape[1])

    def particle_of_column(self) -> np.ndarray:
        """Grain index (nred,) of each reduced unknown."""
        q = self.Q.tocsc()
        rows = q.indices[q.indptr[:-1]]
        return rows // self.dofs_per_particle


def _spin_axis_blocks(packing: Packing, contacts: Contacts, grains: np.ndarray, back: np.ndarray):
    """(k, 6, 5) orthonormal complements (in scaled coordinates) of the free spin of two-contact grains."""
    out = np.zeros((len(grains), 6, 5))
    li, lj = contacts.lever_arms(packing.radii)
    bi, bj = contacts.i[back], contacts.j[back]
    # contact points (relative to the centre) of every backbone contact seen from each of its
    # two grains, grouped by grain with one sort
    owner = np.concatenate([bi, bj])
    pts = np.concatenate([li[back, None] * contacts.normal[back], -lj[back, None] * contacts.normal[back]])
    order = np.argsort(owner, kind="stable")
    owner, pts = owner[order], pts[order]
    first = np.searchsorted(owner, grains)
    for row, g in enumerate(grains):
        c1, c2 = pts[first[row]], pts[first[row] + 1]
        axis = c2 - c1
        axis = axis / np.linalg.norm(axis)
        mode = np.concatenate([np.cross(c1, axis), packing.radii[g] * axis])
        mode /= np.linalg.norm(mode)
        # orthonormal basis of the complement: the first 5 left singular vectors of I − m mᵀ
        u, _, _ = np.linalg.svd(np.eye(6) - np.outer(mode, mode))
        out[row] = u[:, :5]
    return out


def reduce_dofs(packing: Packing, contacts: Contacts, system: StiffnessSystem, frictionless: bool,
                rattlers: np.ndarray | None = None) -> Reduction:
    """Build the reduction ``Q`` for ``system`` (see module docstring).

    ``rattlers`` (N,) bool: precomputed :func:`quasistatic.backbone.rattlers` of ``contacts``."""
    n, p = packing.n, system.dofs_per_particle
    ratt = find_rattlers(contacts, n, frictionless) if rattlers is None else np.asarray(rattlers, dtype=bool)
    back = backbone_contacts(contacts, ratt)
    counts = np.bincount(contacts.i[back], minlength=n) + np.bincount(contacts.j[back], minlength=n)
    active = np.nonzero(~ratt)[0]
    if active.size == 0:
        raise SingularStiffnessError(
            "no grain carries force: every grain is a rattler (no contacts, or too few per grain)"
        )
    two = np.nonzero((~ratt) & (counts == 2))[0] if p == 6 else np.zeros(0, np.int64)
    candidates = active[counts[active] > 2] if p == 6 else active
    pinned = int(candidates[0] if candidates.size else active[0])
    is_two = np.zeros(n, bool)
    is_two[two] = True
    # columns per active grain: 5 (two-contact spin removed), p − 3 (pinned), p otherwise
    width = np.where(is_two[active], 5, np.where(active == pinned, p - 3, p))
    start = np.concatenate([[0], np.cumsum(width)[:-1]])
    ncol = int(width.sum())
    scale = np.ones((n, p))
    if p == 6:
        scale[:, 3:] = 1.0 / packing.radii[:, None]  # unknowns R θ for rotations
    plain = ~is_two[active]
    g, st = active[plain], start[plain]
    loc = np.tile(np.arange(p), (g.size, 1))
    colm = st[:, None] + loc - np.where(g == pinned, 3, 0)[:, None]
    keep = ~((g == pinned)[:, None] & (loc < 3))
    rows, cols, vals = [(g[:, None] * p + loc)[keep]], [colm[keep]], [scale[g[:, None], loc][keep]]
    if two.size:
        pos = dict(zip(active.tolist(), start.tolist()))
        for gg, blk in zip(two.tolist(), _spin_axis_blocks(packing, contacts, two, back)):
            blk = blk * scale[gg][:, None]
            rr, cc = np.nonzero(np.abs(blk) > 0)
            rows.append(gg * p + rr)
            cols.append(pos[gg] + cc)
            vals.append(blk[rr, cc])
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    q = sp.csr_matrix((vals, (rows, cols)), shape=(n * p, ncol))
    return Reduction(q, ratt, pinned, two, p)


@dataclass
class ReducedSolver:
    """Solves K x = b on the reduced space: K_r = Qᵀ K Q, factor of its symmetric part.

    ``iterations`` records the refinement steps of the last solve (0 when K_r is symmetric).
    """

    reduction: Reduction
    matrix: sp.csr_matrix
    factor: Factor
    symmetric: bool
    tolerance: float = 1e-12
    max_iterations: int = 100
    iterations: int = field(default=0)
    shift: float = 0.0
    residual: float = 0.0
    accept: float = 1e-9  # relative residual accepted when refinement stagnates (ACCEPT)

    def solve(self, b_full: np.ndarray, scale: np.ndarray | None = None) -> np.ndarray:
        """x (ndof, k) solving the reduced system for right-hand sides b_full (ndof, k).

        ``scale`` (k,): force scale of each right-hand side (e.g. the norm of its contact
        contributions before they cancel), against which the residual is measured; by
        default ‖b‖.  A right-hand side that is zero up to rounding (a lattice, where the
        affine motion is already in equilibrium) is then recognised as such.
        """
        q = self.reduction.Q
        b = q.T @ b_full
        y = self.factor.solve(b)
        self.iterations = 0
        self.residual = 0.0
        # an iterative factor may have shifted a mechanism during this solve: refine then too
        self.shift = max(self.shift, float(getattr(self.factor, "shift", 0.0)))
        if self.symmetric and self.shift == 0.0:
            return q @ y
        bnorm = np.linalg.norm(b, axis=0) if scale is None else np.asarray(scale, dtype=float)
        bnorm = np.where(bnorm > 0, bnorm, 1.0)
        history = []
        for it in range(1, self.max_iterations + 1):
            r = b - self.matrix @ y
            rel = float(np.max(np.linalg.norm(r, axis=0) / bnorm))
            history.append(rel)
            if rel <= self.tolerance or (len(history) > 3 and rel > 0.5 * history[-4] and rel <= self.accept):
                break  # converged, or stagnated at the rounding floor
            y = y + self.factor.solve(r, self._step_tolerance(r, bnorm))
            self.iterations = it
        self.residual = history[-1]
        if self.residual > self.accept:
            y = self._gmres(b, y)
        return q @ y

    def _step_tolerance(self, r, bnorm):
        """Relative accuracy a refinement step needs from an iterative factor (None: direct).

        The step δ (K_s δ = r to relative residual ε) leaves the residual ε‖r‖ + ‖(K − K_s) δ‖:
        ε = 0.3 × target × scale / ‖r‖ keeps the first term well below the target, so a step
        on a small residual costs a few iterations instead of a full solve."""
        inner = getattr(self.factor, "tolerance", None)
        if inner is None or self.factor.method != "cg":
            return None
        rn = np.linalg.norm(r, axis=0)
        return np.clip(0.3 * self.tolerance * bnorm / np.where(rn > 0, rn, 1.0), inner, 0.5)

    def _gmres(self, b, y0):
        """Fallback when refinement stalls: GMRES preconditioned by the symmetric factor."""
        m = spla.LinearOperator(self.matrix.shape, matvec=self.factor.solve)
        out = np.empty_like(y0)
        for k in range(b.shape[1]):
            x, info = spla.gmres(self.matrix, b[:, k], x0=y0[:, k], M=m, rtol=self.tolerance, maxiter=200)
            if info != 0:
                raise ConvergenceError(
                    "the non-symmetric (tangential prestress) part of the stiffness matrix is too large "
                    "for the solver to converge; try --no-prestress or --sliding free"
                )
            out[:, k] = x
        return out


# the defaults and choices of the solvers live in a module without imports, so that the CLI
# can name them in its help without loading scipy
from .solver_defaults import AMG_ABOVE, ITERATIVE_TOLERANCE, JACOBI_ABOVE, METHODS, SYMMETRY_RTOL  # noqa: E402

_PRECONDITIONER = {"cg": "auto", "cg-amg": "amg", "cg-jacobi": "block-jacobi"}


def iterative_above() -> int:
    """Reduced size above which method="auto" is iterative (depends on whether pyamg is installed)."""
    return AMG_ABOVE if amg_available() else JACOBI_ABOVE


def near_null_space(reduction: Reduction) -> np.ndarray:
    """(nred, 3): the three rigid translations of all grains in the reduced unknowns.

    Columns Qᵀ t_k (Q has unit entries on translations and orthonormal blocks on the
    two-contact grains, so this is the projection of t_k on the reduced space): the motions
    of lowest energy that the multigrid coarse spaces must represent."""
    p = reduction.dofs_per_particle
    t = np.zeros((reduction.Q.shape[0], 3))
    for k in range(3):
        t[k::p, k] = 1.0
    return np.asarray(reduction.Q.T @ t)


def is_symmetric(matrix: sp.spmatrix, rtol: float = SYMMETRY_RTOL) -> bool:
    """True when max |A − Aᵀ| ≤ ``rtol`` · max |A|: the one symmetry rule of the reduced matrices.

    Rounding of the assembled sums leaves |A − Aᵀ| ~ 1e-16 max |A| when no tangential force
    is carried; tangential prestress makes it ~ |F_T| / (|l| K_N) ≳ 1e-9 at any pressure of interest."""
    a = sp.csr_matrix(matrix)
    asym = a - a.T
    return asym.nnz == 0 or abs(asym).max() <= rtol * abs(a).max()


def reduced_solver(system: StiffnessSystem, reduction: Reduction, *, method: str = "auto",
                   ordering: str = "default", packing: Packing | None = None,
                   tolerance: float = ITERATIVE_TOLERANCE, matrix: sp.spmatrix | None = None) -> ReducedSolver:
    """Factorize the reduced stiffness matrix; typed errors name the grain of a failed pivot.

    method: one of METHODS; "auto" factorizes up to :func:`iterative_above` reduced unknowns
    and uses CG above (``tolerance``: relative residual of the iterative solves).
    If the plain factorization meets a zero pivot and the grains can rotate, the matrix is
    factorized again with a tiny shift on the rotational unknowns only (``MECHANISM_SHIFT``
    times the mean diagonal).  This handles rolling mechanisms — joint rotations that
    deform no contact, such as the counter-rotating sublattices of BCC and even-sized simple-cubic
    packings with friction — which neither couple to the strain nor change the stress;
    iterative refinement against the unshifted matrix then makes the solve exact for every
    consistent right-hand side, and a right-hand side that is not consistent (a mechanism
    that does couple to strain) fails to converge and raises.  Translational floppy modes
    and negative directions are never shifted: they raise.
    ``matrix``: K_r = Qᵀ K Q when the caller already has it (quasistatic.static.StaticSystem).
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; use one of {', '.join(METHODS)}")
    q = reduction.Q
    kr = (q.T @ system.K @ q).tocsr() if matrix is None else sp.csr_matrix(matrix)
    symmetric = is_symmetric(kr)
    ks = kr if symmetric else 0.5 * (kr + kr.T)
    if method == "auto":
        method = "cg" if kr.shape[0] > iterative_above() else "auto"
    if method in _PRECONDITIONER:
        shift = None
        if reduction.dofs_per_particle == 6 and packing is not None:
            shift = MECHANISM_SHIFT * float(np.mean(ks.diagonal())) * _rotation_weight(reduction, packing)
        factor = iterative(ks, reduction.particle_of_column(), tolerance=tolerance,
                           preconditioner=_PRECONDITIONER[method], near_null=near_null_space(reduction),
                           fallback_shift=shift)
        return iterative_solver(reduction, kr, factor, symmetric, tolerance)
    try:
        factor = factorize(ks, method=method, ordering=ordering)
        shifted = 0.0
    except (IndefiniteStiffnessError, SingularStiffnessError) as exc:
        first = exc
        factor = None
        if reduction.dofs_per_particle == 6 and packing is not None:
            rot = _rotation_weight(reduction, packing)
            if rot.any():
                shifted = MECHANISM_SHIFT * float(np.mean(ks.diagonal()))
                try:
                    factor = factorize(ks + sp.diags(shifted * rot), method=method, ordering=ordering)
                except (IndefiniteStiffnessError, SingularStiffnessError):
                    factor = None
        if factor is None:
            raise _located(first, reduction) from None
    solver = ReducedSolver(reduction, kr, factor, symmetric and shifted == 0.0)
    solver.shift = shifted
    return solver


#: Relative residual accepted when refinement stagnates at the rounding floor.
ACCEPT = 1e-9


def iterative_solver(reduction: Reduction, kr, factor: Factor, symmetric: bool, tolerance: float) -> ReducedSolver:
    """A ReducedSolver around an iterative ``factor`` (inner relative residual ``tolerance``).

    The refinement for the non-symmetric part (or a mechanism shift) stops at the same
    relative residual ``tolerance`` of the full non-symmetric system (each step solves just
    accurately enough, ReducedSolver._step_tolerance), and accepts 10 × that on stagnation."""
    solver = ReducedSolver(reduction, kr, factor, symmetric, tolerance=max(1e-12, tolerance))
    solver.accept = max(ACCEPT, 10 * tolerance)
    return solver

#: Relative shift on rotational unknowns used to factorize matrices with rolling mechanisms.
MECHANISM_SHIFT = 1e-8


def _rotation_weight(reduction: Reduction, packing: Packing) -> np.ndarray:
    """Weight (nred,) of the rotational part of each reduced unknown (1 for a pure rotation)."""
    p = reduction.dofs_per_particle
    ndof = reduction.Q.shape[0]
    dof = np.arange(ndof)
    m = np.where(dof % p >= 3, packing.radii[dof // p] ** 2, 0.0)
    return np.asarray(reduction.Q.multiply(reduction.Q).T @ m).ravel()


def _located(exc, reduction: Reduction):
    grains = []
    col = _column_from_message(str(exc))
    if col is not None and col < reduction.size:
        grains = [int(reduction.particle_of_column()[col])]
    hint = (
        "the packing has a floppy mode or an unstable equilibrium beyond rattlers and global "
        "translations; run `quasistatic stability` to find it"
    )
    where = f" (grain {grains[0]})" if grains else ""
    return type(exc)(f"{exc}{where}; {hint}", grains)


def _column_from_message(message: str):
    import re

    m = re.search(r"column (\d+)", message)
    return int(m.group(1)) if m else None
