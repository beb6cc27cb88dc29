"""LAMMPS binary restart files → :class:`quasistatic.Packing`, converted by LAMMPS itself.

A restart file is LAMMPS's binary dump of its whole state, in a layout that changes with
its version: only LAMMPS reads it reliably.  ``read`` runs ``lmp -r2data RESTART DATA``
(the program ``lmp`` on PATH) in a temporary folder, then reads the data file LAMMPS wrote
with :func:`loaders.lammps_data.read` (``atom_style sphere``).  Without ``lmp`` the error
says what to install, or how to convert the file by hand.

Detection: LAMMPS writes first the length of its magic string (a C int), then the string
``"LammpS RestartT"`` itself (``MAGIC_STRING`` of LAMMPS's ``lmprestart.h``);
:func:`sniff_bytes` looks for it in the first 32 bytes (either byte order of the int), the
suffix ``.restart`` is the fallback.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from dataclasses import replace
from pathlib import Path

from quasistatic.errors import FileFormatError, MissingDependencyError
from quasistatic.packing import Packing

from . import lammps_data

MAGIC = b"LammpS RestartT"
#: The LAMMPS executable the conversion runs.
PROGRAM = "lmp"


def read(path, *, units=None, law=None, density=None) -> Packing:
    """Packing of a LAMMPS binary restart file, through ``lmp -r2data`` (see the module docstring).

    ``units``: LAMMPS unit style, for LAMMPS versions whose data files do not state it in
    their title (``units = ...``); default si.
    """
    path = Path(path)
    if not path.is_file():
        raise FileFormatError(f"{path}: no such file")
    lmp = shutil.which(PROGRAM)
    if lmp is None:
        raise MissingDependencyError(
            f"{path}: a LAMMPS binary restart file, which only LAMMPS reads: reading it needs the program "
            f"'{PROGRAM}' on PATH (install LAMMPS, e.g. conda install -c conda-forge lammps, or apt install "
            f"lammps), or convert it where LAMMPS is: {PROGRAM} -r2data {path.name} {path.stem}.data, and read "
            "the data file")
    with tempfile.TemporaryDirectory(prefix="quasistatic-restart-") as tmp:
        data = Path(tmp) / "restart.data"
        # -r2data takes the rest of the command line: it comes last; the log goes nowhere
        cmd = [lmp, "-log", "none", "-r2data", str(path.resolve()), str(data)]
        try:
            run = subprocess.run(cmd, cwd=tmp, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                                 errors="replace")
        except OSError as exc:
            raise FileFormatError(f"{path}: could not run {lmp} ({exc})") from None
        if run.returncode != 0 or not data.is_file():
            said = [ln.strip() for ln in (run.stdout + run.stderr).splitlines() if "ERROR" in ln]
            raise FileFormatError(f"{path}: '{PROGRAM} -r2data' failed (exit status {run.returncode})"
                                  + (f": {said[0]}" if said else ""))
        try:
            packing = lammps_data.read(data, units=units, law=law, density=density)
        except FileFormatError as exc:
            raise FileFormatError(f"{path}: the data file LAMMPS converted it to is not readable: {exc}") from None
    src = dict(packing.metadata["source"])
    src.update(file=str(path), format="lammps_restart", converted_by=f"{PROGRAM} -r2data")
    return replace(packing, metadata={**packing.metadata, "source": src})


def sniff_bytes(head: bytes) -> bool:
    return MAGIC in head[:32]
