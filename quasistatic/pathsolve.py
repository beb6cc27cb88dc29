"""Moduli along a compression path, reusing work from one state to the next.

The states of a path (quasistatic.md.compress_isotropic, an HDF5 series) differ in their
contacts, rattlers, two-contact grains and pinned grain, so their reduced systems differ
in size and pattern.  All of them live in one space, though: the scaled DOFs (u, Rθ) of
every grain (p = 6 per grain, 3 without friction), in which each reduction has orthonormal
columns Q_s (= diag(1, R) Q).  A state's reduced matrix K (symmetric part) is embedded as the
padded matrix

    A = Q_s K Q_sᵀ + c (I − Q_s Q_sᵀ),   c = mean diagonal of K,

whose inverse is exact on the reduced space: K⁻¹ = Q_sᵀ A⁻¹ Q_s.  A :class:`PathSolver`,
handed to ``elastic_tensor(..., solver=path_solver)`` for each state in turn, reuses

* ``reuse="hierarchy"`` (method "cg", what method="auto" uses above
  quasistatic.reduction.AMG_ABOVE unknowns): the aggregation and prolongations of the
  multigrid hierarchy of a reference state, its finest prolongation carried over to the new
  unknowns through the common space (P' = Q_s'ᵀ Q_s P); Galerkin operators and smoothers
  follow each state (quasistatic.linalg.rebuild), pyamg's setup is skipped; and the previous
  state's solution, restricted likewise, as CG's starting guess;
* ``reuse="factor"`` (method "cholmod"): the CHOLMOD factor of the padded matrix of a
  reference state as the preconditioner of CG on the next states (M = Q_sᵀ A_ref⁻¹ Q_s),
  with the previous solution as starting guess;
* ``reuse="symbolic"`` (method "cholmod"): every state factorized exactly, with CHOLMOD's
  symbolic analysis done once for the pattern of the grain pairs within a gap of
  SYMBOLIC_MARGIN × (R_i + R_j) — pairs that touch later in the compression included — and
  again only when a state has a contact outside it.

A reused factor that costs more CPU time than the last fresh one (or whose CG exceeds the
iterations such a cost allows) makes the next state (or this one) fresh again; a rebuilt
hierarchy is refreshed when its extra CG iterations (over the last fresh state's) cost more
CPU time than its cheaper setup saved.  "hierarchy" and "factor" give the moduli to the iterative tolerance (B
and G to better than 1e-6 relative at the default, quasistatic.reduction.ITERATIVE_TOLERANCE);
"symbolic" and fresh "factor" states are exact.  Measured savings:
benchmarks/results/solvers.md (section on compression paths).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from .errors import IndefiniteStiffnessError, InputError, SingularStiffnessError, StiffnessError
from .linalg import Factor, Symbolic, amg_available, cholmod_available, factorize, multigrid, pcg, rebuild
from .reduction import (
    ITERATIVE_TOLERANCE,
    MECHANISM_SHIFT,
    ReducedSolver,
    Reduction,
    is_symmetric,
    iterative_solver,
    near_null_space,
)

REUSE = ("hierarchy", "factor", "symbolic")
#: Gap (fraction of R_i + R_j) within which grain pairs enter the analyzed pattern of
#: reuse="symbolic": on the benchmark path (10 kPa → 1 MPa, state D, N = 1000) the pairs of
#: the first state within 0.5 % cover every contact of the ten later states but two.
SYMBOLIC_MARGIN = 0.005
#: CG iterations allowed to a reused factor before its cost per iteration is known.
FIRST_BUDGET = 10


def slot_basis(reduction: Reduction, radii: np.ndarray) -> sp.csr_matrix:
    """Q_s (ndof, nred): the reduction in the scaled DOFs (u, Rθ) of every grain; orthonormal columns."""
    p = reduction.dofs_per_particle
    scale = np.ones(reduction.Q.shape[0])
    if p == 6:
        dof = np.arange(scale.size)
        rot = dof % 6 >= 3
        scale[rot] = np.asarray(radii, dtype=float)[dof[rot] // 6]
    return (sp.diags(scale) @ reduction.Q).tocsr()


def padded_matrix(qs: sp.csr_matrix, ks, shift: float | None = None) -> sp.csc_matrix:
    """A = Q_s K Q_sᵀ + c (I − Q_s Q_sᵀ) (ndof, ndof), c = ``shift`` or the mean diagonal of K."""
    c = float(np.mean(ks.diagonal())) if shift is None else float(shift)
    qst = qs.T.tocsr()
    a = qs @ sp.csr_matrix(ks) @ qst
    comp = sp.identity(qs.shape[0], format="csr") - qs @ qst  # projector on the removed directions
    comp.data[np.abs(comp.data) < 1e-14] = 0.0  # 1 − (1/R)·R rounding on the kept ones
    comp.eliminate_zeros()
    return (a + c * comp).tocsc()


class _Projected:
    """M r = Q_sᵀ (op (Q_s r)): an operator of the padded space restricted to one state's unknowns."""

    def __init__(self, qs: sp.csr_matrix, op):
        self.qs, self.qst, self.op = qs, qs.T.tocsr(), op

    def __matmul__(self, r):
        return self.qst @ self.op(self.qs @ r)


def _rotation_slots(n_dof: int, p: int) -> np.ndarray:
    return (np.arange(n_dof) % p >= 3).astype(float) if p == 6 else np.zeros(n_dof)


class PathSolver:
    """Solver for a sequence of nearby states, reusing a factorization (module docstring).

    ``solver = PathSolver()``; then for each state in path order
    ``elastic_tensor(packing, solver=solver)``.  method: "cg" (multigrid, the default) or
    "cholmod"; reuse: one of REUSE (default "hierarchy" with "cg", "factor" with "cholmod");
    tolerance: relative residual of the CG solves.  ``history`` records, per state, how it
    was solved ("fresh", "reuse", or with "symbolic": "analyzed"/"refactorized"), the CG
    iterations and the CPU seconds of setup and solves.
    """

    def __init__(self, method: str = "cg", reuse: str | None = None, *, tolerance: float = ITERATIVE_TOLERANCE,
                 ordering: str = "default", margin: float = SYMBOLIC_MARGIN, warm_start: bool = True):
        if method == "auto":
            method = "cg"
        if method not in ("cholmod", "cg"):
            raise InputError(f"PathSolver method must be 'cg' or 'cholmod', got {method!r}")
        reuse = reuse or ("factor" if method == "cholmod" else "hierarchy")
        if reuse not in REUSE:
            raise InputError(f"reuse must be one of {REUSE}, got {reuse!r}")
        if (method == "cg") != (reuse == "hierarchy"):
            raise InputError(f"reuse={reuse!r} does not go with method={method!r}: 'hierarchy' reuses a multigrid "
                             "hierarchy (method='cg'), 'factor' and 'symbolic' CHOLMOD factors (method='cholmod')")
        if method == "cholmod" and not cholmod_available():
            raise InputError("PathSolver(method='cholmod') needs scikit-sparse (CHOLMOD); use method='cg'")
        if method == "cg" and not amg_available():
            raise InputError("PathSolver(method='cg') needs pyamg for its multigrid hierarchy (pip install pyamg)")
        self.method, self.reuse, self.tolerance = method, reuse, float(tolerance)
        self.ordering, self.margin, self.warm_start = ordering, float(margin), bool(warm_start)
        self.history: list[dict] = []
        self._ref = None  # the reference: a CHOLMOD Factor of a padded matrix, or (Multigrid, Q_s P)
        self._symbolic = None
        self._previous = None  # last solution of the strain right-hand sides, padded space (ndof, k)

    # -- bookkeeping ---------------------------------------------------------------------
    def _record(self, kind: str, **extra) -> dict:
        rec = {"state": len(self.history), "kind": kind, "setup_cpu_s": 0.0, "solve_cpu_s": 0.0, "iterations": [],
               **extra}
        self.history.append(rec)
        return rec

    def _last_fresh(self) -> dict | None:
        return next((r for r in reversed(self.history) if r["kind"] == "fresh"), None)

    def _refresh_due(self, n_dof: int) -> bool:
        fresh = self._last_fresh()
        if self._ref is None or fresh is None or fresh["n_dof"] != n_dof:
            return True
        last = self.history[-1]
        # after n reuses in a row that gave up, try again only after 2^(n-1) fresh states
        gave_up = 0
        for r in reversed([r for r in self.history if r["kind"] == "reuse"]):
            if not r.get("failed"):
                break
            gave_up += 1
        if gave_up and self.history[-(2 ** (gave_up - 1)):] and any(
                r["kind"] == "reuse" for r in self.history[-(2 ** (gave_up - 1)):]):
            return True
        if last["kind"] != "reuse":
            return False
        if self.method == "cg":
            # the rebuilt hierarchy follows the matrix, only its aggregates age: refresh when the
            # iterations it took beyond those of the last fresh state cost more than its cheaper
            # setup saved
            its = sum(last["iterations"])
            extra = (its - sum(fresh["iterations"])) * last["solve_cpu_s"] / max(its, 1)
            return extra > fresh["setup_cpu_s"] - last["setup_cpu_s"]
        # a reused factor: only while a reused state costs less CPU time than the last fresh one did
        return last["setup_cpu_s"] + last["solve_cpu_s"] >= fresh["setup_cpu_s"] + fresh["solve_cpu_s"]

    def _budget(self) -> int:
        """CG iterations a reused state may take: those that cost what the last fresh state did."""
        fresh = self._last_fresh()
        reused = [r for r in self.history[:-1] if r["kind"] == "reuse" and sum(r["iterations"])]
        if not reused:
            return FIRST_BUDGET
        r = reused[-1]
        per_iteration = r["solve_cpu_s"] / sum(r["iterations"])
        return int(np.clip((fresh["setup_cpu_s"] + fresh["solve_cpu_s"]) / per_iteration, 5, 1000))

    # -- the factory called by elastic_tensor ---------------------------------------------
    def __call__(self, system, reduction: Reduction, packing=None) -> ReducedSolver:
        """A ReducedSolver for this state (the signature of quasistatic.reduction.reduced_solver)."""
        if packing is None:
            raise InputError("PathSolver needs the packing (its radii scale the rotations)")
        t0 = time.process_time()
        q = reduction.Q
        kr = (q.T @ system.K @ q).tocsr()
        symmetric = is_symmetric(kr)
        ks = kr if symmetric else (0.5 * (kr + kr.T)).tocsr()
        qs = slot_basis(reduction, packing.radii)
        p = reduction.dofs_per_particle
        if self.reuse == "symbolic":
            solver, rec = self._symbolic_state(reduction, kr, ks, qs, symmetric, packing)
        elif self._refresh_due(qs.shape[0]):
            solver, rec = self._fresh_state(reduction, kr, ks, qs, symmetric, p)
        else:
            solver, rec = self._reused_state(reduction, kr, ks, qs, symmetric, p)
        rec["setup_cpu_s"] = time.process_time() - t0
        rec["n_dof"] = qs.shape[0]
        return solver

    def _timed(self, rec: dict, solve):
        def run(b, tol=None):
            t = time.process_time()
            try:
                return solve(b, tol)
            finally:
                rec["solve_cpu_s"] += time.process_time() - t
        return run

    def _factor(self, a: sp.csc_matrix, p: int, mean: float, symbolic: Symbolic | None = None):
        """CHOLMOD factor of a padded matrix; a rolling mechanism gets the shift of reduced_solver."""
        fact = symbolic.factorize if symbolic is not None else (
            lambda m: factorize(m, method="cholmod", ordering=self.ordering))
        try:
            return fact(a), 0.0
        except (IndefiniteStiffnessError, SingularStiffnessError):
            rot = _rotation_slots(a.shape[0], p)
            if not rot.any():
                raise
            shift = MECHANISM_SHIFT * mean
            return fact((a + sp.diags(shift * rot)).tocsc()), shift

    def _exact(self, reduction, kr, ks, qs, symmetric, rec, f, shift, label) -> ReducedSolver:
        proj = _Projected(qs, f.solve)

        def solve(b, tol):
            x = proj @ b
            if rec["calls"] == 0:
                self._store(qs, x)
            rec["calls"] += 1
            return x

        rec["calls"] = 0
        factor = Factor(ks.shape[0], "cholmod", label, f.nnz_factor, self._timed(rec, solve))
        solver = ReducedSolver(reduction, kr, factor, symmetric and shift == 0.0)
        solver.shift = shift
        return solver

    def _store(self, qs, y) -> None:
        if y.ndim == 2:
            self._previous = qs @ y

    def _fresh_state(self, reduction, kr, ks, qs, symmetric, p):
        if self.method == "cholmod":
            a = padded_matrix(qs, ks)
            f, shift = self._factor(a, p, float(np.mean(ks.diagonal())))
            self._ref = f
            rec = self._record("fresh", shift=shift)
            return self._exact(reduction, kr, ks, qs, symmetric, rec, f, shift, f"{self.ordering} (padded)"), rec
        # the hierarchy of this state's own reduced matrix (what reduced_solver builds), its
        # finest prolongation kept in the padded space for the next states
        mg = multigrid(ks, near_null_space(reduction), reduction.particle_of_column())
        self._ref = (mg, (qs @ mg.levels[0].p).tocsr()) if mg.levels else (mg, None)
        rec = self._record("fresh", levels=mg.sizes)
        return self._cg(reduction, kr, ks, qs, symmetric, rec, mg, "amg", None), rec

    def _reused_state(self, reduction, kr, ks, qs, symmetric, p):
        fresh = self._last_fresh()
        rec = self._record("reuse", reference=fresh["state"])
        if self.method == "cholmod":
            m = _Projected(qs, self._ref.solve)
            label, budget = f"reused factor of state {fresh['state']}", self._budget()
        else:
            mg, p_slots = self._ref
            # the reference's finest prolongation restricted to this state's unknowns (a grain that
            # was a rattler there has no coarse representation: the smoother takes care of it)
            p0 = None if p_slots is None else (qs.T @ p_slots).tocsr()
            m = rebuild(mg, ks, prolongation=p0, groups=reduction.particle_of_column()) if p0 is not None else \
                multigrid(ks, near_null_space(reduction), reduction.particle_of_column())
            label, budget = f"amg on the aggregates of state {fresh['state']}", None
        return self._cg(reduction, kr, ks, qs, symmetric, rec, m, label, budget), rec

    def _cg(self, reduction, kr, ks, qs, symmetric, rec, m, label, budget) -> ReducedSolver:
        """CG on this state's ks with the preconditioner ``m`` (m @ r, r (nred, k)); ``budget``:
        iterations after which the state is factorized afresh instead (method cholmod)."""
        rec["calls"] = 0
        state = {"a": ks, "exact": None}

        def run(b2, tol, x0):
            try:
                return pcg(state["a"], b2, m, tol, budget or 20000, x0=x0)
            except IndefiniteStiffnessError:
                # a rolling mechanism: shift the rotations as reduced_solver does (refined against kr)
                rot = np.asarray(qs.multiply(qs).T @ _rotation_slots(qs.shape[0], reduction.dofs_per_particle)).ravel()
                if factor.shift or not rot.any():
                    raise
                factor.shift = MECHANISM_SHIFT * float(np.mean(ks.diagonal()))
                state["a"] = (ks + sp.diags(factor.shift * rot)).tocsr()
                return pcg(state["a"], b2, m, tol, budget or 20000, x0=x0)

        def solve(b, tol):
            b2 = np.asarray(b, dtype=float).reshape(b.shape[0], -1)
            if state["exact"] is not None:
                return state["exact"](b2).reshape(b.shape)
            first = rec["calls"] == 0
            rec["calls"] += 1
            x0 = None
            if first and self.warm_start and self._previous is not None and self._previous.shape[1] == b2.shape[1]:
                x0 = qs.T @ self._previous  # last state's relaxation, restricted to this one's unknowns
            try:
                x, its = run(b2, factor.tolerance if tol is None else tol, x0)
            except StiffnessError as exc:
                if budget is None or isinstance(exc, IndefiniteStiffnessError):
                    raise
                # over budget: the reference is too far from this state, factorize it after all
                rec["failed"] = True
                f, shift = self._factor(padded_matrix(qs, ks), reduction.dofs_per_particle,
                                        float(np.mean(ks.diagonal())))
                factor.shift = max(factor.shift, shift)
                proj = _Projected(qs, f.solve)
                state["exact"] = proj.__matmul__
                x, its = proj @ b2, 0
            rec["iterations"].append(its)
            if first:
                self._store(qs, x)
            return x.reshape(b.shape)

        factor = Factor(ks.shape[0], "cg", label, 0, self._timed(rec, solve))
        factor.tolerance = self.tolerance
        factor.stats = rec
        factor.shift = 0.0
        return iterative_solver(reduction, kr, factor, symmetric, self.tolerance)

    # -- exact factorizations with one symbolic analysis --------------------------------
    def _pattern(self, packing, p: int) -> sp.csc_matrix:
        """Block pattern (ndof, ndof) of the grain pairs within the margin, and of every grain itself."""
        from .contacts import find_contacts

        inflated = replace(packing.with_forces(None), radii=packing.radii * (1.0 + self.margin))
        c = find_contacts(inflated, use_carried_forces=False)
        n = packing.n
        g = sp.coo_matrix((np.ones(len(c) * 2 + n), (np.r_[c.i, c.j, np.arange(n)], np.r_[c.j, c.i, np.arange(n)])),
                          shape=(n, n)).tocsr()
        g.data[:] = 1.0
        return sp.kron(g, np.ones((p, p)), format="csc")

    def _symbolic_state(self, reduction, kr, ks, qs, symmetric, packing):
        p = reduction.dofs_per_particle
        a = padded_matrix(qs, ks)
        analyzed = self._symbolic is None or not self._symbolic.contains(a)
        if analyzed:
            pattern = self._pattern(packing, p) + abs(a)
            if self._symbolic is not None and self._symbolic.n == a.shape[0]:
                # the union: a later state may come back to an old contact
                pattern = pattern + sp.csc_matrix((np.ones(self._symbolic.nnz), self._symbolic.indices,
                                                   self._symbolic.indptr), shape=a.shape)
            self._symbolic = Symbolic(pattern, self.ordering)
        f, shift = self._factor(a, p, float(np.mean(ks.diagonal())), self._symbolic)
        rec = self._record("analyzed" if analyzed else "refactorized", shift=shift, pattern_nnz=self._symbolic.nnz)
        label = f"{self.ordering} (padded, symbolic {'new' if analyzed else 'reused'})"
        return self._exact(reduction, kr, ks, qs, symmetric, rec, f, shift, label), rec
