"""Plain text / CSV: one grain per line, columns x y z r, and the cell in a header line.

Example::

    # box 0.01 0.01 0.01
    x,y,z,r
    0.001,0.002,0.003,0.0005

Comment lines start with ``#``.  The cell: a line ``# box L``, ``# box Lx Ly Lz`` or
``# box ax ay az bx by bz cx cy cz`` (the three cell vectors), optionally ``# origin ox oy oz``,
or the ``box=`` option (same forms; it wins over the header).  An optional first
non-comment line names the columns (``x y z r``, ``radius`` or ``d``/``diameter``, any order,
extra columns ignored); without it the columns are x y z r.  Separators: commas or
whitespace.  ``units``: length unit (m by default; mm, cm, um, or a LAMMPS style).
"""

from __future__ import annotations

import re

import numpy as np

from quasistatic.errors import InputError
from quasistatic.io import atomic_path
from quasistatic.packing import Packing

from ._common import TextFile, box_option, build_packing, fmt17, make_material, parse_box, source_metadata
from .units import get_units

_BOX = re.compile(r"^#\s*box\b[:=]?\s*(.*)$", re.I)
_ORIGIN = re.compile(r"^#\s*origin\b[:=]?\s*(.*)$", re.I)


def read(path, *, box=None, units=None, law=None, density=None) -> Packing:
    """Packing from a plain x y z r file (see the module docstring)."""
    tf = TextFile(path)
    u = get_units(units)
    box_m = None
    box_line = None
    origin = np.zeros(3)
    origin_line = None
    data_lines = []
    for k, ln in enumerate(tf.lines):
        s = ln.strip()
        if not s:
            continue
        if s.startswith("#"):
            m = _BOX.match(s)
            if m:
                if box_line is not None:
                    raise tf.error(k + 1, f"second box line (first at line {box_line})")
                try:
                    box_m = parse_box(m.group(1)).matrix
                except InputError as exc:
                    raise tf.error(k + 1, str(exc)) from None
                box_line = k + 1
            m = _ORIGIN.match(s)
            if m:
                if origin_line is not None:
                    raise tf.error(k + 1, f"second origin line (first at line {origin_line})")
                origin_line = k + 1
                vals = m.group(1).replace(",", " ").split()
                if len(vals) != 3:
                    raise tf.error(k + 1, "origin: expected 3 numbers")
                origin = np.array([tf.parse(t, k, "origin") for t in vals])
            continue
        data_lines.append(k)
    box_m, box_line = box_option(tf, box, box_m, box_line)
    if box_m is None:
        raise tf.error(None, "no cell: add a header line '# box Lx Ly Lz' or give box=... (--box)")
    if not data_lines:
        raise tf.error(None, "no grains in the file")
    sep = "," if "," in tf.lines[data_lines[0]] else None
    first = tf.lines[data_lines[0]].split(sep) if sep else tf.lines[data_lines[0]].split()
    names = [t.strip().lower() for t in first]
    if any(re.match(r"^[a-z_]", t) for t in names):
        header_line = data_lines.pop(0) + 1
        twice = sorted({t for t in names if names.count(t) > 1 and t})
        if twice:
            raise tf.error(header_line, f"column {twice[0]!r} named twice in the header {' '.join(first)!r}")
        idx = {}
        for want, alts in (("x", ("x",)), ("y", ("y",)), ("z", ("z",)), ("r", ("r", "radius", "d", "diameter"))):
            hit = next((a for a in alts if a in names), None)
            if hit is None:
                raise tf.error(header_line, f"missing column {want!r} in the header {' '.join(first)!r}")
            idx[want] = (names.index(hit), hit)
        cols = [idx[c][0] for c in "xyzr"]
        diameter = idx["r"][1] in ("d", "diameter")
        # a second size column is not ignored: it must agree with the first
        sizes = [a for a in ("r", "radius", "d", "diameter") if a in names and a != idx["r"][1]]
        cols += [names.index(a) for a in sizes]
        ncols = len(names)
    else:
        cols, diameter, ncols, sizes = [0, 1, 2, 3], False, len(names), []
        if ncols < 4:
            raise tf.error(data_lines[0] + 1, f"expected columns x y z r, found {ncols} column(s)")
    if not data_lines:
        raise tf.error(None, "no grains in the file")
    toks = []
    for k in data_lines:
        row = tf.lines[k].split(sep) if sep else tf.lines[k].split()
        if len(row) != ncols:
            raise tf.error(k + 1, f"expected {ncols} columns, found {len(row)}")
        toks.append([row[c].strip() for c in cols])
    tf.check_last_field(data_lines, sep)
    tok = np.array(toks, dtype=str)
    try:
        vals = tok.astype(float)
    except ValueError:
        vals = None
    if vals is None or not np.all(np.isfinite(vals)):
        names4 = ["x", "y", "z", "d" if diameter else "r", *sizes]
        vals = np.array([[tf.parse(tok[r, c], k, f"column {names4[c]}") for c in range(len(cols))]
                         for r, k in enumerate(data_lines)])
    pos = (vals[:, :3] * u.length) - origin * u.length
    radii = vals[:, 3] * u.length * (0.5 if diameter else 1.0)
    for c, name in enumerate(sizes):
        other = vals[:, 4 + c] * u.length * (0.5 if name in ("d", "diameter") else 1.0)
        off = ~(np.abs(other - radii) <= 1e-12 * np.abs(radii))
        if off.any():
            r = int(np.argmax(off))
            raise tf.error(data_lines[r] + 1, f"columns {idx['r'][1]} and {name} disagree "
                                              f"({float(vals[r, 3])!r} and {float(vals[r, 4 + c])!r})")
    meta = {"source": source_metadata(tf, "plain", u, box="option" if box is not None else f"line {box_line}")}
    try:
        material = make_material(law, density)
    except InputError as exc:
        raise tf.error(None, str(exc)) from None
    return build_packing(tf, pos, radii, box_m * u.length, rows=np.array(data_lines) + 1, box_line=box_line,
                         material=material, metadata=meta)


def write(path, packing: Packing, *, csv: bool | None = None) -> None:
    """Write ``packing`` as ``# box ax ... cz`` then ``x y z r`` rows (SI, full precision);
    comma separated if ``csv`` (default: when the suffix is .csv)."""
    from pathlib import Path

    csv = Path(path).suffix.lower() == ".csv" if csv is None else csv
    sep = "," if csv else " "
    h = packing.box.matrix
    cell = " ".join(fmt17(v) for v in h.T.ravel())
    out = [f"# box {cell}", sep.join("xyzr")]
    out += [sep.join(fmt17(v) for v in (*p, r)) for p, r in zip(packing.positions, packing.radii)]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(out) + "\n")


def sniff(head: str) -> bool:
    return bool(re.search(r"^#\s*box\b", head, re.M | re.I))
