"""External file formats → :class:`quasistatic.Packing`, and back.

``read(path, format=None, **options)`` reads any format of :data:`FORMATS` (detected from
the content, then the suffix, when ``format`` is None); ``forces=`` attaches the contact
forces of a companion file (a LAMMPS local dump or a YADE interactions export).
HOOMD-blue GSD files are read through the ``gsd`` package, LAMMPS binary restarts through
LAMMPS (``lmp -r2data``).  ``write(path, packing, format=None, **options)`` writes LAMMPS data / dump, extended XYZ,
plain text or quasistatic HDF5.  Every reader converts to SI once and records what it
read in ``packing.metadata["source"]`` (file, format, units, frame, timestep, ids).

Errors: :class:`FileFormatError` naming the file and the line for a bad file,
:class:`InputError` for a bad option.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from quasistatic.errors import FileFormatError, InputError
from quasistatic.packing import ContactForces, Packing

from . import hoomd, lammps_data, lammps_dump, lammps_local, lammps_restart, plain, units, xyz, yade
from ._common import LoaderWarning, decode_head, read_bytes
from .units import UNIT_SYSTEMS, get_units


def _binary(head: str) -> bool:
    """The text sniffer of a binary format: never (its ``sniff_bytes`` looks at the bytes)."""
    return False


@dataclass(frozen=True)
class Format:
    """A file format: how to recognise, read and write it.

    ``read(path, **options) -> Packing`` for packing formats; ``read_forces(path, packing,
    **options) -> ContactForces`` for force files; ``write(path, packing, **options)`` or None.
    """

    name: str
    description: str
    suffixes: tuple
    sniff: Callable[[str], bool]
    read: Callable | None = None
    read_forces: Callable | None = None
    write: Callable | None = None
    #: for binary formats: ``sniff_bytes(first bytes) -> bool`` (``sniff`` sees text)
    sniff_bytes: Callable[[bytes], bool] | None = None

    @property
    def kind(self) -> str:
        return "forces" if self.read_forces else "packing"


FORMATS: dict[str, Format] = {f.name: f for f in (
    Format("lammps_dump", "LAMMPS dump custom (id type x y z radius ...)", (".dump", ".lammpstrj", ".atoms"),
           lammps_dump.sniff, lammps_dump.read, None, lammps_dump.write),
    Format("lammps_local", "LAMMPS/LIGGGHTS dump local of pair forces", (".local", ".pairs"),
           lammps_local.sniff, None, lammps_local.read_forces, None),
    Format("lammps_data", "LAMMPS data file, atom_style sphere", (".data", ".lmp"),
           lammps_data.sniff, lammps_data.read, None, lammps_data.write),
    Format("yade_interactions", "YADE interactions export (normal and shear forces)", (".inter",),
           yade.sniff_interactions, None, yade.read_forces, None),
    Format("yade", "YADE spheres export (textExt layout) with the periodic cell", (".yade",),
           yade.sniff, yade.read, None, None),
    Format("xyz", "extended XYZ with Lattice= (OVITO, ASE)", (".xyz", ".extxyz"),
           xyz.sniff, xyz.read, None, xyz.write),
    Format("plain", "text/CSV columns x y z r, cell in '# box ...' or box=", (".csv", ".txt", ".dat"),
           plain.sniff, plain.read, None, plain.write),
    Format("gsd", "HOOMD-blue GSD trajectory (gsd package)", (".gsd",),
           _binary, hoomd.read, None, None, hoomd.sniff_bytes),
    Format("lammps_restart", "LAMMPS binary restart file (converted by lmp -r2data)", (".restart",),
           _binary, lammps_restart.read, None, None, lammps_restart.sniff_bytes),
)}
_ALIASES = {"dump": "lammps_dump", "lammps": "lammps_dump", "data": "lammps_data", "local": "lammps_local",
            "extxyz": "xyz", "csv": "plain", "text": "plain", "txt": "plain"}
_HEAD_BYTES = 65536


def _lookup(name: str) -> Format:
    key = _ALIASES.get(str(name).lower(), str(name).lower())
    if key not in FORMATS:
        raise InputError(f"format {name!r} unknown; known: {', '.join(FORMATS)}")
    return FORMATS[key]


def _suffixes(path: Path) -> list[str]:
    sfx = [s.lower() for s in path.suffixes]
    if sfx and sfx[-1] == ".gz":
        sfx = sfx[:-1]
    return sfx[-1:] if sfx else []


def detect(path) -> str:
    """Name of the format of ``path``: from its first lines, else from its suffix."""
    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"{path}: no such file")
    if path.is_dir():
        raise FileFormatError(f"{path}: is a directory, not a file")
    raw = read_bytes(path, _HEAD_BYTES)
    if raw[:8] == b"\x89HDF\r\n\x1a\n":
        return "quasistatic"
    for f in FORMATS.values():
        if f.sniff_bytes is not None and f.sniff_bytes(raw):
            return f.name
    head = decode_head(raw)
    for name in ("lammps_dump", "lammps_local", "yade_interactions", "yade", "xyz", "lammps_data", "plain"):
        if FORMATS[name].sniff(head):
            return name
    for sfx in _suffixes(path):
        for f in FORMATS.values():
            if sfx in f.suffixes:
                return f.name
        if sfx in (".h5", ".hdf5"):
            return "quasistatic"
    raise FileFormatError(
        f"{path}: cannot tell the format from the content or the suffix; give format= one of {', '.join(FORMATS)}"
    )


def _call(fn: Callable, what: str, *args, **options):
    sig = inspect.signature(fn)
    known = [p for p in sig.parameters if sig.parameters[p].kind == inspect.Parameter.KEYWORD_ONLY]
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise InputError(f"{what}: unknown option(s) {', '.join(unknown)}; known: {', '.join(known)}")
    return fn(*args, **options)


def read(path, format: str | None = None, *, forces=None, forces_format: str | None = None,
         forces_options: dict | None = None, **options) -> Packing:
    """Packing from ``path`` in ``format`` (detected when None).

    ``options`` go to the format's reader (e.g. ``units``, ``frame``, ``box``, ``law``,
    ``density``; None values are dropped).  ``forces``: a force file (LAMMPS local dump,
    YADE interactions) read with ``forces_options`` and attached as the carried contact
    forces.
    """
    path = Path(path)
    options = {k: v for k, v in options.items() if v is not None}
    name = detect(path) if format is None else _lookup(format).name if format not in ("quasistatic", "h5") else "quasistatic"
    if name == "quasistatic":
        from quasistatic.io import load
        bad = set(options) - {"law", "density", "index"}
        if bad:
            raise InputError(f"quasistatic HDF5: unknown option(s) {', '.join(sorted(bad))}")
        packing = load(path, options.get("index"))
        if "law" in options or "density" in options:
            from ._common import make_material
            law = options.get("law", packing.material.law)
            mat = make_material(law, options.get("density", packing.material.density))
            packing = packing.with_material(mat)
    else:
        fmt = FORMATS[name]
        if fmt.read is None:
            raise InputError(f"{path}: a {fmt.description} holds forces, not a packing; give it as forces= "
                             "with the packing file it belongs to")
        packing = _call(fmt.read, f"format {name}", path, **options)
    if forces is not None:
        packing = attach_forces(packing, forces, forces_format, **(forces_options or {}))
    return packing


def read_forces(path, packing: Packing, format: str | None = None, **options) -> ContactForces:
    """ContactForces for ``packing`` from a force file (LAMMPS local dump, YADE interactions)."""
    name = detect(path) if format is None else _lookup(format).name
    forces_formats = ", ".join(n for n, f in FORMATS.items() if f.read_forces)
    if name == "quasistatic":
        raise InputError(f"{path}: a quasistatic HDF5 file, not a force file (expected one of {forces_formats}); "
                         "a packing saved by quasistatic carries its contact forces already")
    fmt = FORMATS[name]
    if fmt.read_forces is None:
        raise InputError(f"{path}: format {name} holds no contact forces (expected one of {forces_formats})")
    options = {k: v for k, v in options.items() if v is not None}
    return _call(fmt.read_forces, f"format {name}", path, packing, **options)


def attach_forces(packing: Packing, path, format: str | None = None, **options) -> Packing:
    """``packing`` carrying the contact forces of the force file ``path``."""
    cf = read_forces(path, packing, format, **options)
    from ._common import source_of
    meta = dict(packing.metadata)
    src = dict(source_of(packing))
    src["forces_file"] = str(path)
    src["forces_format"] = format or detect(path)
    meta["source"] = src
    return replace(packing.with_forces(cf), metadata=meta)


def write(path, packing: Packing, format: str | None = None, **options) -> None:
    """Write ``packing`` to ``path`` (format from the suffix when None), atomically."""
    path = Path(path)
    if format is None:
        sfx = path.suffix.lower()
        if sfx in (".h5", ".hdf5"):
            format = "quasistatic"
        else:
            format = next((f.name for f in FORMATS.values() if sfx in f.suffixes and f.write), None)
            if format is None:
                raise InputError(f"{path}: cannot tell the output format from the suffix {sfx!r}; writable: "
                                 f"{', '.join(n for n, f in FORMATS.items() if f.write)}, quasistatic (.h5)")
    if format in ("quasistatic", "h5"):
        from quasistatic.io import save
        save(path, packing)
        return
    fmt = _lookup(format)
    if fmt.write is None:
        raise InputError(f"format {fmt.name} cannot be written")
    _call(fmt.write, f"format {fmt.name}", path, packing, **options)


__all__ = ["FORMATS", "Format", "LoaderWarning", "UNIT_SYSTEMS", "attach_forces", "detect", "get_units", "read", "read_forces",
           "units", "write"]
