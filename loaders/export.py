"""Packings out, for the pictures people make: ASE / OVITO, ParaView, OVITO force chains.

Every writer here adds what the analysis knows about each grain and each contact, found
once by :func:`grain_properties` (contacts with the packing's law, its carried forces
where it has them):

=========================  ============================================================
``extxyz`` (.xyz .extxyz)  extended XYZ, read by ASE (``ase.io.read(path, format="extxyz")``)
                           and OVITO: ``Lattice=``, ``pbc="T T T"``, per grain
                           ``radius``, ``coordination``, ``rattler``, ``net_force`` (3)
``vtu`` (.vtu)             VTK unstructured grid for ParaView (through meshio, the only
                           importer of it): grains as vertex cells, contacts as line cells
                           with ``normal_force`` and ``tangential_force_magnitude``
``contacts`` (.local)      LAMMPS ``dump local`` of the contacts (``id1 id2 fn ftmag fx fy
                           fz ftx fty ftz dx dy dz``), bonds for OVITO's Load trajectory
                           over the LAMMPS data file (.data) of the same packing
=========================  ============================================================

SI units throughout (m, N): ASE's Å and eV are not assumed.  :func:`write` picks the
writer by the suffix (or ``format``) and hands the other formats to :func:`loaders.write`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quasistatic import __version__
from quasistatic.backbone import rattlers
from quasistatic.contacts import Contacts, find_contacts
from quasistatic.equilibrium import grain_forces
from quasistatic.errors import InputError
from quasistatic.io import atomic_path
from quasistatic.laws import is_frictionless
from quasistatic.optional import require
from quasistatic.packing import Packing

from ._common import fmt17
from ._lammps import bounds_lines, lammps_cell


@dataclass(frozen=True)
class GrainProperties:
    """What the pictures show of each of the N grains and nc contacts.

    radius (N,) m; coordination (N,) int64, contacts of each grain; rattler (N,) bool
    (docs/concepts.md rule); net_force (N, 3) N, sum of the contact forces on the grain;
    contacts: the :class:`Contacts` they come from.
    """

    radius: np.ndarray
    coordination: np.ndarray
    rattler: np.ndarray
    net_force: np.ndarray
    contacts: Contacts


def grain_properties(packing: Packing, contacts: Contacts | None = None) -> GrainProperties:
    """Per-grain radius, coordination, rattler flag and net force of ``packing``
    (``contacts`` default: :func:`find_contacts` with the packing's law and carried forces)."""
    c = find_contacts(packing) if contacts is None else contacts
    return GrainProperties(packing.radii, c.counts(packing.n), rattlers(c, packing.n, is_frictionless(packing.material.law)),
                           grain_forces(c, packing.radii)[0], c)


def write_extxyz(path, packing: Packing, *, contacts: Contacts | None = None, species: str = "X",
                 properties: bool = True) -> None:
    """One extended-XYZ frame of ``packing`` (SI, full precision), with its grain properties
    (:func:`grain_properties`) unless ``properties`` is False (positions and radii only: what
    :func:`loaders.write` writes, for any packing, even one whose contacts cannot be found).

    ``species``: the species column, ``X`` by default (ASE's symbol for "no element": any
    other name that is not a chemical symbol makes ASE fail; OVITO takes any name).
    """
    lat = " ".join(fmt17(v) for v in packing.box.matrix.T.ravel())
    cols = "species:S:1:pos:R:3:radius:R:1"
    rows = [f"{species} {fmt17(p[0])} {fmt17(p[1])} {fmt17(p[2])} {fmt17(r)}"
            for p, r in zip(packing.positions, packing.radii)]
    if properties:
        g = grain_properties(packing, contacts)
        cols += ":coordination:I:1:rattler:L:1:net_force:R:3"
        rows = [f"{row} {z} {'T' if rat else 'F'} {fmt17(f[0])} {fmt17(f[1])} {fmt17(f[2])}"
                for row, z, rat, f in zip(rows, g.coordination, g.rattler, g.net_force)]
    out = [str(packing.n), f'Lattice="{lat}" Origin="0 0 0" pbc="T T T" Properties={cols} '
                           f'units=SI writer="quasistatic {__version__}"', *rows]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(out) + "\n")


def contact_segments(packing: Packing, contacts: Contacts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where to draw the contacts inside the cell: (points (N + m, 3) m, grain (N + m,) int64,
    lines (nc, 2) int64).

    The first N points are the grains wrapped into the cell; a contact runs from its grain i
    to j, or to an image of j (one of the m added points, ``grain`` naming the grain it
    shows) when it crosses the periodic boundary, so that no line spans the cell.
    """
    wrapped = packing.wrapped().positions
    end = wrapped[contacts.i] + contacts.branch
    scale = np.abs(packing.box.matrix).max()
    inside = np.all(np.abs(end - wrapped[contacts.j]) <= 1e-9 * scale, axis=1)
    # one image point per distinct (grain, offset): two contacts to the same image share it
    offset = np.round(packing.box.fractional(end - wrapped[contacts.j])).astype(np.int64)
    outside = np.flatnonzero(~inside)
    keys, first, back = np.unique(np.column_stack([contacts.j[outside], offset[outside]]), axis=0,
                                  return_index=True, return_inverse=True)
    points = np.vstack([wrapped, end[outside[first]]])
    grain = np.concatenate([np.arange(packing.n), keys[:, 0]]).astype(np.int64)
    second = contacts.j.copy()
    second[outside] = packing.n + back.reshape(-1)
    return points, grain, np.column_stack([contacts.i, second]).astype(np.int64)


def write_vtu(path, packing: Packing, *, contacts: Contacts | None = None) -> None:
    """``packing`` as a VTK unstructured grid (.vtu, meshio) for ParaView.

    Points: the grains, then the images of grains that contacts across the boundary reach
    (:func:`contact_segments`); point data ``radius``, ``coordination``, ``rattler`` (0/1),
    ``net_force`` (3), ``grain`` (index of the grain a point shows) and ``image`` (1 for
    an added image point).  Cells: one ``vertex`` per grain, then one ``line`` per contact
    with cell data ``normal_force`` and ``tangential_force_magnitude`` (N; NaN on the
    vertex cells); no line block when there are no contacts.
    """
    meshio = require("meshio")
    g = grain_properties(packing, contacts)
    c = g.contacts
    points, grain, lines = contact_segments(packing, c)
    n = packing.n
    point_data = {"radius": g.radius[grain], "coordination": g.coordination[grain].astype(np.int32),
                  "rattler": g.rattler[grain].astype(np.int8), "net_force": g.net_force[grain],
                  "grain": grain.astype(np.int32), "image": (np.arange(len(grain)) >= n).astype(np.int8)}
    cells = [("vertex", np.arange(n).reshape(-1, 1))]
    cell_data = {"normal_force": [np.full(n, np.nan)], "tangential_force_magnitude": [np.full(n, np.nan)]}
    if len(c):  # an empty block does not survive a VTK file: without contacts, grains only
        cells.append(("line", lines))
        cell_data["normal_force"].append(np.asarray(c.normal_force, dtype=float))
        cell_data["tangential_force_magnitude"].append(np.linalg.norm(c.tangential_force, axis=1))
    mesh = meshio.Mesh(points, cells, point_data=point_data, cell_data=cell_data)
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")


#: Columns of the contacts dump local: the names loaders.lammps_local reads back
#: (``ftmag``, |F_T|, is for colouring and is skipped by the reader).
CONTACT_COLUMNS = ("id1", "id2", "fn", "ftmag", "fx", "fy", "fz", "ftx", "fty", "ftz", "dx", "dy", "dz")


def write_contacts(path, packing: Packing, *, contacts: Contacts | None = None, timestep: int = 0) -> None:
    """The contacts of ``packing`` as one frame of a LAMMPS ``dump local`` (SI, full precision).

    One row per contact, in LAMMPS's conventions: atom ids ``k + 1`` (those of the LAMMPS
    data and dump files that :func:`loaders.write` writes), forces on atom 1 due to atom 2,
    ``dx dy dz`` = x1 − x2 of the touching images, all in the LAMMPS frame of the cell
    (rotated to its restricted triclinic form as those files are).
    """
    c = grain_properties(packing, contacts).contacts
    rot, h = lammps_cell(packing.box.matrix)
    f_on_1 = -(c.force_vectors() @ rot.T)  # the package's forces are by i on j
    ft_on_1 = -(c.tangential_force @ rot.T)
    d = -(c.branch @ rot.T)
    ftmag = np.linalg.norm(c.tangential_force, axis=1)
    tilted = bool(h[0, 1] or h[0, 2] or h[1, 2])
    out = ["ITEM: TIMESTEP", str(int(timestep)), "ITEM: NUMBER OF ENTRIES", str(len(c)),
           "ITEM: BOX BOUNDS " + ("xy xz yz " if tilted else "") + "pp pp pp", *bounds_lines(h),
           "ITEM: ENTRIES " + " ".join(CONTACT_COLUMNS)]
    out += [" ".join([str(a + 1), str(b + 1), *(fmt17(v) for v in (fn, tm, *f, *t, *dd))])
            for a, b, fn, tm, f, t, dd in zip(c.i, c.j, c.normal_force, ftmag, f_on_1, ft_on_1, d)]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(out) + "\n")


#: The writers of this module: name → (function, suffixes).
WRITERS = {"extxyz": (write_extxyz, (".xyz", ".extxyz")), "vtu": (write_vtu, (".vtu",)),
           "contacts": (write_contacts, (".local",))}
_ALIASES = {"xyz": "extxyz", "vtk": "vtu", "local": "contacts", "lammps_local": "contacts", "h5": "quasistatic",
            "hdf5": "quasistatic"}


def format_of(path, format: str | None = None) -> str | None:
    """The writer for ``path``: a name of :data:`WRITERS`, ``quasistatic`` (HDF5), else a
    format of :data:`loaders.FORMATS` (None: :func:`loaders.write` tells it from the suffix),
    from ``format`` or else the suffix.  InputError for a ``format`` no writer has."""
    import loaders

    if format is None:
        sfx = Path(path).suffix.lower()
        if sfx in (".h5", ".hdf5"):
            return "quasistatic"
        return next((name for name, (_, suffixes) in WRITERS.items() if sfx in suffixes), None)
    key = str(format).lower()
    key = _ALIASES.get(key, key)
    if key in WRITERS or key == "quasistatic":
        return key
    try:
        fmt = loaders._lookup(key)
    except InputError:
        fmt = None
    if fmt is None or fmt.write is None:
        known = [*WRITERS, "quasistatic", *(n for n, f in loaders.FORMATS.items() if f.write)]
        raise InputError(f"output format {format!r} unknown; writable: {', '.join(known)}") from None
    return fmt.name


def write(path, packing: Packing, format: str | None = None, *, contacts: Contacts | None = None) -> None:
    """Write ``packing`` to ``path`` atomically, the writer picked by ``format`` or the suffix
    (:func:`format_of`): those of :data:`WRITERS`, else :func:`loaders.write` (LAMMPS data /
    dump, text, quasistatic HDF5).  ``contacts``: for the writers of WRITERS, instead of
    finding them again."""
    import loaders

    name = format_of(path, format)
    if name in WRITERS:
        WRITERS[name][0](path, packing, contacts=contacts)
    else:
        loaders.write(path, packing, format=name)


__all__ = ["CONTACT_COLUMNS", "GrainProperties", "WRITERS", "contact_segments", "format_of", "grain_properties",
           "write", "write_contacts", "write_extxyz", "write_vtu"]
