"""Optional dependencies: imported where they are used, with a clear error when absent.

The core (numpy, scipy, h5py) computes moduli, stability and texture; the MD engine needs
numba (extra ``md``), pictures matplotlib (``plots``), the contact network networkx
(``network``), multigrid CG pyamg (``amg``, else block Jacobi), the fast direct solver
scikit-sparse (``cholmod``, else SuperLU).  ``pip install 'quasistatic[all]'`` (what the
README's set-up does) brings everything.
"""

from __future__ import annotations

import importlib

from .errors import MissingDependencyError

#: module → (pip extra, what needs it); an extra that is a make target (PETSc: built from
#: source, no wheel) is written "make <target>"
EXTRAS = {
    "numba": ("md", "the MD engine (prepare, compress, triaxial, study, demo)"),
    "matplotlib": ("plots", "pictures"),
    "networkx": ("network", "the contact network"),
    "meshio": ("formats", "VTK output"),
    "gsd": ("formats", "HOOMD-blue GSD files"),
    "tqdm": ("progress", "progress bars"),
    "dask": ("distributed", "studies and reports on a Dask cluster (--workers, --scheduler)"),
    "distributed": ("distributed", "studies and reports on a Dask cluster (--workers, --scheduler)"),
    "petsc4py": ("make petsc", "the distributed PETSc solver (--solver petsc)"),
    "mpi4py": ("make petsc", "the distributed PETSc solver (--solver petsc)"),
}


def require(module: str):
    """Import ``module``; MissingDependencyError naming the pip extra if it is not installed."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        extra, what = EXTRAS.get(module.split(".")[0], ("all", "this feature"))
        how = extra if extra.startswith("make ") else f"pip install 'quasistatic[{extra}]'"
        raise MissingDependencyError(
            f"{what} needs the package {module.split('.')[0]} ({exc}); install it with: {how}") from None
