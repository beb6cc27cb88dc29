"""The moduli solved by PETSc across MPI processes: ``mpirun -n K quasistatic moduli F.h5 --solver petsc``.

Every process reads the same packing and finds the same contacts, rattlers and reduction
x = Q y (arrays of size N, cheap next to the solve).  The grains are shared out in K slabs of
equal count along the first cell vector (neighbours mostly on the same process, so that the
matrix rows exchange little); each process assembles the stiffness of the contacts touching
its own grains only (:func:`quasistatic.assembly.assemble` with ``owned``), keeps its rows of
K_r = Qᵀ K Q and of the right-hand sides Qᵀ Ξ, and hands them to PETSc as one distributed
matrix.  PETSc solves K_r y = Qᵀ Ξ for the six unit strains by conjugate gradients — GMRES
when tangential prestress makes K_r non-symmetric — preconditioned by smoothed-aggregation
multigrid (GAMG) built on the symmetric part, with the rigid translations of the grains as
its near-null space (as quasistatic.linalg's multigrid).  The residual criterion is the one of
the single-process iterative solves: ‖r‖ ≤ tolerance × the size of each right-hand side's
contact contributions.  C = C_aff + D Q y / V is summed over the processes; every process
returns the same :class:`quasistatic.elasticity.ElasticResult`.

PETSc options may be given in the environment (``PETSC_OPTIONS="-ksp_monitor"``); they apply
after ours.  petsc4py and mpi4py come from ``make petsc`` (docs/scale.md).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .assembly import assemble
from .errors import ConvergenceError, InputError
from .reduction import near_null_space, reduce_dofs
from .solver_defaults import ITERATIVE_TOLERANCE, SYMMETRY_RTOL

#: GMRES (non-symmetric K_r) runs to this fraction of the requested residual (see the solve).
GMRES_TIGHTENING = 1e-2

__all__ = ["petsc_modules", "slab_owners", "LocalPart", "local_part", "elastic_tensor"]


def petsc_modules():
    """(PETSc, MPI.COMM_WORLD), initialised; MissingDependencyError naming ``make petsc`` if absent."""
    from .optional import require

    petsc4py = require("petsc4py")
    require("mpi4py")
    petsc4py.init([])  # PETSc reads its options from PETSC_OPTIONS, never from our argv
    from mpi4py import MPI
    from petsc4py import PETSc

    return PETSc, MPI.COMM_WORLD


def slab_owners(packing, ranks: int) -> np.ndarray:
    """(N,) int: the process of each grain, K slabs of equal count along the first cell vector."""
    s = packing.box.wrap(packing.positions)[:, 0]
    owner = np.empty(packing.n, dtype=np.int64)
    owner[np.argsort(s, kind="stable")] = np.arange(packing.n) * ranks // max(packing.n, 1)
    return owner


@dataclass(frozen=True)
class LocalPart:
    """One process's share of the reduced problem (:func:`local_part`).

    start, stop : its rows [start, stop) of the renumbered reduced unknowns.
    order : (nred,) the reduced unknowns of quasistatic.reduction in the renumbered order.
    rows : (stop − start, nred) CSR, its rows of K_r (N/m); rhs : (stop − start, 6) Qᵀ Ξ rows.
    stress_coupling : (6, stop − start) its columns of D Q.  near_null : (stop − start, 3).
    system : the StiffnessSystem of the contacts touching its grains (``owned``: C_aff, stress
    and asymmetry sums are its shares).  reduction : the (global) Reduction.
    """

    start: int
    stop: int
    order: np.ndarray
    rows: sp.csr_matrix
    rhs: np.ndarray
    stress_coupling: np.ndarray
    near_null: np.ndarray
    system: object
    reduction: object


def local_part(st, owner: np.ndarray, rank: int, ranks: int) -> LocalPart:
    """The rows of process ``rank`` (grains ``owner == rank``), from its own contacts only.

    ``st``: the StaticSystem (contacts, rattlers; nothing assembled); ``owner`` (N,) int in
    [0, ranks).
    Stacked over all ranks, ``rows`` is K_r with rows and columns renumbered by ``order``."""
    packing, back = st.packing, st.backbone_contacts
    own = owner == rank
    touching = own[back.i] | own[back.j]
    local = assemble(packing, back.subset(touching), law=st.law, prestress=st.prestress, sliding=st.sliding,
                     rattlers=st.rattlers, owned=own)
    red = reduce_dofs(packing, st.contacts, local, st.frictionless, rattlers=st.rattlers)
    # reduced unknowns renumbered process by process (PETSc owns contiguous rows)
    col_owner = owner[red.particle_of_column()]
    order = np.argsort(col_owner, kind="stable")
    counts = np.bincount(col_owner, minlength=ranks)
    lo, hi = int(counts[:rank].sum()), int(counts[: rank + 1].sum())
    q = red.Q.tocsc()[:, order]
    q_own = q[:, lo:hi]
    rows = (q_own.T @ local.K @ q).tocsr()  # (n_own, nred); rows of other grains' DOFs unused
    rows.sort_indices()
    return LocalPart(lo, hi, order, rows, np.asarray(q_own.T @ local.xi),
                     np.asarray((q_own.T @ local.stress_coupling.T).T), near_null_space(red)[order][lo:hi],
                     local, red)


def _orthonormal(comm, v: np.ndarray) -> np.ndarray:
    """The columns of the distributed (n_local, m) block ``v`` made orthonormal (Cholesky of the Gram matrix)."""
    from mpi4py import MPI

    gram = comm.allreduce(v.T @ v, op=MPI.SUM)
    return v @ np.linalg.inv(np.linalg.cholesky(gram)).T


def elastic_tensor(st, *, tolerance: float = ITERATIVE_TOLERANCE, max_iterations: int = 20000):
    """The ElasticResult of the StaticSystem ``st``, solved by PETSc on all processes of MPI_COMM_WORLD.

    Call it on every process with the same ``st`` (the same file read by each); only the
    contact arrays are shared, K and the solve are distributed.  ``tolerance``: relative
    residual of the six solves (as quasistatic.elasticity.elastic_tensor's iterative ones).
    """
    from .elasticity import elastic_result

    if not 0.0 < tolerance < 1.0:
        raise InputError(f"tolerance must lie in (0, 1), got {tolerance:g}")
    PETSc, comm = petsc_modules()  # names `make petsc` when petsc4py or mpi4py is missing
    from mpi4py import MPI
    rank, ranks = comm.Get_rank(), comm.Get_size()
    packing = st.packing
    if len(st.contacts) == 0:
        raise InputError("packing has no contacts: nothing carries stress (is it compressed? check the radii)")
    cpu0, t0 = time.process_time(), time.perf_counter()
    timings = {"contacts": st.timings_s["contacts"]}

    part = local_part(st, slab_owners(packing, ranks), rank, ranks)
    red, rows, rhs, d_own, local = part.reduction, part.rows, part.rhs, part.stress_coupling, part.system
    lo, hi = part.start, part.stop
    near = part.near_null
    asym_num, asym_den = comm.allreduce(np.array(local.asymmetry_sums), op=MPI.SUM)
    asymmetry = float(np.sqrt(asym_num / asym_den)) if asym_den else 0.0
    symmetric = asymmetry <= SYMMETRY_RTOL
    timings["assembly"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    n_own, nred = hi - lo, red.size
    idx = PETSc.IntType
    a = PETSc.Mat().createAIJ(size=((n_own, nred), (n_own, nred)), comm=PETSc.COMM_WORLD,
                              csr=(rows.indptr.astype(idx), rows.indices.astype(idx), rows.data))
    a.assemble()
    if symmetric:
        pmat = a
    else:  # multigrid on ½ (K_r + K_rᵀ), Krylov on K_r itself
        pmat = a.copy()
        transposed = a.transpose(PETSc.Mat())  # into a new matrix: without one, petsc4py transposes a in place
        # the patterns of K_r and K_rᵀ may differ by entries that cancelled exactly
        pmat.axpy(1.0, transposed, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
        pmat.scale(0.5)
        transposed.destroy()
    vectors = []
    for col in _orthonormal(comm, near).T:
        v = a.createVecRight()
        v.setArray(np.ascontiguousarray(col))
        vectors.append(v)
    pmat.setNearNullSpace(PETSc.NullSpace().create(vectors=vectors, comm=PETSc.COMM_WORLD))
    ksp = PETSc.KSP().create(comm=PETSc.COMM_WORLD)
    ksp.setOperators(a, pmat)
    ksp.setType("cg" if symmetric else "gmres")
    ksp.getPC().setType("gamg")
    if symmetric:
        ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
    else:
        ksp.setPCSide(PETSc.PC.Side.RIGHT)  # GMRES then measures the true residual
    ksp.setFromOptions()
    ksp.setUp()
    timings["factorization"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    # the size of each right-hand side's contact contributions: a contact across two slabs is
    # counted by both, so the sum over processes is at most √2 too large; dividing by √2 keeps
    # the criterion at least as strict as the single-process one
    scale = np.sqrt(comm.allreduce(local.xi_scale**2, op=MPI.SUM) / 2.0)
    scale = np.where(scale > 0, scale, 1.0)
    # CG minimises the energy norm of the error, on which C depends to second order; GMRES
    # minimises the residual, and C's error is then first order in it: two more digits give
    # GMRES the accuracy of CG at the same tolerance (tests/test_distributed.py)
    target = tolerance if symmetric else GMRES_TIGHTENING * tolerance
    b, y = a.createVecRight(), a.createVecRight()
    sol = np.zeros((n_own, 6))
    iterations, residuals = [], []
    for k in range(6):
        b.setArray(np.ascontiguousarray(rhs[:, k]))
        ksp.setTolerances(rtol=target, atol=target * float(scale[k]), max_it=max_iterations)
        y.set(0.0)
        ksp.solve(b, y)
        if ksp.getConvergedReason() <= 0:
            raise ConvergenceError(
                f"PETSc {ksp.getType()} with GAMG did not converge for strain {k + 1} of 6 "
                f"(reason {ksp.getConvergedReason()}, {ksp.getIterationNumber()} iterations, "
                f"residual {ksp.getResidualNorm() / scale[k]:.1e} of the right-hand side's scale)")
        sol[:, k] = y.getArray()
        iterations.append(int(ksp.getIterationNumber()))
        residuals.append(float(ksp.getResidualNorm() / scale[k]))
    c_na = comm.allreduce(d_own @ sol, op=MPI.SUM) / local.volume
    c_aff = comm.allreduce(local.affine, op=MPI.SUM)
    timings["solve"] = time.perf_counter() - t0
    cpu_all = comm.allreduce(time.process_time() - cpu0, op=MPI.SUM)
    timings = {k: comm.allreduce(v, op=MPI.MAX) for k, v in timings.items()}  # the slowest process's

    info = {
        "method": f"petsc-{ksp.getType()}-gamg", "ordering": "-",
        "nnz_factor": int(comm.allreduce(rows.nnz, op=MPI.SUM)),
        "n_dof": int(local.ndof), "n_reduced": int(nred), "refinement_iterations": 0,
        "mechanism_shift": 0.0, "relative_residual": max(residuals), "iterations": iterations,
        "pinned_grain": red.pinned, "two_contact_spins_removed": int(red.spin_modes.size),
        "rotations": local.dofs_per_particle == 6, "sliding": st.sliding, "timings_s": timings,
        "ranks": ranks, "cpu_s_all_ranks": cpu_all, "petsc": ".".join(map(str, PETSc.Sys.getVersion())),
    }
    for m in (ksp, pmat, a):
        m.destroy()
    return elastic_result(st, c_aff, c_na, asymmetry if st.prestress else 0.0, info)
