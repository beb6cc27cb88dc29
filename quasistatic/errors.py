"""Exceptions raised by quasistatic.

Every error the library raises on purpose derives from :class:`QuasistaticError`, so a
caller (and the CLI, which turns them into a one-line message and exit code 2) can tell
a bad input or an ill-posed problem from a bug.
"""

from __future__ import annotations


class QuasistaticError(Exception):
    """Base class of all errors raised on purpose by quasistatic."""


class InputError(QuasistaticError, ValueError):
    """Invalid input data: wrong shape, NaN, negative radius, inconsistent box..."""


class FileFormatError(QuasistaticError, ValueError):
    """A file that cannot be read: truncated, foreign, corrupt or of a newer schema.

    The message names the file (and the line or dataset where known).
    """


class StiffnessError(QuasistaticError, ArithmeticError):
    """The reduced stiffness matrix cannot be factorized as expected."""


class SingularStiffnessError(StiffnessError):
    """The reduced stiffness matrix is singular: a floppy mode remains.

    Attributes
    ----------
    particles : list of int
        Grains involved in the failed pivot, when known.
    """

    def __init__(self, message: str, particles=()):
        super().__init__(message)
        self.particles = list(particles)


class IndefiniteStiffnessError(StiffnessError):
    """The reduced stiffness matrix has a negative direction: the equilibrium is unstable."""

    def __init__(self, message: str, particles=()):
        super().__init__(message)
        self.particles = list(particles)


class EquilibriumError(QuasistaticError):
    """The packing is too far from mechanical equilibrium for the requested analysis."""


class ConvergenceError(QuasistaticError):
    """An iterative procedure (MD equilibration, iterative solve) did not converge."""


class LawValidityError(InputError):
    """A state beyond the validity range of the contact law: overlaps h/(R_i+R_j) above
    quasistatic.contacts.MAX_RELATIVE_OVERLAP (an MD run asked for a pressure or strain the
    law cannot describe).

    Attributes: ``overlap`` (the largest relative overlap), ``pressure`` (Pa, measured),
    ``target`` (Pa, asked for), ``strain`` (axial strain of a triaxial test, or None).
    """

    def __init__(self, message: str, *, overlap: float = float("nan"), pressure: float = float("nan"),
                 target: float = float("nan"), strain=None):
        super().__init__(message)
        self.overlap, self.pressure, self.target, self.strain = overlap, pressure, target, strain


class ResourceError(QuasistaticError, MemoryError):
    """A computation would need more memory than the machine has: refused before allocating.

    Attributes: ``needed`` and ``available`` (bytes; ``available`` None when unknown).
    """

    def __init__(self, message: str, *, needed: int = 0, available: int | None = None):
        super().__init__(message)
        self.needed, self.available = int(needed), available


class OutputError(QuasistaticError, OSError):
    """An output cannot be written: disk full, file-size limit, or another run holds its lock.

    The message names the file; the previous file of that name, if any, is left intact.
    """


class ClusterError(QuasistaticError, RuntimeError):
    """A Dask cluster that cannot do the work: no scheduler answers at the address given, the
    scheduler was lost mid-run, or a task killed its worker each time it ran.  The message
    names the address or the task; the files written so far are kept (a rerun resumes)."""


class MissingDependencyError(QuasistaticError, ImportError):
    """An optional dependency is not installed; the message names the pip extra that brings it."""


class FileWarning(UserWarning):
    """A note about the files of a run that the user should see: a stale temporary file of
    a killed writer removed.  The CLI shows it as one line."""


class LammpsError(QuasistaticError):
    """A LAMMPS run of the LAMMPS engine failed: it could not start, exited non-zero, hit its
    step cap or wrote no final state.  The message quotes the last lines of its log.

    Attributes: ``reason`` ("start", "exit", "step_cap", "incomplete", "output") and
    ``log_tail`` (those lines).
    """

    def __init__(self, message: str, *, reason: str = "exit", log_tail: str = ""):
        super().__init__(message)
        self.reason, self.log_tail = reason, log_tail
