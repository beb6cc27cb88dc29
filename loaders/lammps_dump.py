"""LAMMPS ``dump custom`` text files (one or more frames) → Packing, and Packing → dump.

Columns used: ``id``; positions ``x y z`` (wrapped), ``xu yu zu`` (unwrapped), ``xs ys zs``
(scaled) or ``xsu ysu zsu``; ``radius`` or ``diameter`` (or the ``radius=`` option); optional
``type``, ``mass`` (gives the solid density), ``vx vy vz``, ``fx fy fz``, ``tqx tqy tqz``,
``omegax omegay omegaz``.  Rows are sorted by id: grain k is the k-th smallest id (the ids
are recorded in ``metadata["source"]["ids"]`` unless they are 1..N).  Orthogonal, restricted
triclinic ("xy xz yz") and general triclinic ("abc origin") boxes; boundaries must be "pp".
Positions are shifted so the cell origin is 0, then wrapped into the cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quasistatic.errors import InputError
from quasistatic.io import atomic_path
from quasistatic.packing import Packing

from ._common import (
    TextFile,
    build_packing,
    check_unique_ids,
    file_units,
    finite_rows,
    fmt17,
    ids_metadata,
    make_material,
    source_metadata,
    text_resolution,
    uniform_density,
    warn_coarse_positions,
)
from ._lammps import bounds_lines, lammps_cell, pick_frame, read_frame_header
from .units import get_units

POSITION_SETS = (("x", "y", "z"), ("xu", "yu", "zu"), ("xs", "ys", "zs"), ("xsu", "ysu", "zsu"))
VECTORS = {"velocity": ("vx", "vy", "vz"), "force": ("fx", "fy", "fz"),
           "torque": ("tqx", "tqy", "tqz"), "omega": ("omegax", "omegay", "omegaz")}


@dataclass
class AtomFrame:
    """One frame in SI units, rows sorted by id.  Arrays: ids (N,), positions (N, 3) m relative
    to the cell origin (not wrapped), radii (N,) m or None, types (N,) or None, masses (N,) kg or
    None, vectors {name: (N, 3)} in SI (velocity m/s, force N, torque N·m, omega 1/s)."""

    timestep: int
    frame: int
    matrix: np.ndarray
    ids: np.ndarray
    rows: np.ndarray
    positions: np.ndarray
    unwrapped: bool
    radii: np.ndarray | None
    types: np.ndarray | None
    masses: np.ndarray | None
    vectors: dict
    columns: list
    box_line: int
    units: str
    first_row: int = 0   # 1-based line of the "ITEM: ATOMS" header
    resolution: float = 0.0  # m, of the printed positions (loaders._common.text_resolution)


def read_frame(path, frame=None, timestep=None, units=None) -> tuple[TextFile, AtomFrame]:
    """Parse one frame (default: the last) of a dump custom file."""
    tf = TextFile(path)
    k, start = pick_frame(tf, frame, timestep)
    hdr = read_frame_header(tf, start, "ATOMS")
    u = file_units(tf, hdr.units, hdr.units_line, units)
    cols = hdr.columns
    if hdr.count == 0:
        raise tf.error(hdr.first_row, "the frame has no atoms")
    # the rows of this frame must end where the next frame (or the file) starts
    end = hdr.first_row + hdr.count
    if end < len(tf) and tf.lines[end].strip() and not tf.lines[end].startswith("ITEM:"):
        raise tf.error(end + 1, f"more atom rows than 'NUMBER OF ATOMS' = {hdr.count}")
    tok = tf.table(hdr.first_row, hdr.count, len(cols), "atoms")
    if end == len(tf):  # the frame ends the file: its last number must not be cut
        tf.require_final_newline("LAMMPS")
    rows = np.arange(hdr.first_row + 1, hdr.first_row + hdr.count + 1)

    def col(names):
        return tf.floats(tok[:, [cols.index(n) for n in names]], hdr.first_row, list(names))

    if "id" not in cols:
        raise tf.error(hdr.first_row, "missing column 'id'")
    ids = tf.integers(col(["id"])[:, 0], hdr.first_row, "id")
    check_unique_ids(tf, ids, hdr.first_row, minimum=1)
    pset = next((p for p in POSITION_SETS if all(c in cols for c in p)), None)
    if pset is None:
        raise tf.error(hdr.first_row, "missing position columns: need x y z, xu yu zu, xs ys zs or xsu ysu zsu")
    pos = col(pset)
    resolution = text_resolution(tok[:, [cols.index(n) for n in pset]]) * u.length
    if pset[0].startswith("xs"):
        resolution *= float(np.abs(hdr.matrix).max())
        pos = pos @ hdr.matrix.T
    else:
        pos = pos - hdr.origin
    radii = None
    if "radius" in cols:
        radii = col(["radius"])[:, 0]
        if "diameter" in cols:  # both: they must say the same
            d = col(["diameter"])[:, 0]
            off = ~(np.abs(d - 2 * radii) <= 1e-12 * np.abs(d))
            if off.any():
                k = int(np.argmax(off))
                raise tf.error(int(rows[k]), f"columns radius and diameter disagree ({float(radii[k])!r} and {float(d[k])!r})")
    elif "diameter" in cols:
        radii = 0.5 * col(["diameter"])[:, 0]
    types = tf.integers(col(["type"])[:, 0], hdr.first_row, "type") if "type" in cols else None
    masses = col(["mass"])[:, 0] * u.mass if "mass" in cols else None
    if types is not None and (types < 1).any():  # LAMMPS types start at 1
        k = int(np.argmax(types < 1))
        raise tf.error(int(rows[k]), f"column type: {int(types[k])} must be 1 or more")
    if masses is not None and not (masses > 0).all():
        k = int(np.argmax(~(masses > 0)))
        raise tf.error(int(rows[k]), f"column mass: {float(masses[k] / u.mass)!r} must be positive")
    factors = {"velocity": u.velocity, "force": u.force, "torque": u.torque, "omega": 1.0 / u.time}
    vectors = {}
    for name, names in VECTORS.items():
        if all(c in cols for c in names):
            with np.errstate(over="ignore"):
                vectors[name] = col(names) * factors[name]
            finite_rows(tf, vectors[name], rows, f"columns {' '.join(names)}")
    order = np.argsort(ids, kind="stable")
    af = AtomFrame(
        hdr.timestep, k, hdr.matrix * u.length, ids[order], rows[order], pos[order] * u.length,
        pset[0].endswith("u"), None if radii is None else radii[order] * u.length,
        None if types is None else types[order], None if masses is None else masses[order],
        {n: v[order] for n, v in vectors.items()}, cols, hdr.box_line, u.name, hdr.first_row, resolution,
    )
    return tf, af


#: A ``box=`` given to replace a dump's cell must agree with it to this relative precision
#: (LIGGGHTS prints box bounds with 6 significant digits).
BOX_OVERRIDE_RTOL = 1e-5


def read(path, *, frame=None, timestep=None, units=None, law=None, density=None, radius=None, box=None) -> Packing:
    """Packing from frame ``frame`` (default last) or ``timestep`` of a dump custom file.

    ``units``: LAMMPS unit style of the file (si, cgs, micro, nano; default si or the dump's
    "ITEM: UNITS").  ``radius`` (file units) for dumps without a radius/diameter column.
    ``law`` (Law or text), ``density`` (kg/m³; default from the mass column, else 2500).
    ``box`` (m; any form of ``loaders.plain``'s box option, or a file the loaders read, e.g.
    the data file of the run) replaces the dump's cell, which it must match to 1e-5: for
    codes that print the cell with fewer digits than the positions (LIGGGHTS).
    """
    if radius is not None:
        try:
            radius = float(radius)
        except (TypeError, ValueError):
            raise InputError(f"radius={radius!r}: expected a number (file units)") from None
        if not (np.isfinite(radius) and radius > 0):
            raise InputError(f"radius={radius!r}: must be positive and finite")
    tf, af = read_frame(path, frame, timestep, units)
    if box is not None:
        af.matrix = _override_box(tf, af, box)
    u = get_units(af.units)
    radii = af.radii
    if radius is not None and radii is not None:
        # refused rather than applied or ignored: the file's radii are the grains' (docs/loaders.md)
        have = "radius" if "radius" in af.columns else "diameter"
        raise InputError(f"{tf.path}, line {af.first_row}: radius={radius:g} given, but the dump has a {have!r} "
                         "column: radius= is only for dumps without radii (drop --radius)")
    if radii is None:
        if radius is None:
            raise tf.error(af.box_line, "missing column 'radius' or 'diameter' (or give radius=...)")
        radii = np.full(len(af.ids), radius * u.length)
    file_density = None
    if af.masses is not None and density is None:
        vol = 4.0 / 3.0 * np.pi * radii**3
        if np.all(radii > 0):
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                rho = af.masses / vol
            file_density = uniform_density(tf, rho, vol)
    meta = {"source": source_metadata(
        tf, "lammps_dump", u, frame=af.frame, timestep=af.timestep, ids=ids_metadata(af.ids), columns=af.columns,
    )}
    if "force" in af.vectors:
        f = af.vectors["force"]
        m = np.abs(f).max(axis=1)
        with np.errstate(over="ignore"):  # |f| of components near 1e308: stay finite
            norm = m * np.linalg.norm(f / np.where(m > 0, m, 1.0)[:, None], axis=1)
        meta["source"]["max_atom_force"] = float(norm.max()) if np.isfinite(norm).all() else None
    if af.types is not None:
        t, c = np.unique(af.types, return_counts=True)
        meta["source"]["types"] = {str(int(a)): int(b) for a, b in zip(t, c)}
    try:
        material = make_material(law, density, file_density)
    except InputError as exc:
        raise tf.error(None, str(exc)) from None
    packing = build_packing(tf, af.positions, radii, af.matrix, rows=af.rows, box_line=af.box_line,
                            unwrapped=af.unwrapped, material=material, metadata=meta)
    warn_coarse_positions(tf, packing, af.resolution)
    return packing


def _override_box(tf, af, box) -> np.ndarray:
    from pathlib import Path

    from ._common import parse_box
    if isinstance(box, (str, Path)) and Path(box).exists():
        from . import read as read_any
        h = read_any(box).box.matrix
    else:
        h = parse_box(box).matrix * get_units(af.units).length
    if not np.allclose(h, af.matrix, rtol=0, atol=BOX_OVERRIDE_RTOL * np.abs(af.matrix).max()):
        raise tf.error(af.box_line, f"box= {h.tolist()} does not match the dump's cell {af.matrix.tolist()}")
    return h


def write(path, packing: Packing, *, timestep: int = 0, units: str = "si", types=None) -> None:
    """Write ``packing`` as one frame of ``dump custom`` (id type radius x y z), full precision.

    The cell is rotated to LAMMPS's restricted triclinic form if it is not upper triangular
    (positions rotated with it); ``types`` (N,) ints, default 1.  ``units`` is not written into
    the file (LAMMPS's read_dump refuses "ITEM: UNITS"): read it back with the same ``units``.
    """
    u = get_units(units)
    rot, h = lammps_cell(packing.box.matrix)
    s = packing.box.fractional(packing.positions)
    s = s - np.floor(s)
    pos = s @ h.T / u.length
    h = h / u.length
    rad = packing.radii / u.length
    tilted = bool(h[0, 1] or h[0, 2] or h[1, 2])
    typ = np.ones(packing.n, dtype=int) if types is None else np.asarray(types, dtype=int)
    # no "ITEM: UNITS": LAMMPS's read_dump (2021) refuses it; read back with the same units=
    out = ["ITEM: TIMESTEP", str(int(timestep)), "ITEM: NUMBER OF ATOMS", str(packing.n),
           "ITEM: BOX BOUNDS " + ("xy xz yz " if tilted else "") + "pp pp pp", *bounds_lines(h),
           "ITEM: ATOMS id type radius x y z"]
    out += [f"{k + 1} {typ[k]} {fmt17(rad[k])} {fmt17(p[0])} {fmt17(p[1])} {fmt17(p[2])}" for k, p in enumerate(pos)]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(out) + "\n")


def sniff(head: str) -> bool:
    lines = head.lstrip().splitlines()
    return bool(lines) and lines[0].startswith("ITEM: TIMESTEP") and "ITEM: ATOMS" in head


__all__ = ["read", "read_frame", "write", "AtomFrame"]
