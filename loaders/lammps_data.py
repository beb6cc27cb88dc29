"""LAMMPS data files, ``atom_style sphere`` (``read_data`` / ``write_data``) ↔ Packing.

Layout: a title line; header lines ``N atoms``, ``T atom types``, ``xlo xhi``, ``ylo yhi``,
``zlo zhi``, optional ``xy xz yz``; then sections.  ``Atoms # sphere`` rows are
``id type diameter density x y z [ix iy iz]`` (density = mass/volume, kg/m³ in SI); other
sections (Velocities, Masses, ...) are checked for their row count and otherwise skipped.
Grain k is the k-th smallest id.  A data file states no boundary conditions: the cell is
taken as periodic (say so in ``metadata["source"]["assumed"]``).
"""

from __future__ import annotations

import re

import numpy as np

from quasistatic import __version__
from quasistatic.errors import InputError
from quasistatic.io import atomic_path
from quasistatic.packing import Packing

from ._common import (
    TextFile,
    build_packing,
    check_unique_ids,
    file_units,
    fmt17,
    ids_metadata,
    make_material,
    source_metadata,
    text_resolution,
    uniform_density,
    warn_coarse_positions,
)
from ._lammps import lammps_cell
from .units import get_units

_NUM = re.compile(r"^[-+]?(\d|\.\d)")
_COUNTS = {"Atoms": "atoms", "Velocities": "atoms", "Masses": "atom types", "Ellipsoids": "ellipsoids",
           "Lines": "lines", "Triangles": "triangles", "Bodies": "bodies", "Bonds": "bonds", "Angles": "angles",
           "Dihedrals": "dihedrals", "Impropers": "impropers"}


def _strip(line: str) -> str:
    return line.split("#", 1)[0].strip()


def _header(tf: TextFile):
    """(header dict keyword → (values, 0-based line), index of the first section line)."""
    head = {}
    k = 1
    while k < len(tf):
        text = _strip(tf.lines[k])
        if not text:
            k += 1
            continue
        if not _NUM.match(text):
            return head, k
        toks = text.split()
        nums = []
        while toks and _NUM.match(toks[0]):
            nums.append(toks.pop(0))
        key = " ".join(toks)
        if not key:
            raise tf.error(k + 1, f"header line without a keyword: {text[:60]!r}")
        if key in head:
            raise tf.error(k + 1, f"header keyword {key!r} given twice (lines {head[key][1] + 1} and {k + 1})")
        kind = int if key not in ("xlo xhi", "ylo yhi", "zlo zhi", "xy xz yz") else float
        head[key] = ([tf.parse(t, k, key, kind) for t in nums], k)
        k += 1
    return head, k


def _sections(tf: TextFile, k: int):
    """{name: (comment, 0-based first row, row count, 0-based header line)} of the sections from line ``k``."""
    out = {}
    while k < len(tf):
        raw = tf.lines[k]
        text = _strip(raw)
        if not text:
            k += 1
            continue
        if _NUM.match(text):
            raise tf.error(k + 1, f"expected a section name (Atoms, Velocities, ...), found {text[:60]!r}")
        name, comment = text, raw.split("#", 1)[1].strip() if "#" in raw else ""
        if name in out:
            raise tf.error(k + 1, f"section {name!r} appears twice")
        j = k + 1
        while j < len(tf) and not _strip(tf.lines[j]):
            j += 1
        first = j
        while j < len(tf) and _strip(tf.lines[j]) and _NUM.match(_strip(tf.lines[j])):
            j += 1
        out[name] = (comment, first, j - first, k)
        k = j
    return out


def read(path, *, units=None, law=None, density=None, atom_style=None) -> Packing:
    """Packing from a LAMMPS data file (atom_style sphere).

    ``units``: LAMMPS unit style (default: the title's "units = ..." if any, else si).
    ``density`` (kg/m³) overrides the per-atom densities; ``law`` (Law or text).
    """
    tf = TextFile(path)
    if not len(tf):
        raise tf.error(None, "empty file")
    title = tf.lines[0]
    m = re.search(r"units\s*=\s*(\w+)", title)
    u = file_units(tf, m.group(1) if m else None, 1, units)
    head, k = _header(tf)
    for key in ("atoms", "xlo xhi", "ylo yhi", "zlo zhi"):
        if key not in head:
            raise tf.error(k + 1 if k < len(tf) else None, f"header line '{key}' missing before the sections")
    natoms = head["atoms"][0]
    if len(natoms) != 1 or natoms[0] <= 0:
        raise tf.error(head["atoms"][1] + 1, "expected one positive atom count")
    natoms = natoms[0]
    ntypes = head.get("atom types")
    if ntypes is not None and (len(ntypes[0]) != 1 or ntypes[0][0] <= 0):
        raise tf.error(ntypes[1] + 1, "expected one positive count of atom types")
    lohi = []
    for key in ("xlo xhi", "ylo yhi", "zlo zhi"):
        vals, ln = head[key]
        if len(vals) != 2:
            raise tf.error(ln + 1, f"{key}: expected 2 numbers, found {len(vals)}")
        if not vals[1] > vals[0]:
            raise tf.error(ln + 1, f"{key}: hi must exceed lo")
        lohi.append(vals)
    xy = xz = yz = 0.0
    box_line = head["xlo xhi"][1] + 1
    if "xy xz yz" in head:
        vals, ln = head["xy xz yz"]
        if len(vals) != 3:
            raise tf.error(ln + 1, f"xy xz yz: expected 3 numbers, found {len(vals)}")
        xy, xz, yz = vals
    lo = np.array([v[0] for v in lohi])
    ln_ = [v[1] - v[0] for v in lohi]
    h = np.array([[ln_[0], xy, xz], [0.0, ln_[1], yz], [0.0, 0.0, ln_[2]]])
    secs = _sections(tf, k)
    for name, (_, first, count, hl) in secs.items():
        key = _COUNTS.get(name)
        if key in head and head[key][0] and count != head[key][0][0]:
            raise tf.error(first + count + 1 if count < head[key][0][0] else first + head[key][0][0] + 1,
                           f"section {name} (line {hl + 1}) has {count} rows but the header says {head[key][0][0]} {key}")
    if "Atoms" not in secs:
        raise tf.error(None, "no Atoms section")
    comment, first, count, hl = secs["Atoms"]
    style = atom_style or comment.split()[0] if (atom_style or comment) else None
    if style is not None and style != "sphere":
        raise tf.error(hl + 1, f"atom style {style!r}: only atom_style sphere (id type diameter density x y z) is read")
    if count == 0:
        raise tf.error(first + 1, "the Atoms section is empty")
    ncols = len(_strip(tf.lines[first]).split())
    if ncols not in (7, 10):
        raise tf.error(first + 1, "Atoms # sphere rows have 7 or 10 columns (id type diameter density x y z [ix iy iz]), "
                                  f"found {ncols}")
    tok = tf.table(first, count, ncols, "Atoms", comment="#")
    names = ["id", "type", "diameter", "density", "x", "y", "z", "ix", "iy", "iz"][:ncols]
    vals = tf.floats(tok, first, names)
    ids = tf.integers(vals[:, 0], first, "id")
    check_unique_ids(tf, ids, first, minimum=1)
    types = tf.integers(vals[:, 1], first, "type")
    top = ntypes[0][0] if ntypes is not None else None
    bad = (types < 1) | (types > top) if top is not None else types < 1
    if bad.any():
        r = int(np.argmax(bad))
        raise tf.error(first + r + 1, f"atom type {int(types[r])} outside 1..{top if top is not None else 'N'}"
                                      + (f" (header line {ntypes[1] + 1}: {top} atom types)" if top is not None else ""))
    if ncols == 10:
        frac = np.any(vals[:, 7:] != np.round(vals[:, 7:]), axis=1)
        if frac.any():
            raise tf.error(first + int(np.argmax(frac)) + 1, "image flags ix iy iz must be integers")
    # a file cut in the middle of its last number: write_data (and our writer, whose titles
    # start "LAMMPS data file") end the file with an end-of-line; a hand-made file need not,
    # and is checked by the widths of its last column instead
    if title.startswith("LAMMPS data file"):
        tf.require_final_newline("LAMMPS")
    else:
        last = max(secs.values(), key=lambda sec: sec[1] + sec[2])
        tf.check_last_field(list(range(last[1], last[1] + last[2])), comment="#")
    order = np.argsort(ids, kind="stable")
    rows = np.arange(first + 1, first + count + 1)[order]
    radii = 0.5 * vals[order, 2] * u.length
    pos = (vals[order, 4:7] - lo) * u.length
    rho = vals[order, 3] * u.density
    file_density = None
    if density is None and np.all(radii > 0):
        bad = ~(rho > 0)
        if bad.any():
            raise tf.error(int(rows[np.argmax(bad)]), f"density must be positive, got {rho[np.argmax(bad)]!r}")
        file_density = uniform_density(tf, rho, radii**3)
    ts = re.search(r"timestep\s*=\s*(\d+)", title)
    meta = {"source": source_metadata(tf, "lammps_data", u, title=title.strip(), ids=ids_metadata(ids[order]),
                                      timestep=int(ts.group(1)) if ts else None,
                                      assumed="periodic boundaries (a data file does not state them)")}
    try:
        material = make_material(law, density, file_density)
    except InputError as exc:
        raise tf.error(None, str(exc)) from None
    packing = build_packing(tf, pos, radii, h * u.length, rows=rows, box_line=box_line, material=material,
                            metadata=meta)
    warn_coarse_positions(tf, packing, text_resolution(tok[:, 4:7]) * u.length)
    return packing


def write(path, packing: Packing, *, units: str = "si") -> None:
    """Write ``packing`` as a LAMMPS data file (atom_style sphere, one atom type), full precision.

    A cell that is not upper triangular is rotated to LAMMPS's restricted triclinic form.
    """
    u = get_units(units)
    rot, h = lammps_cell(packing.box.matrix)
    s = packing.box.fractional(packing.positions)
    s = s - np.floor(s)
    pos = s @ h.T / u.length
    h = h / u.length
    diam = 2.0 * packing.radii / u.length
    rho = packing.material.density / u.density
    out = [f"LAMMPS data file written by quasistatic {__version__}, units = {u.name}", "",
           f"{packing.n} atoms", "1 atom types", "",
           f"0 {fmt17(h[0, 0])} xlo xhi", f"0 {fmt17(h[1, 1])} ylo yhi", f"0 {fmt17(h[2, 2])} zlo zhi"]
    if h[0, 1] or h[0, 2] or h[1, 2]:
        out.append(f"{fmt17(h[0, 1])} {fmt17(h[0, 2])} {fmt17(h[1, 2])} xy xz yz")
    out += ["", "Atoms # sphere", ""]
    out += [f"{k + 1} 1 {fmt17(diam[k])} {fmt17(rho)} {fmt17(p[0])} {fmt17(p[1])} {fmt17(p[2])}" for k, p in enumerate(pos)]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(out) + "\n")


def sniff(head: str) -> bool:
    body = "\n".join(head.splitlines()[1:40])
    return bool(re.search(r"^\s*\d+\s+atoms\s*$", body, re.M)) and "xlo xhi" in body
