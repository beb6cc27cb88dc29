"""LAMMPS conventions shared by the dump, local-dump and data modules.

LAMMPS cells are "restricted triclinic": a = (lx, 0, 0), b = (xy, ly, 0), c = (xz, yz, lz)
from an origin (xlo, ylo, zlo), i.e. H = [[lx, xy, xz], [0, ly, yz], [0, 0, lz]] with the cell
vectors as columns.  Dumps of triclinic cells give the *bounding box* of the tilted cell
with the tilts; :func:`box_from_bounds` undoes that (LAMMPS manual, "Triclinic boxes").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quasistatic.errors import InputError

from ._common import TextFile


@dataclass
class DumpFrame:
    """Header of one dump frame: timestep, row count, cell, column names, where rows start."""

    timestep: int
    count: int
    matrix: np.ndarray   # (3, 3) file units, columns = cell vectors
    origin: np.ndarray   # (3,) file units
    columns: list
    first_row: int       # 0-based line index of the first data row
    box_line: int        # 1-based line of "ITEM: BOX BOUNDS"
    units: str | None    # from "ITEM: UNITS", if present
    time: float | None   # from "ITEM: TIME", if present
    units_line: int | None = None  # 1-based line of the units value


def frame_starts(tf: TextFile) -> list[int]:
    """0-based indices of the "ITEM: TIMESTEP" lines."""
    return [k for k, ln in enumerate(tf.lines) if ln.startswith("ITEM: TIMESTEP")]


def pick_frame(tf: TextFile, frame=None, timestep=None) -> tuple[int, int]:
    """(frame number, start line) chosen by ``frame`` (int, negative from the end; default
    last) or by ``timestep``."""
    if frame is not None and timestep is not None:
        raise InputError(f"{tf.path}: give frame or timestep, not both (frame={frame}, timestep={timestep})")
    starts = frame_starts(tf)
    if not starts:
        first = next((k for k, ln in enumerate(tf.lines) if ln.strip()), 0)
        raise tf.error(first + 1, "not a LAMMPS dump: no 'ITEM: TIMESTEP' line")
    if starts[0] != next((k for k, ln in enumerate(tf.lines) if ln.strip()), 0):
        raise tf.error(1, "not a LAMMPS dump: the file does not start with 'ITEM: TIMESTEP'")
    if timestep is not None:
        hits = [k for k, s in enumerate(starts) if tf.number(s + 1, "timestep", int, exact=True) == int(timestep)]
        if not hits:
            raise tf.error(None, f"no frame with timestep {timestep} ({len(starts)} frames)")
        if len(hits) > 1:
            raise tf.error(starts[hits[1]] + 2, f"timestep {timestep} appears in {len(hits)} frames (lines "
                                                f"{', '.join(str(starts[k] + 2) for k in hits)}): a restarted run "
                                                "appended to the file? give the frame instead")
        return hits[0], starts[hits[0]]
    k = -1 if frame is None else int(frame)
    if not -len(starts) <= k < len(starts):
        raise tf.error(None, f"frame {frame} out of range: the file has {len(starts)} frame(s)")
    k %= len(starts)
    return k, starts[k]


def box_from_bounds(tf: TextFile, line: int, flags: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(H (3, 3), origin (3,)) from the three lines after "ITEM: BOX BOUNDS <flags>" at 0-based ``line``."""
    what = "box bounds"
    if flags and flags[0] == "abc":  # general triclinic (LAMMPS 2023+): a, b, c rows with the origin
        vals = np.array([tf.number(line + 1 + k, what, float, 4, exact=True) for k in range(3)])
        return vals[:, :3].T.copy(), vals[:, 3].copy()
    tilted = len(flags) >= 3 and flags[:3] == ["xy", "xz", "yz"]
    # exact: a third number on an orthogonal line is a tilt the ITEM line does not announce
    vals = np.array([tf.number(line + 1 + k, what, float, 3 if tilted else 2, exact=True) for k in range(3)])
    if tilted:
        xy, xz, yz = vals[:, 2]
        xlo = vals[0, 0] - min(0.0, xy, xz, xy + xz)
        xhi = vals[0, 1] - max(0.0, xy, xz, xy + xz)
        ylo = vals[1, 0] - min(0.0, yz)
        yhi = vals[1, 1] - max(0.0, yz)
        zlo, zhi = vals[2, 0], vals[2, 1]
    else:
        xy = xz = yz = 0.0
        (xlo, xhi), (ylo, yhi), (zlo, zhi) = vals
    lengths = (xhi - xlo, yhi - ylo, zhi - zlo)
    for axis, ln in zip("xyz", lengths):
        if not ln > 0:
            raise tf.error(line + 2 + "xyz".index(axis), f"box: {axis}hi must exceed {axis}lo (length {ln!r})")
    h = np.array([[lengths[0], xy, xz], [0.0, lengths[1], yz], [0.0, 0.0, lengths[2]]])
    return h, np.array([xlo, ylo, zlo])


def check_periodic(tf: TextFile, line: int, flags: list[str]) -> None:
    """Every boundary must be 'pp'; error naming the line otherwise."""
    bflags = [f for f in flags if f not in ("xy", "xz", "yz", "abc", "origin")]
    if not bflags:
        return  # very old dumps give no flags
    if len(bflags) != 3:
        raise tf.error(line + 1, f"box: expected 3 boundary flags, found {' '.join(bflags)!r}")
    for axis, f in zip("xyz", bflags):
        if f != "pp":
            raise tf.error(
                line + 1,
                f"boundary '{f}' along {axis}: not periodic; the static analysis needs a periodic cell "
                "(LAMMPS 'boundary p p p')",
            )


def read_frame_header(tf: TextFile, start: int, kind: str) -> DumpFrame:
    """Parse the ITEM lines of the frame starting at 0-based ``start``; ``kind`` is "ATOMS"
    (dump custom) or "ENTRIES" (dump local)."""
    count_item = "ITEM: NUMBER OF ATOMS" if kind == "ATOMS" else "ITEM: NUMBER OF ENTRIES"
    timestep = tf.number(start + 1, "timestep", int, exact=True)
    if timestep < 0:
        raise tf.error(start + 2, f"negative timestep {timestep}")
    k = start + 2
    count = matrix = origin = None
    box_line = None
    units = time = None
    seen = {}  # ITEM name -> 1-based line: an item given twice in one header is an error
    while True:
        ln = tf.need(k, f"ITEM: {kind}").strip()
        item = next((it for it in (count_item, "ITEM: BOX BOUNDS", "ITEM: UNITS", "ITEM: TIME") if ln.startswith(it)), None)
        if item == "ITEM: TIME" and ln.startswith("ITEM: TIMESTEP"):
            raise tf.error(k + 1, f"'ITEM: TIMESTEP' inside the header of the frame at line {start + 1}: "
                                  f"a frame without 'ITEM: {kind}' (file cut and appended to?)")
        if item is not None:
            if item in seen:
                raise tf.error(k + 1, f"'{item}' given twice in the header of one frame (lines {seen[item]} and {k + 1})")
            seen[item] = k + 1
        if ln.startswith(count_item):
            count = tf.number(k + 1, count_item[6:].lower(), int, exact=True)
            if count < 0:
                raise tf.error(k + 2, f"negative count {count}")
            k += 2
        elif ln.startswith("ITEM: BOX BOUNDS"):
            flags = ln[len("ITEM: BOX BOUNDS"):].split()
            check_periodic(tf, k, flags)
            matrix, origin = box_from_bounds(tf, k, flags)
            box_line = k + 1
            k += 4
        elif ln.startswith("ITEM: UNITS"):
            units = tf.need(k + 1, "units").strip()
            k += 2
        elif ln.startswith("ITEM: TIME"):
            time = tf.number(k + 1, "time", float, exact=True)
            k += 2
        elif ln.startswith(f"ITEM: {kind}"):
            columns = ln[len(f"ITEM: {kind}"):].split()
            break
        elif ln.startswith("ITEM: ATOMS") or ln.startswith("ITEM: ENTRIES") or ln.startswith("ITEM: NUMBER OF"):
            other = "a per-atom dump (dump custom)" if kind == "ENTRIES" else "a local dump (dump local)"
            raise tf.error(k + 1, f"this is {other}, not the expected kind: {ln!r}")
        else:
            raise tf.error(k + 1, f"unexpected line in a dump header: {ln[:60]!r}")
    if count is None:
        raise tf.error(k + 1, f"missing '{count_item}' before this line")
    if matrix is None:
        raise tf.error(k + 1, "missing 'ITEM: BOX BOUNDS' before this line")
    if not columns:
        raise tf.error(k + 1, f"no column names after 'ITEM: {kind}'")
    if len(set(columns)) != len(columns):
        dup = next(c for c in columns if columns.count(c) > 1)
        raise tf.error(k + 1, f"column {dup!r} appears twice")
    units_line = seen["ITEM: UNITS"] + 1 if units is not None else None
    return DumpFrame(timestep, count, matrix, origin, columns, k + 1, box_line, units, time, units_line)


def lammps_cell(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, H') with H' = R H upper triangular with a positive diagonal and R a rotation:
    the LAMMPS (restricted triclinic) form of any right-handed cell."""
    q, r = np.linalg.qr(matrix)
    d = np.sign(np.diag(r))
    d[d == 0] = 1.0
    rot = (q * d).T
    h = rot @ matrix
    h[np.tril_indices(3, -1)] = 0.0
    return rot, h


def bounds_lines(h: np.ndarray) -> list[str]:
    """The three "ITEM: BOX BOUNDS" value lines for an upper-triangular H with origin 0."""
    from ._common import fmt17
    lx, ly, lz = np.diag(h)
    xy, xz, yz = h[0, 1], h[0, 2], h[1, 2]
    if xy == 0 and xz == 0 and yz == 0:
        return [f"0 {fmt17(lx)}", f"0 {fmt17(ly)}", f"0 {fmt17(lz)}"]
    xlo_b, xhi_b = min(0.0, xy, xz, xy + xz), lx + max(0.0, xy, xz, xy + xz)
    ylo_b, yhi_b = min(0.0, yz), ly + max(0.0, yz)
    return [f"{fmt17(xlo_b)} {fmt17(xhi_b)} {fmt17(xy)}", f"{fmt17(ylo_b)} {fmt17(yhi_b)} {fmt17(xz)}",
            f"0 {fmt17(lz)} {fmt17(yz)}"]
