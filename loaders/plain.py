"""Plain text / CSV: one grain per line, columns x y z r, and the cell in a header line.

Example::

    # box 0.01 0.01 0.01
    x,y,z,r
    0.001,0.002,0.003,0.0005

Comment lines start with ``#``.  The cell: a line ``# box L``, ``# box Lx Ly Lz`` or
``# box ax ay az bx by bz cx cy cz`` (the three cell vectors), optionally ``# origin ox oy oz``,
or the ``box=`` option (same forms; it wins over the header).  An optional first
non-comment line names the columns (``x y z r``, ``radius`` or ``d``/``diameter``, any order,
extra columns ignored), or else a comment line before the data that names them
(``# id x y z r vx vy vz``); without either the columns are x y z r.  With an ``id`` column,
grain k is the row of the k-th smallest id (ids unique integers, recorded in
``metadata["source"]["ids"]`` unless 1…N).  Separators: commas or whitespace.  ``units``:
length unit (m by default; mm, cm, um, or a LAMMPS style).
"""

from __future__ import annotations

import re

import numpy as np

from quasistatic.errors import InputError
from quasistatic.io import atomic_path
from quasistatic.packing import Packing

from ._common import (
    TextFile,
    box_option,
    build_packing,
    check_unique_ids,
    fmt17,
    ids_metadata,
    make_material,
    parse_box,
    source_metadata,
    text_resolution,
    warn_coarse_positions,
)
from .units import get_units

_BOX = re.compile(r"^#\s*box\b[:=]?\s*(.*)$", re.I)
_ORIGIN = re.compile(r"^#\s*origin\b[:=]?\s*(.*)$", re.I)
_KNOWN = ("id", "x", "y", "z", "r", "radius", "d", "diameter")


def read(path, *, box=None, units=None, law=None, density=None) -> Packing:
    """Packing from a plain x y z r file (see the module docstring)."""
    tf = TextFile(path)
    u = get_units(units)
    box_m = None
    box_line = None
    origin = np.zeros(3)
    origin_line = None
    data_lines = []
    comment_header = None  # 0-based line of the last '# id x y z r ...' line before the data
    for k, ln in enumerate(tf.lines):
        s = ln.strip()
        if not s:
            continue
        if s.startswith("#"):
            if not data_lines and _is_header(s[1:]):
                comment_header = k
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
    header_line = None
    if any(re.match(r"^[a-z_]", t) for t in names):
        header_line = data_lines.pop(0) + 1
    elif comment_header is not None and len(_split_names(tf.lines[comment_header].strip()[1:])) == len(names):
        header_line = comment_header + 1
        first = _split_names(tf.lines[comment_header].strip()[1:])
        names = [t.lower() for t in first]
    if header_line is not None:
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
        id_col = names.index("id") if "id" in names else None
    else:
        cols, diameter, ncols, sizes, id_col = [0, 1, 2, 3], False, len(names), [], None
        if ncols < 4:
            raise tf.error(data_lines[0] + 1, f"expected columns x y z r, found {ncols} column(s)")
    if not data_lines:
        raise tf.error(None, "no grains in the file")
    toks, id_toks = [], []
    for k in data_lines:
        row = tf.lines[k].split(sep) if sep else tf.lines[k].split()
        if len(row) != ncols:
            raise tf.error(k + 1, f"expected {ncols} columns, found {len(row)}")
        toks.append([row[c].strip() for c in cols])
        if id_col is not None:
            id_toks.append(row[id_col].strip())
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
    rows = np.array(data_lines) + 1
    extra = {}
    if id_col is not None:  # grain k is the row of the k-th smallest id, as in a LAMMPS dump
        ids = np.array([tf.parse(t, k, "column id") for t, k in zip(id_toks, data_lines)])
        if not np.all(ids == np.round(ids)):
            r = int(np.argmax(ids != np.round(ids)))
            raise tf.error(int(rows[r]), f"id {id_toks[r]!r} is not an integer")
        ids = ids.astype(np.int64)
        check_unique_ids(tf, ids, rows=rows, what="grain id")
        order = np.argsort(ids, kind="stable")
        pos, radii, rows, ids = pos[order], radii[order], rows[order], ids[order]
        if ids_metadata(ids) is not None:
            extra["ids"] = ids_metadata(ids)
    meta = {"source": source_metadata(tf, "plain", u, box="option" if box is not None else f"line {box_line}",
                                      **extra)}
    try:
        material = make_material(law, density)
    except InputError as exc:
        raise tf.error(None, str(exc)) from None
    packing = build_packing(tf, pos, radii, box_m * u.length, rows=rows, box_line=box_line,
                            material=material, metadata=meta)
    warn_coarse_positions(tf, packing, text_resolution(tok[:, :3]) * u.length)
    return packing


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


def _split_names(text: str) -> list[str]:
    return [t.strip() for t in text.replace(",", " ").split()]


def _is_header(comment: str) -> bool:
    """Whether a comment line's text may name the columns (``# id x y z r vx vy vz``): names
    only, two of the known ones among them, not a ``# box`` / ``# origin`` line.  It is taken
    as the header when it has as many names as the first row has columns."""
    names = [t.lower() for t in _split_names(comment)]
    return (len(set(names) & set(_KNOWN)) >= 2 and names[0] not in ("box", "origin")
            and all(re.match(r"^[a-z_][a-z0-9_\[\]]*$", t) for t in names))


def sniff(head: str) -> bool:
    return bool(re.search(r"^#\s*box\b", head, re.M | re.I))
