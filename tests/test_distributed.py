"""The distributed moduli (quasistatic.distributed): each process's rows, from its own contacts
only, stack to the single-process reduced problem; PETSc under mpirun gives the same C.

The stacking tests need no PETSc: they run every rank's share in one process.  Exact
identities (the same sums in another order), so the bound is rounding: 1e-12 of the largest
entry.  The PETSc runs (slow, they need ``make petsc``) compare C with the direct solution to
1e-6 of max |C|: the iterative solves stop at a relative residual of 1e-8, which bounds the
error of C by ~1e-8 × the condition of the non-affine relaxation (≲ 1e2 on these packings)."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from builders import add_rattlers

from quasistatic.distributed import local_part, slab_owners
from quasistatic.elasticity import elastic_tensor
from quasistatic.static import static_system


@pytest.fixture(scope="module")
def d_state():
    """A frictional MD state (tangential prestress: K non-symmetric) with rattler contacts added."""
    from quasistatic.md import prepare_state

    base = prepare_state("D", n=60, pressure=1e6, seed=3, progress=False)
    h = float(static_system(base).contacts.overlap.mean())
    return add_rattlers(base, singles=2, chains=1, overlap=h, rng=3)[0]


@pytest.mark.parametrize("ranks", [1, 2, 3])
def test_rows_of_each_process_stack_to_the_reduced_problem(d_state, ranks):
    st = static_system(d_state)
    owner = slab_owners(d_state, ranks)
    assert np.array_equal(np.bincount(owner, minlength=ranks), np.bincount(np.arange(d_state.n) * ranks // d_state.n))
    parts = [local_part(st, owner, r, ranks) for r in range(ranks)]
    order = parts[0].order
    assert all(np.array_equal(p.order, order) for p in parts)
    assert [p.start for p in parts] == [0, *[p.stop for p in parts[:-1]]] and parts[-1].stop == st.reduction.size
    import scipy.sparse as sp

    kr = st.reduced_matrix[order][:, order].toarray()
    stacked = sp.vstack([p.rows for p in parts]).toarray()
    scale = np.abs(kr).max()
    assert np.abs(stacked - kr).max() <= 1e-12 * scale
    q = st.reduction.Q
    rhs = np.asarray(q.T @ st.stiffness.xi)[order]
    assert np.abs(np.vstack([p.rhs for p in parts]) - rhs).max() <= 1e-12 * np.abs(rhs).max()
    dq = np.asarray((q.T @ st.stiffness.stress_coupling.T).T)[:, order]
    assert np.abs(np.hstack([p.stress_coupling for p in parts]) - dq).max() <= 1e-12 * np.abs(dq).max()
    aff = sum(p.system.affine for p in parts)
    assert np.abs(aff - st.stiffness.affine).max() <= 1e-12 * np.abs(aff).max()
    num, den = np.sum([p.system.asymmetry_sums for p in parts], axis=0)
    assert st.stiffness.asymmetry() > 1e-9  # the non-symmetric case is the one tested
    assert np.sqrt(num / den) == pytest.approx(st.stiffness.asymmetry(), rel=1e-10)
    # solving the stacked problem gives the single-process tensor
    y = np.linalg.solve(stacked, np.vstack([p.rhs for p in parts]))
    c = aff + np.hstack([p.stress_coupling for p in parts]) @ y / d_state.box.volume
    ref = elastic_tensor(st, method="splu").voigt
    assert np.abs(c - ref).max() <= 1e-9 * np.abs(ref).max()


def _petsc_ready() -> str | None:
    try:
        import mpi4py  # noqa: F401
        import petsc4py  # noqa: F401
    except ImportError:
        return "petsc4py and mpi4py are not installed (make petsc builds them; not part of the default set-up)"
    if shutil.which("mpirun") is None:
        return "mpirun not found (openmpi-bin)"
    return None


@pytest.fixture(scope="module")
def d_file(tmp_path_factory):
    from quasistatic.io import save
    from quasistatic.md import prepare_state

    pk = prepare_state("D", n=400, pressure=1e4, seed=5, progress=False)
    f = tmp_path_factory.mktemp("petsc") / "d.h5"
    save(f, pk)
    return pk, f


@pytest.mark.slow
@pytest.mark.skipif(_petsc_ready() is not None, reason=str(_petsc_ready()))
@pytest.mark.parametrize("ranks", [1, 2])
def test_petsc_under_mpirun_equals_cholmod(d_file, ranks):
    """``mpirun -n K quasistatic moduli F --solver petsc --json`` on a D state near jamming
    (10 kPa; tangential prestress, so GMRES) at the default residual 1e-8: C within 1e-6 of
    max |C| of CHOLMOD, B and G within 1e-6 (the error of C is ≲ residual × the condition of
    the relaxation, ~1e2 here: the single-process CG lands 8e-8 off on this packing)."""
    pk, f = d_file
    ref = elastic_tensor(pk, method="cholmod")
    mpirun = ["mpirun", "-n", str(ranks)] + (["--allow-run-as-root"] if os.geteuid() == 0 else []) + ["--oversubscribe"]
    r = subprocess.run([*mpirun, sys.executable, "-m", "quasistatic", "moduli", str(f), "--solver", "petsc", "--json"],
                       capture_output=True, text=True, timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["solver"]["ranks"] == ranks and out["solver"]["method"] == "petsc-gmres-gamg"
    c = np.array(out["voigt"])
    assert np.abs(c - ref.voigt).max() <= 1e-6 * np.abs(ref.voigt).max()
    assert out["shear_modulus"] == pytest.approx(ref.shear_modulus, rel=1e-6)
    assert out["bulk_modulus"] == pytest.approx(ref.bulk_modulus, rel=1e-6)
